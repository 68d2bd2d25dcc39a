"""
The leader's ticks, from its own reference or from an external plant, without ROS.

The leader node publishes the reference ``x0`` of every tick up to the clock's (plus its lead).
:class:`LeaderStepper` says which ticks are due and with which state:

* **internal** (the default): :class:`~mas_sync_ros.core.agent.LeaderCore` integrates
  ``x0' = A x0 + f(x0)`` one period per tick;
* **external** (``plant:=external``): the reference is a plant the leader does not own (a
  robot moved by hand, a simulator, the project's ``plant`` node with ``agent_id:=0``),
  heard on ``/leader/joint_states`` as a follower hears its own
  (:class:`~mas_sync_ros.core.plantlink.PlantLinks`, one row).  The leader's plant has no
  input: after using the state of tick ``k`` the leader sends it an empty command, which in
  lockstep steps the ``plant`` node to tick ``k + 1``.  In lockstep the tick waits for the
  state stamped ``t_k``; in real time the newest state is used and its age counted.  A plant
  silent for the timeout leaves the reference at its newest state (one warning, a degraded
  run) until it speaks again.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .agent import LeaderCore
from .plantlink import PlantLinks

#: Severity of a :class:`LeaderStep` note (as the follower's stepper has them).
INFO, WARN = 'info', 'warn'


@dataclass
class LeaderStep:
    """What the leader node does after an event: publish, command, log, end."""

    #: ``(tick, x0)`` of each sample to publish, in order.
    samples: List[Tuple[int, np.ndarray]] = field(default_factory=list)
    #: Commands (each one empty) to send to the external plant, one per tick left behind.
    commands: int = 0
    #: ``(severity, text)`` lines for the log.
    notes: List[Tuple[str, str]] = field(default_factory=list)
    #: Whether the final tick's sample is among :attr:`samples`.
    finished: bool = False
    #: Why a joint state was refused (None: taken, or no state offered).
    rejected: Optional[str] = None


class LeaderStepper:
    """
    The leader's due ticks (:meth:`advance`) from its core or its external plant.

    Parameters
    ----------
    core : LeaderCore
        The reference's state and tick (integrated here unless ``plant`` is given).
    last_tick : int
        The horizon's tick: its sample is the last.
    plant : PlantLinks, optional
        The leader's external plant (one row); None: the core integrates.

    """

    def __init__(self, core: LeaderCore, last_tick: int,
                 plant: Optional[PlantLinks] = None) -> None:
        self.core = core
        self.last_tick = int(last_tick)
        self.plant = plant
        self.target = -1
        self.clock_tick = -1
        self._no_input = None if plant is None else np.zeros((1, 0))

    @property
    def done(self) -> bool:
        """Whether the final tick's sample has been handed out."""
        return self.core.tick > self.last_tick

    def offer(self, names: Sequence[str], position: Sequence[float],
              velocity: Sequence[float], stamp_s: float, wall: float) -> LeaderStep:
        """Take a joint state of the external plant (``stamp_s``, [s]) and go on with it."""
        rejected = self.plant.offer(0, names, position, velocity, stamp_s, self.clock_tick,
                                    wall)
        if rejected:
            return LeaderStep(rejected=rejected)
        return self.advance(self.target, wall)

    def advance(self, target: int, wall: float, clock_tick: Optional[int] = None) -> LeaderStep:
        """
        Hand out every tick up to ``target`` (capped at the horizon) that can be.

        ``clock_tick`` is the shared clock's tick now (realtime ages count in it); ``wall``
        the wall time, [s].  With an external plant a tick whose state has not come yet ends
        the walk (the next :meth:`offer`, or a later call once the plant is silent, resumes).
        """
        if clock_tick is not None:
            self.clock_tick = max(self.clock_tick, int(clock_tick))
        self.target = max(self.target, min(int(target), self.last_tick))
        out = LeaderStep()
        core = self.core
        while core.tick <= self.target:
            k = core.tick
            if self.plant is not None and not self._plant_state(out, k, wall):
                break
            out.samples.append((k, core.x.copy()))
            if k == self.last_tick:
                core.tick += 1
                out.finished = True
                break
            if self.plant is None:
                core.step()
            else:
                self.plant.commands(self._no_input)
                out.commands += 1
                core.tick += 1
        return out

    def _plant_state(self, out: LeaderStep, k: int, wall: float) -> bool:
        """Put the plant's state of tick ``k`` into the core; False: still awaited."""
        plant = self.plant
        waiting, fell = plant.pending(k, wall)
        topic = plant.config.topics[0] if plant.config.topics else 'its joint states'
        if fell:
            out.notes.append((WARN, f"the leader's plant has been silent for "
                                    f'{plant.config.timeout_s:g} s ({topic}): the reference '
                                    'stays at its newest state until it speaks again'))
        if waiting:
            return False
        rows, states, back = plant.take(k, self.clock_tick)
        if back:
            out.notes.append((INFO, f"the leader's plant speaks again ({topic})"))
        if rows.size:
            self.core.x = states[0].copy()
        return True
