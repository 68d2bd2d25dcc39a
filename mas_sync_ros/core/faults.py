"""
Message loss and delay at the receivers: an application-level fault model.

The links of a scenario fail and recover as a whole (:mod:`~mas_sync_ros.core.links`); this
model adds what a lossy, slow network does to single samples.  It acts where a follower
picks the sample it uses from an arc, so a simulation and a distributed run apply it alike,
whatever the process layout: the samples still travel (the clock, the monitor and every
wait see them), and a receiver ignores those the model drops or has not yet delivered.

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

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import numpy as np

from .graph import LEADER as LEADER_ID
from .reachability import NO_STAMP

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


class ReceiverFaults:
    """
    The fault model applied where a :class:`~mas_sync_ros.core.group.GroupCore` picks inputs.

    The core calls :meth:`announce_inputs` and :meth:`control_inputs` after gathering its
    inputs the ordinary way; both overwrite, arc by arc, what the model changes, from the
    same held samples and history the core uses.  Hosted in-neighbours' announcements are
    kept here (:meth:`record`) so that arcs inside a group are faulty too.

    Parameters
    ----------
    model : FaultModel
        The run's model.
    core : GroupCore
        The core it belongs to (its spec, held samples and state history are read).

    """

    def __init__(self, model: FaultModel, core: Any) -> None:
        self.model = model
        self.core = core
        spec = core.spec
        self._arc = [int(a) for a in spec.arc_index]
        self._src = [int(s) for s in spec.arc_src]
        self._dst = [core.local_index(int(d)) for d in spec.arc_dst]
        self._hosted = {int(s): core.local_index(int(s)) for s in spec.arc_src
                        if s != LEADER_ID and int(s) in spec.agent_ids}
        self._own: 'OrderedDict[int, Tuple[np.ndarray, np.ndarray]]' = OrderedDict()
        #: Tick used per arc position by the last :meth:`control_inputs` (None: absent).
        self._used: Dict[int, Optional[int]] = {}

    def record(self, tick: int, stamp: np.ndarray, hops: np.ndarray) -> None:
        """Keep the hosted agents' announcements of ``tick``."""
        self._own[int(tick)] = (stamp.copy(), hops.copy())
        while len(self._own) > self.core.spec.history_ticks:
            self._own.popitem(last=False)

    def _pick(self, pos: int, held, upto: int) -> Optional[int]:
        """Newest tick of ``held`` the model delivers on arc ``pos`` for ``upto``."""
        oldest = upto - self.core.spec.max_delay_ticks
        history = self.core._history
        arc = self._arc[pos]
        for tick in reversed(held):
            if tick < oldest:
                break
            if tick in history and self.model.delivered(arc, tick, upto):
                return tick
        return None

    def _held(self, pos: int):
        src = self._src[pos]
        if src == LEADER_ID:
            return self.core._leader[self._dst[pos]]
        if src in self._hosted:
            return self._own
        return self.core._samples[src]

    def announce_inputs(self, k: int, stamps: np.ndarray, hops: np.ndarray,
                        use: np.ndarray) -> None:
        """Overwrite the announcement inputs of tick ``k`` (per arc position) in place."""
        for pos, src in enumerate(self._src):
            upto = k if src == LEADER_ID else k - 1
            tick = self._pick(pos, self._held(pos), upto)
            use[pos] = tick is not None
            if tick is None:
                stamps[pos], hops[pos] = NO_STAMP, 0
            elif src == LEADER_ID:
                stamps[pos], hops[pos] = self.core.time_of(tick), -1
            elif src in self._hosted:
                stamp, hop = self._own[tick]
                stamps[pos], hops[pos] = stamp[self._hosted[src]], hop[self._hosted[src]]
            else:
                sample = self.core._samples[src][tick]
                stamps[pos], hops[pos] = sample.stamp, sample.hops

    def control_inputs(self, k: int, x_k: np.ndarray, y_k: np.ndarray, rows: np.ndarray,
                       avail: np.ndarray, src_stamp: np.ndarray, age: np.ndarray,
                       y_ref: np.ndarray, has_ref: np.ndarray, ref_age: np.ndarray) -> None:
        """Overwrite the control inputs of tick ``k`` in place (arguments as in ``control``)."""
        core = self.core
        history = core._history
        output = core.spec.design.output
        self._used = {}
        has_ref[:] = False
        for pos, src in enumerate(self._src):
            dst = self._dst[pos]
            tick = self._pick(pos, self._held(pos), k)
            self._used[pos] = tick
            if src == LEADER_ID:
                if tick is None or has_ref[dst]:
                    continue  # an agent's first leader arc decides (one per pin)
                y0 = core._leader[dst][tick]
                y_ref[dst] = y0 if tick == k else y0 - output(history[tick][dst]) + y_k[dst]
                has_ref[dst], ref_age[dst] = True, k - tick
                continue
            avail[pos] = tick is not None
            age[pos] = 0
            src_stamp[pos] = NO_STAMP
            if tick is None:
                continue
            if src in self._hosted:
                x_src = history[tick][self._hosted[src]]
                src_stamp[pos] = self._own[tick][0][self._hosted[src]]
            else:
                sample = core._samples[src][tick]
                x_src, src_stamp[pos] = sample.x, sample.stamp
            rows[pos] = x_src if tick == k else x_src - history[tick][dst] + x_k[dst]
            age[pos] = k - tick

    def late(self, k: int, live_e: np.ndarray) -> np.ndarray:
        """
        Per hosted agent: a live input older than the model delivers, or absent though delivered.

        Call after :meth:`control_inputs` of the same tick.
        """
        late = np.zeros(self.core.spec.size, dtype=bool)
        max_delay = self.core.spec.max_delay_ticks
        for pos, used in self._used.items():
            if not live_e[pos]:
                continue
            ideal = self.model.ideal(self._arc[pos], k, max_delay)
            if ideal is not None and (used is None or used < ideal):
                late[self._dst[pos]] = True
        return late
