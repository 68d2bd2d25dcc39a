"""
What a group of followers takes in: outside agents' and the leader's samples, checked.

A rejected outside sample is counted for every hosted agent that hears its sender (each
would have rejected it on its own); one no hosted agent hears is counted apart.
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from typing import Dict, List, Optional, Sequence

import numpy as np

from .agent import Sample
from .graph import LEADER as LEADER_ID
from .groupspec import GroupSpec
from .reachability import TIME_TOLERANCE_S


class SampleIntake:
    """
    The samples a group holds, by sender and tick, and the inputs it rejected.

    Parameters
    ----------
    spec : GroupSpec
        The group's configuration.
    local : dict
        Hosted agent id -> row.
    receivers : dict
        Outside source id -> rows of the hosted agents that hear it.
    pinned_rows : sequence of int
        Rows of the hosted agents with a leader arc.

    """

    def __init__(self, spec: GroupSpec, local: Dict[int, int],
                 receivers: Dict[int, List[int]], pinned_rows: Sequence[int]) -> None:
        self.spec = spec
        self.local = local
        self.receivers = receivers
        #: Outside source id -> its samples by tick; pinned row -> the leader's by tick.
        self.samples: Dict[int, 'OrderedDict[int, Sample]'] = {
            src: OrderedDict() for src in receivers}
        self.leader: Dict[int, 'OrderedDict[int, np.ndarray]'] = {
            i: OrderedDict() for i in pinned_rows}
        #: Rejected inputs per hosted agent, and those no hosted agent hears.
        self.rejected: List[Counter] = [Counter() for _ in range(spec.size)]
        self.rejected_unattributed: Counter = Counter()

    def count_rejection(self, src: int, reason: str,
                        agents: Optional[Sequence[int]] = None) -> str:
        """
        Count a rejected input from ``src`` (0: the leader) for every hosted agent hearing it.

        What a node calls for a message it could not even parse (``agents``: only these
        receivers, e.g. the one observer whose measurement topic it came on); returns
        ``reason``.
        """
        if agents is not None:
            receivers = [self.local[a] for a in agents if a in self.local]
        elif src == LEADER_ID:
            receivers = list(self.leader)
        else:
            receivers = self.receivers.get(src)
        if not receivers:
            self.rejected_unattributed[reason] += 1
        for i in receivers or ():
            self.rejected[i][reason] += 1
        return reason

    def _count_for(self, receivers: Sequence[int], reason: str) -> str:
        for i in receivers:
            self.rejected[i][reason] += 1
        return reason

    @staticmethod
    def _check_values(x: np.ndarray, n: int) -> Optional[str]:
        if x.shape != (n,):
            return 'wrong_length'
        if not np.isfinite(x).all():
            return 'non_finite'
        return None

    def offer_sample(self, src: int, sample: Sample, limit: int) -> Optional[str]:
        """
        Take an outside agent's sample; return None if accepted, else the rejection reason.

        Rejected: a sender no hosted agent hears from outside (hosted agents' samples never
        come as messages), a wrong-sized or non-finite state, a NaN or future announcement
        stamp, a tick older than the newest one held from that sender, or a tick beyond
        ``limit``.
        """
        if src not in self.samples:
            self.rejected_unattributed['unknown_sender'] += 1
            return 'unknown_sender'
        receivers = self.receivers[src]
        x = np.asarray(sample.x, dtype=float)
        bad = self._check_values(x, self.spec.plant.n)
        if bad:
            return self._count_for(receivers, bad)
        stamp = float(sample.stamp)
        # Not below the limit (NaN compares false), and +inf is above any limit.
        if not stamp <= sample.tick * self.spec.control_period + TIME_TOLERANCE_S:
            return self._count_for(receivers, 'bad_announcement')
        held = self.samples[src]
        if held and sample.tick < next(reversed(held)):
            return self._count_for(receivers, 'stale')
        if sample.tick > limit:
            return self._count_for(receivers, 'future')
        held[sample.tick] = Sample(int(sample.tick), x.copy(), stamp, int(sample.hops))
        while len(held) > self.spec.history_ticks:
            held.popitem(last=False)
        return None

    def offer_leader(self, tick: int, x0: np.ndarray, agents: Optional[Sequence[int]],
                     limit: int) -> Optional[str]:
        """
        Take a leader sample for the pinned hosted agents among ``agents`` (default: all).

        ``x0`` is the leader's state, or its output ``y0 = C x0`` for observers
        (:attr:`GroupSpec.leader_dim` values).  Returns None if every receiver accepted it,
        else the (first) rejection reason; each receiver checks and counts on its own; a tick
        beyond ``limit`` is refused.
        """
        if agents is None:
            receivers = list(self.leader)
        else:
            receivers = [self.local[a] for a in agents if self.local.get(a) in self.leader]
        if not receivers:
            hosted = [self.local[a] for a in agents or () if a in self.local]
            if hosted:
                return self._count_for(hosted, 'unknown_sender')
            self.rejected_unattributed['unknown_sender'] += 1
            return 'unknown_sender'
        x0 = np.asarray(x0, dtype=float)
        bad = self._check_values(x0, self.spec.leader_dim)
        if bad:
            return self._count_for(receivers, bad)
        tick = int(tick)
        x0 = x0.copy()
        reason = None
        for i in receivers:
            held = self.leader[i]
            if held and tick < next(reversed(held)):
                reason = reason or self._count_for([i], 'stale')
                continue
            if tick > limit:
                reason = reason or self._count_for([i], 'future')
                continue
            held[tick] = x0
            while len(held) > self.spec.history_ticks:
                held.popitem(last=False)
        return reason
