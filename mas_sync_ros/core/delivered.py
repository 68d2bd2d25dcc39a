"""
A group's inputs under a delivery model: what the model delivers, arc by arc.

With an :class:`InputDelivery` (message loss and delay:
:class:`~mas_sync_ros.core.faults.FaultModel`) a :class:`~mas_sync_ros.core.group.GroupCore`
takes each arc's input from here instead of its own newest-usable rule: the arcs inside the
group are subject to the model too, so the hosted agents' announcements are kept by tick.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Dict, List, Optional, Protocol, Tuple

import numpy as np

from .graph import LEADER as LEADER_ID
from .groupspec import GroupSpec
from .intake import SampleIntake


class InputDelivery(Protocol):
    """
    Which held samples a receiver may use: the seam where message faults act.

    :class:`~mas_sync_ros.core.faults.FaultModel` is one.  Without a delivery model a
    :class:`~mas_sync_ros.core.group.GroupCore` uses the newest held sample within the delay bound.
    """

    def delivered(self, arc: int, tick: int, upto: int) -> bool:
        """Whether topology arc ``arc``'s sample of ``tick`` stands in for tick ``upto``."""

    def ideal(self, arc: int, upto: int, max_delay: int) -> Optional[int]:
        """Newest tick delivered on ``arc`` for ``upto`` within ``max_delay`` ticks, or None."""


class DeliveredInputs:
    """
    The inputs a delivery model gives a group's arcs (one per core made with a model).

    The group's history of states (tick -> states, (M, n)) is passed to each call: the
    model picks only ticks it holds.

    Parameters
    ----------
    spec : GroupSpec
        The group's configuration.
    intake : SampleIntake
        The samples the group holds, which the model picks from.
    delivery : InputDelivery
        Which held samples the receivers may use, arc by arc and tick by tick.

    """

    def __init__(self, spec: GroupSpec, intake: SampleIntake, delivery: InputDelivery) -> None:
        self.spec, self.intake, self.delivery = spec, intake, delivery
        # Every arc's topology index, source id and receiving row.
        self.arc_ids = [int(a) for a in spec.arc_index]
        self.arc_src_ids = [int(s) for s in spec.arc_src]
        self.arc_dst_rows = [intake.local[int(d)] for d in spec.arc_dst]
        #: The hosted agents' announcements (stamps, hops) by tick.
        self.own_announcements: 'OrderedDict[int, Tuple[np.ndarray, np.ndarray]]' = \
            OrderedDict()

    def keep_announcements(self, tick: int, stamp: np.ndarray, hops: np.ndarray) -> None:
        """Keep the hosted agents' announcements of ``tick`` for the arcs inside the group."""
        self.own_announcements[tick] = (stamp.copy(), hops.copy())
        while len(self.own_announcements) > self.spec.history_ticks:
            self.own_announcements.popitem(last=False)

    def pick(self, pos: int, upto: int, history: Dict[int, np.ndarray]) -> Optional[int]:
        """
        Newest tick the delivery model gives arc position ``pos`` for tick ``upto``, or None.

        The held entries of the arc's source within the delay bound and alignable with the
        history, of which the model delivers a tick by ``upto``
        (:meth:`InputDelivery.delivered`).
        """
        intake = self.intake
        src = self.arc_src_ids[pos]
        if src == LEADER_ID:
            held = intake.leader[self.arc_dst_rows[pos]]
        elif src in intake.local:
            held = self.own_announcements
        else:
            held = intake.samples[src]
        oldest = upto - self.spec.max_delay_ticks
        arc = self.arc_ids[pos]
        for tick in reversed(held):
            if tick < oldest:
                break
            if tick in history and self.delivery.delivered(arc, tick, upto):
                return tick
        return None

    def announce_inputs(self, k: int, history: Dict[int, np.ndarray], stamps: np.ndarray,
                        hops: np.ndarray, use: np.ndarray) -> None:
        """Fill the announcement inputs of tick ``k`` (stamps, hops, presence per arc)."""
        local, samples = self.intake.local, self.intake.samples
        for pos, src in enumerate(self.arc_src_ids):
            tick = self.pick(pos, k if src == LEADER_ID else k - 1, history)
            if tick is None:
                continue
            use[pos] = True
            if src == LEADER_ID:
                stamps[pos], hops[pos] = tick * self.spec.control_period, -1
            elif src in local:
                stamp, hop = self.own_announcements[tick]
                stamps[pos], hops[pos] = stamp[local[src]], hop[local[src]]
            else:
                sample = samples[src][tick]
                stamps[pos], hops[pos] = sample.stamp, sample.hops

    def control_inputs(self, k: int, history: Dict[int, np.ndarray], x_k: np.ndarray,
                       y_k: np.ndarray, inputs) -> None:
        """Fill the control inputs of tick ``k`` (the core's ``_ControlInputs``), arc by arc."""
        output = self.spec.design.output
        intake = self.intake
        local, samples, leader = intake.local, intake.samples, intake.leader
        for pos, src in enumerate(self.arc_src_ids):
            dst = self.arc_dst_rows[pos]
            tick = self.pick(pos, k, history)
            inputs.picked.append(tick)
            if tick is None:
                continue
            if src == LEADER_ID:
                if inputs.has_ref[dst]:
                    continue  # an agent's first leader arc decides (one per pin)
                y0 = leader[dst][tick]
                inputs.y_ref[dst] = y0 if tick == k else \
                    y0 - output(history[tick][dst]) + y_k[dst]
                inputs.has_ref[dst], inputs.ref_age[dst] = True, k - tick
                continue
            if src in local:
                x_src = history[tick][local[src]]
                stamp = self.own_announcements[tick][0][local[src]]
            else:
                sample = samples[src][tick]
                x_src, stamp = sample.x, sample.stamp
            inputs.rows[pos] = x_src if tick == k else x_src - history[tick][dst] + x_k[dst]
            inputs.avail[pos], inputs.src_stamp[pos], inputs.age[pos] = True, stamp, k - tick

    def late(self, k: int, live_e: np.ndarray, picked: List[Optional[int]]) -> np.ndarray:
        """
        Per hosted agent: whether a live input was older than the model delivers, or absent.

        What the model delivers late is on time: only a pick older than the model's ideal
        (or none where it delivers one) is late.
        """
        late = np.zeros(self.spec.size, dtype=bool)
        max_delay = self.spec.max_delay_ticks
        for pos, used in enumerate(picked):
            if not live_e[pos]:
                continue
            ideal = self.delivery.ideal(self.arc_ids[pos], k, max_delay)
            if ideal is not None and (used is None or used < ideal):
                late[self.arc_dst_rows[pos]] = True
        return late
