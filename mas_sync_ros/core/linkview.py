"""What one link state means for a group's arcs, computed once per state (LinkViews)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import numpy as np


@dataclass(frozen=True, eq=False)
class LinkView:
    """What one link state means for the hosted agents' arcs, computed once per state."""

    #: The group's arcs that are up, (E,).
    live_e: np.ndarray
    #: Of those, the arcs from agents, and from the leader, (E,).
    nbr_live: np.ndarray
    pin_live: np.ndarray
    #: Hosted agents (local index) with a leader arc up, (M,).
    pinned: np.ndarray
    #: Outside agents heard over at least one arc that is up.
    live_outside: Tuple[int, ...]
    #: Hosted agents (local index) with a leader arc up.
    live_pins: Tuple[int, ...]


class LinkViews:
    """
    A group's views of link states, the last one kept.

    Link states change a few times a second, ticks come 100 times: what a state means for
    the group's arcs is computed once per state (keyed by its bytes).

    Parameters
    ----------
    arc_index : ndarray, shape (E,)
        Topology index of each of the group's arcs.
    nbr : ndarray of bool, shape (E,)
        Whether an arc comes from an agent (not the leader).
    dst : ndarray, shape (E,)
        Receiving row of each arc.
    size : int
        Hosted agents ``M``.
    outside : dict
        Outside source id -> (its arc positions, their receiving rows).
    leader_arcs : dict
        Hosted row -> positions of its leader arcs.

    """

    def __init__(self, arc_index: np.ndarray, nbr: np.ndarray, dst: np.ndarray, size: int,
                 outside: Dict[int, Tuple[np.ndarray, np.ndarray]],
                 leader_arcs: Dict[int, np.ndarray]) -> None:
        self.arc_index, self.nbr, self.dst, self.size = arc_index, nbr, dst, size
        self.outside, self.leader_arcs = outside, leader_arcs
        self._view_key: Optional[bytes] = None
        self._view_live: Optional[np.ndarray] = None
        self._view_value: Optional[LinkView] = None

    def view(self, live: np.ndarray) -> LinkView:
        """Return the group's view of a full link state (cached for the last state seen)."""
        if live is self._view_live:
            # The same read-only array as last time (a stepper's link table hands out
            # read-only states): it cannot have changed, so no bytes to compare.
            return self._view_value
        live = np.asarray(live, dtype=bool)
        key = live.tobytes()
        if key == self._view_key:
            self._view_live = None if live.flags.writeable else live
            return self._view_value
        live_e = live[self.arc_index]
        nbr_live = live_e & self.nbr
        pin_live = live_e & ~self.nbr
        pinned = np.zeros(self.size, dtype=bool)
        pinned[self.dst[pin_live]] = True
        view = LinkView(
            live_e=live_e, nbr_live=nbr_live, pin_live=pin_live, pinned=pinned,
            live_outside=tuple(s for s, (pos, _) in self.outside.items() if live_e[pos].any()),
            live_pins=tuple(i for i, pos in self.leader_arcs.items() if live_e[pos].any()))
        for a in (live_e, nbr_live, pin_live, pinned):
            a.flags.writeable = False
        self._view_key, self._view_value = key, view
        self._view_live = None if live.flags.writeable else live
        return view
