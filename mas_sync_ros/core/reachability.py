"""
Algorithm 1 as one agent's update rule, safe under link breaks and asynchrony.

The paper's Algorithm 1 lets agent ``i`` find ``l_i`` (is some pinning agent's path to me
up?) by exchanging reachability with its in-neighbours hop by hop.  Taken literally as a
boolean ``l_i = pinned OR any live in-neighbour's l_j``, iterated without reset, it is wrong
forever on a cycle after the cycle's only path from the leader breaks: the agents on the
cycle keep confirming each other (the *count-to-infinity* problem of distance-vector
routing).

Our announcement therefore carries the *time stamp of the leader sample it derives from*:

* a pinning agent whose leader arc is up announces ``stamp = now`` (``hops = 0``);
* any other agent announces the freshest stamp among the announcements last heard from its
  live in-neighbours (``hops`` = that neighbour's hops + 1);
* an announcement older than ``max_age`` is void: the agent is *not* reachable.

With one exchange per control period ``h`` (the sampled contract, see
:mod:`mas_sync_ros.core.simulate`), an agent ``d`` hops from a live pin carries a stamp
``(d - 1) h`` old, so:

* after a repair, an agent at hop distance ``d`` is announced reachable ``d - 1`` ticks
  later (it cannot be sooner: information travels one hop per exchange);
* after a break, a stale ``l = 1`` survives at most ``floor(max_age / h) + 1`` ticks,
  however the disconnected agents are wired (cycles included) and however many agents
  there are: stamps only age, nothing refreshes them without a live path;
* agents more than ``floor(max_age / h) + 1`` hops from every live pin are never announced
  reachable (a safe false negative; the default ``max_age`` covers ``N`` hops).

Stamps are seconds of the shared (simulation) clock, so the same rule is safe when the
exchanges are asynchronous: staleness is judged by the clock, not by counting messages.

:func:`announce` is vectorized over agents.  The simulator calls it for all ``N`` agents at
once; the follower node calls it for itself alone (``M = 1``) with its neighbours'
announcements as received: one implementation, two callers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

#: Stamp of "no fresh path to the leader".
NO_STAMP = -np.inf
#: Hop count of an agent that is not reachable.
UNREACHABLE_HOPS = -1
#: Start value of the minimum over hop counts (larger than any real one).
_NO_HOPS = np.iinfo(np.int64).max
#: Slack on time comparisons, [s]: sample times are sums of floats, and a stamp exactly
#: ``max_age`` old must not flip on rounding.
TIME_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class ReachabilityConfig:
    """
    Parameters of the announcement rule.

    Parameters
    ----------
    max_age : float
        Oldest leader stamp still accepted, [s].

    """

    max_age: float

    @staticmethod
    def for_hops(max_hops: int, control_period: float) -> 'ReachabilityConfig':
        """
        Accept paths of up to ``max_hops`` arcs when announcements move once per tick.

        The stamp of an agent ``d`` arcs from the leader is ``(d - 1)`` ticks old; half a tick
        of margin keeps the comparison away from rounding.
        """
        if max_hops < 1:
            raise ValueError('max_hops must be >= 1')
        return ReachabilityConfig(max_age=(max_hops - 1 + 0.5) * control_period)


def announce(now: float, pin_live: np.ndarray, edge_dst: np.ndarray,
             in_stamp: np.ndarray, in_hops: np.ndarray,
             max_age: float) -> Tuple[np.ndarray, np.ndarray]:
    """
    One announcement step for ``M`` agents.

    Parameters
    ----------
    now : float
        Current time, [s].
    pin_live : ndarray of bool, shape (M,)
        Whether each agent's leader arc is up now.
    edge_dst : ndarray of int, shape (E,)
        For each in-neighbour announcement heard over a *live* arc, the receiving agent's
        index ``0..M-1``.
    in_stamp : ndarray of float, shape (E,)
        Stamp of that announcement, [s] (``NO_STAMP`` if the neighbour was unreachable).
    in_hops : ndarray of int, shape (E,)
        Hop count of that announcement.
    max_age : float
        Oldest stamp accepted, [s].

    Returns
    -------
    stamp : ndarray of float, shape (M,)
        The new announcement's stamp (``NO_STAMP`` when not reachable).
    hops : ndarray of int, shape (M,)
        Arcs from the leader on the path the stamp came along (``UNREACHABLE_HOPS`` when not
        reachable; 0 for a live pin).

    """
    pin_live = np.asarray(pin_live, dtype=bool)
    m = pin_live.shape[0]
    edge_dst = np.asarray(edge_dst, dtype=np.int64)
    in_stamp = np.asarray(in_stamp, dtype=float)
    in_hops = np.asarray(in_hops, dtype=np.int64)
    stamp = np.empty(m)
    stamp.fill(NO_STAMP)
    hops = np.empty(m, dtype=np.int64)
    hops.fill(_NO_HOPS)
    if edge_dst.size:
        np.maximum.at(stamp, edge_dst, in_stamp)
        best = (in_stamp == stamp[edge_dst]) & np.isfinite(in_stamp)
        if np.count_nonzero(best):
            np.minimum.at(hops, edge_dst[best], in_hops[best] + 1)
    # A live pin announces now with 0 hops; otherwise a fresh stamp, or unreachable.
    void = ~(pin_live | (np.isfinite(stamp) & (now - stamp <= max_age + TIME_TOLERANCE_S)))
    stamp[void] = NO_STAMP
    hops[void] = UNREACHABLE_HOPS
    stamp[pin_live] = now
    hops[pin_live] = 0
    return stamp, hops


def is_reachable(stamp: np.ndarray) -> np.ndarray:
    """``l_i`` from announcement stamps."""
    return np.isfinite(np.asarray(stamp, dtype=float))
