"""
What the data tells of a second writer: two different payloads under one key.

One writer sends one sample per agent and tick, and one link state per effective time (a
republication is the same bytes).  Two different ones for one key can only come from two
writers, whatever their names, run ids or the graph say: :class:`ConflictTell` remembers
the newest keys of each source and counts the keys that came with a second payload.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Dict, Hashable

#: Keys remembered per source by default (ticks, or link-state times).
DEFAULT_WINDOW = 256


class ConflictTell:
    """
    Count keys of a source that came with two different payloads.

    Parameters
    ----------
    window : int
        Keys remembered per source (the oldest are forgotten first), so a hostile writer
        cannot grow the memory.

    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        if window < 1:
            raise ValueError(f'window must be at least 1, not {window}')
        self.window = int(window)
        self._seen: Dict[Hashable, OrderedDict] = {}
        #: Conflicting payloads so far, per source.
        self.conflicts: Dict[Hashable, int] = {}

    def offer(self, source: Hashable, key: Hashable, payload: bytes) -> bool:
        """Note ``payload`` for ``key`` of ``source``; True if another came for that key."""
        seen = self._seen.get(source)
        if seen is None:
            seen = self._seen[source] = OrderedDict()
        first = seen.get(key)
        if first is None:
            seen[key] = payload
            if len(seen) > self.window:
                seen.popitem(last=False)
            return False
        if first == payload:
            return False
        self.conflicts[source] = self.conflicts.get(source, 0) + 1
        return True

    @property
    def total(self) -> int:
        """Conflicting payloads over every source."""
        return sum(self.conflicts.values())
