"""
Message loss and delay at the receivers: an application-level fault model.

The links of a scenario fail and recover as a whole (:mod:`~mas_sync_ros.core.links`); this
model adds what a lossy, slow network does to single samples.  It acts where a follower
picks the sample it uses from an arc (a :class:`FaultModel` is the
:class:`~mas_sync_ros.core.delivered.InputDelivery` of a
:class:`~mas_sync_ros.core.group.GroupCore`), so a simulation and a distributed run apply
it alike, whatever the process layout: the samples still travel (the clock, the monitor
and every wait see them), and a receiver ignores those the model drops or has not yet
delivered.

**Contract** (scenario keys ``faults.loss`` = ``p`` and ``faults.delay_ticks`` = ``d``):
the sample of tick ``tau`` sent over arc ``a`` (a follower's state and announcement, or the
leader's sample over a pin's leader arc) is

* dropped on that arc if ``U(seed, a, tau) < p``, where ``U`` is a uniform number in
  ``[0, 1)`` that depends on the seed, the arc's index in the topology and ``tau`` only (a
  counter-based hash, :meth:`FaultModel.dropped`): the same scenario and seed drop the same
  samples, in any order of evaluation, in every process;
* otherwise delivered ``d`` ticks late: usable by the receiver from its tick ``tau + d``.

Where the sampled contract (:mod:`~mas_sync_ros.core.simulate`) uses arc ``a``'s sample of
tick ``u`` (``u = k - 1`` for a neighbour's announcement at tick ``k``, ``u = k`` for its
state and for the leader's sample), the receiver uses the newest delivered sample ``tau``
with ``u - D <= tau <= u - d`` (``D`` = ``simulation.max_delay_ticks``, so ``d <= D`` is
required), time-aligned as every late sample is; with none the input is absent for that
tick, as a missing sample is.  ``p = 0, d = 0`` is the model switched off (the code paths
of a run without it).  Only the samples the model delivers late count as on time: a run's
``late_ticks`` count lateness beyond the model.

Continuous mode has no samples: :func:`~mas_sync_ros.core.simulate.simulate` refuses a
continuous scenario with the model switched on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

#: Random-stream identifier of the fault model under a scenario seed (as in core/links.py).
STREAM_FAULTS = 4
_MASK = (1 << 64) - 1


def _mix(z: int) -> int:
    """Return splitmix64's output function of a 64-bit integer."""
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9 & _MASK
    z = (z ^ (z >> 27)) * 0x94D049BB133111EB & _MASK
    return z ^ (z >> 31)


@dataclass(frozen=True)
class FaultConfig:
    """
    The scenario's ``faults`` section.

    Parameters
    ----------
    loss : float
        Probability ``p`` that a sample is dropped on an arc, in ``[0, 1]``.
    delay_ticks : int
        Delay ``d`` of every delivered sample, [ticks] (at most ``max_delay_ticks``).

    """

    loss: float = 0.0
    delay_ticks: int = 0

    @property
    def active(self) -> bool:
        """Whether the model changes anything."""
        return self.loss > 0.0 or self.delay_ticks > 0


@dataclass(frozen=True)
class FaultModel:
    """
    The fault model of one run: a :class:`FaultConfig` under a seed.

    Parameters
    ----------
    loss : float
        Drop probability ``p``.
    delay_ticks : int
        Delay ``d``, [ticks].
    key : int
        64-bit key derived from the seed (:meth:`for_seed`).

    """

    loss: float
    delay_ticks: int
    key: int

    @staticmethod
    def for_seed(config: FaultConfig, seed: int) -> Optional['FaultModel']:
        """Return the model of ``config`` under ``seed``, or None if it is switched off."""
        if not config.active:
            return None
        state = np.random.SeedSequence(entropy=int(seed), spawn_key=(STREAM_FAULTS,))
        key = int(state.generate_state(1, dtype=np.uint64)[0])
        return FaultModel(loss=float(config.loss), delay_ticks=int(config.delay_ticks), key=key)

    def uniform(self, arc: int, tick: int) -> float:
        """Return ``U(seed, arc, tick)`` in ``[0, 1)``."""
        z = _mix((self.key + _mix((int(arc) << 32) ^ (int(tick) & 0xFFFFFFFF))) & _MASK)
        return (z >> 11) * (1.0 / (1 << 53))

    def dropped(self, arc: int, tick: int) -> bool:
        """Whether the sample of ``tick`` is dropped on topology arc ``arc``."""
        return self.loss > 0.0 and self.uniform(arc, tick) < self.loss

    def delivered(self, arc: int, tick: int, upto: int) -> bool:
        """Whether arc ``arc``'s sample of ``tick`` stands in for tick ``upto`` (age aside)."""
        return tick <= upto - self.delay_ticks and not self.dropped(arc, tick)

    def ideal(self, arc: int, upto: int, max_delay: int) -> Optional[int]:
        """Newest tick the model delivers on ``arc`` for ``upto`` within ``max_delay`` ticks."""
        for tick in range(upto - self.delay_ticks, max(upto - max_delay, 0) - 1, -1):
            if not self.dropped(arc, tick):
                return tick
        return None
