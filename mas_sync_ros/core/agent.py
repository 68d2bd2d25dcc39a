"""
What the per-agent code of both the simulator and the nodes exchanges, without ROS.

:class:`Sample` is one agent's state with the announcement made at the same tick (what a
follower publishes and what a receiver offers to
:class:`~mas_sync_ros.core.group.GroupCore`); :class:`TickResult` is one agent's part of a
tick (:meth:`~mas_sync_ros.core.groupspec.GroupTickResult.agent`); :class:`LeaderCore` is the
leader's reference on the agents' tick grid (what the leader node and the faults simulator
run).  The constants bound how much history a follower keeps and how far behind the clock it
still replays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .integrate import rk4_hold
from .plants import Plant
from .reachability import NO_STAMP, UNREACHABLE_HOPS

#: Ticks of own and neighbour samples kept for time alignment.
HISTORY_TICKS = 50
#: Backlog beyond the delay bound that an agent behind the clock still replays, [ticks]: a
#: realtime clock may advance two ticks at once, and replaying a short backlog costs less
#: than losing its samples; a longer backlog is skipped
#: (:meth:`~mas_sync_ros.core.group.GroupCore.skip_to`).
CATCH_UP_TICKS = 2


@dataclass(frozen=True)
class Sample:
    """A state sample with the announcement made at the same tick."""

    tick: int
    x: np.ndarray
    stamp: float = NO_STAMP
    hops: int = UNREACHABLE_HOPS


@dataclass(frozen=True)
class TickResult:
    """One agent's part of a :meth:`~mas_sync_ros.core.group.GroupCore.control` tick."""

    tick: int
    u: np.ndarray
    gain: float
    reachable: bool
    neighbours_used: int
    neighbours_missing: int
    pinned: bool
    #: Whether a live input (neighbour or leader) was not current: used late, or absent.
    late: bool = False


class LeaderCore:
    """
    The leader's reference ``x0' = A x0 + f(x0)`` on the same tick grid as the agents.

    ``output_matrix`` is the observer's ``C`` (None for a leader whose followers receive the
    whole state): :meth:`output` is what the pinned agents are sent.
    """

    def __init__(self, plant: Plant, x_init: np.ndarray, control_period: float,
                 substeps: int, output_matrix: Optional[np.ndarray] = None) -> None:
        self.plant = plant
        self.x = np.asarray(x_init, dtype=float).copy()
        self.tick = 0
        self.control_period = control_period
        self.substeps = substeps
        self.output_matrix = None if output_matrix is None else \
            np.atleast_2d(np.asarray(output_matrix, dtype=float))

    def output(self) -> np.ndarray:
        """Return what a pinned agent receives now: ``x0``, or ``y0 = C x0`` for observers."""
        return self.output_of(self.x)

    def output_of(self, x: np.ndarray) -> np.ndarray:
        """Return what a pinned agent receives for the leader's state ``x (n,)``."""
        if self.output_matrix is None:
            return np.array(x, dtype=float)
        return self.output_matrix @ x

    def step(self) -> np.ndarray:
        """Advance one period; return the new sample."""
        self.x = rk4_hold(lambda y: self.plant.rhs(y), self.x[None, :], self.control_period,
                          self.substeps)[0]
        self.tick += 1
        return self.x.copy()
