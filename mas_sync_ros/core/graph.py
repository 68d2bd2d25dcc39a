"""
Graph conventions, reachability from the leader, the mapping beta, Laplacians.

Conventions (fixed for the whole project):

* agents are numbered ``1..N`` as in the paper; the leader (virtual reference) is ``0``;
* an *arc* ``(j, i)`` means ``i`` hears ``j``, i.e. ``alpha[i, j] = 1`` (paper N2);
* arcs ``(0, i)`` are the leader -> pinning-agent links; they fail like any other link;
* a topology is a fixed, ordered array of arcs; which of them are up at a time is a boolean
  mask over that array (see :mod:`mas_sync_ros.core.links`).

Matrices use 0-based indices ``i - 1`` for agent ``i``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Optional, Tuple

import numpy as np

from .errors import ScenarioError

LEADER = 0


@dataclass(frozen=True, eq=False)
class Topology:
    """
    The healthy (union) graph: ``N`` agents and an ordered array of arcs.

    Parameters
    ----------
    n_agents : int
        Number of followers ``N``.
    arcs : ndarray of int, shape (E, 2)
        Rows ``(src, dst)``: ``dst`` hears ``src``; ``src = 0`` is the leader.

    """

    n_agents: int
    arcs: np.ndarray

    def __post_init__(self) -> None:
        arcs = np.array(self.arcs, dtype=np.int64).reshape(-1, 2)
        n = int(self.n_agents)
        if n < 1:
            raise ScenarioError(f'agents: need at least one agent, got {n}')
        for k, (src, dst) in enumerate(arcs):
            if not 0 <= src <= n or not 1 <= dst <= n:
                raise ScenarioError(
                    f'arcs[{k}]: ({src}, {dst}) has an agent id outside 0..{n} '
                    '(0 is the leader and may only be a source)')
            if src == dst:
                raise ScenarioError(f'arcs[{k}]: self-loop ({src}, {dst})')
        keys = arcs[:, 0] * (n + 1) + arcs[:, 1]
        # Python sets, not np.unique, here and below: in numpy 2 np.unique imports numpy.ma
        # (1.7 MB resident in every follower process).
        if len(set(keys.tolist())) != len(keys):
            raise ScenarioError('arcs: an arc is listed twice')
        arcs.setflags(write=False)
        object.__setattr__(self, 'n_agents', n)
        object.__setattr__(self, 'arcs', arcs)

    @property
    def n_arcs(self) -> int:
        """Return the number of arcs ``E`` (leader arcs included)."""
        return self.arcs.shape[0]

    @property
    def src(self) -> np.ndarray:
        """Source of each arc (0 = leader)."""
        return self.arcs[:, 0]

    @property
    def dst(self) -> np.ndarray:
        """Destination agent of each arc (1..N)."""
        return self.arcs[:, 1]

    @property
    def is_leader_arc(self) -> np.ndarray:
        """Mask of the leader -> pin arcs."""
        return self.arcs[:, 0] == LEADER

    @property
    def pins(self) -> np.ndarray:
        """Agents with a leader arc in the healthy graph (sorted)."""
        return np.array(sorted(set(self.dst[self.is_leader_arc].tolist())), dtype=np.int64)

    def arc_index(self, src: int, dst: int) -> int:
        """Index of arc ``src -> dst``; ScenarioError if it is not in the topology."""
        hit = np.nonzero((self.arcs[:, 0] == src) & (self.arcs[:, 1] == dst))[0]
        if len(hit) == 0:
            raise ScenarioError(f'arc ({src}, {dst}) is not in the topology')
        return int(hit[0])

    def in_arcs(self, agent: int) -> np.ndarray:
        """Return the indices of the arcs into ``agent`` (its leader arc included)."""
        return np.nonzero(self.dst == agent)[0]

    def out_degree(self, src: int) -> int:
        """Return how many distinct agents hear ``src`` in the healthy graph (0: the leader)."""
        return len(set(self.dst[self.src == src].tolist()))

    def in_degree(self) -> np.ndarray:
        """Healthy in-degree from agents (leader arcs excluded), shape (N,)."""
        return np.bincount(self.dst[~self.is_leader_arc] - 1, minlength=self.n_agents)

    def pinned(self) -> np.ndarray:
        """Healthy pin indicator ``iota`` (1 if the agent has a leader arc), shape (N,)."""
        return np.bincount(self.dst[self.is_leader_arc] - 1, minlength=self.n_agents) > 0


def reachable(topology: Topology, live: Optional[np.ndarray] = None) -> np.ndarray:
    """
    Centralized reachability ``l_i``: is there a live path from the leader to agent ``i``.

    Breadth-first search over the live arcs.  ``l_i = 1`` exactly when a pinning agent with a
    live leader arc reaches ``i`` (paper eq. b2 and Lemma 3).

    Parameters
    ----------
    topology : Topology
        The healthy graph.
    live : ndarray of bool, shape (E,), optional
        Which arcs are up (all by default).

    Returns
    -------
    ndarray of bool, shape (N,)

    """
    return hop_distance(topology, live) >= 0


def hop_distance(topology: Topology, live: Optional[np.ndarray] = None) -> np.ndarray:
    """
    Count the live arcs on a shortest path from the leader, -1 where unreachable.

    A pinned agent with a live leader arc has distance 1.
    """
    n = topology.n_agents
    mask = np.ones(topology.n_arcs, dtype=bool) if live is None else np.asarray(live, bool)
    src = topology.src[mask]
    dst = topology.dst[mask]
    # Level by level over all live arcs at once (numpy), not node by node in Python: for
    # 10,000 agents a Python walk took 10 ms per call, once per tick with changed links.
    dist = np.full(n + 1, -1, dtype=np.int64)
    dist[LEADER] = 0
    frontier = np.zeros(n + 1, dtype=bool)
    frontier[LEADER] = True
    level = 0
    while True:
        level += 1
        reached = dst[frontier[src]]
        reached = reached[dist[reached] < 0]
        if not len(reached):
            break
        dist[reached] = level
        frontier = np.zeros(n + 1, dtype=bool)
        frontier[reached] = True
    return dist[1:]


def has_spanning_tree(topology: Topology, live: Optional[np.ndarray] = None) -> bool:
    """Whether the live graph has a spanning tree rooted at the leader."""
    return bool(np.all(reachable(topology, live)))


def mapped_weights(topology: Topology, live: np.ndarray, ell: np.ndarray,
                   protocol: str = 'ntm') -> Tuple[np.ndarray, np.ndarray]:
    """
    Weights of the agent arcs and pin indicators after the network transformation mapping.

    ``beta_ij = alpha_ij (l_i AND l_j)`` (eqs. b1-b2) for protocol ``'ntm'``;
    ``beta = alpha`` for the ``'plain'`` baseline; for ``'hybrid'`` (not in the paper)
    ``beta_ij = alpha_ij`` where agent ``i`` is unreachable and ``alpha_ij l_j`` where it is
    reachable: a reachable agent drops its unreachable in-neighbours as under the mapping,
    unreachable agents keep plain consensus among themselves (with exact reachability a live
    in-neighbour of an unreachable agent is itself unreachable).  The pin term ``iota_i`` is
    the live leader arc in all three (a pinned agent with a live leader arc is reachable by
    definition).

    Parameters
    ----------
    topology : Topology
        The healthy graph.
    live : ndarray of bool, shape (E,)
        Which arcs are up.
    ell : ndarray of bool, shape (N,)
        Reachability of each agent (centralized or as announced by Algorithm 1).
    protocol : {'ntm', 'plain', 'hybrid'}
        With the mapping, without it, or with it for reachable receivers only.

    Returns
    -------
    weights : ndarray of float, shape (E,)
        ``beta`` on agent arcs, 0 on leader arcs.
    iota : ndarray of float, shape (N,)
        1 where the agent's leader arc is up.

    """
    live = np.asarray(live, dtype=bool)
    ell = np.asarray(ell, dtype=bool)
    leader = topology.is_leader_arc
    agent_live = live & ~leader
    if protocol in ('ntm', 'hybrid'):
        src_ok = np.where(leader, False, ell[np.maximum(topology.src, 1) - 1])
        dst_ok = ell[topology.dst - 1]
        if protocol == 'ntm':
            agent_live = agent_live & src_ok & dst_ok
        else:
            agent_live = agent_live & (src_ok | ~dst_ok)
    elif protocol != 'plain':
        raise ValueError(f'protocol must be ntm, plain or hybrid, got {protocol!r}')
    iota = np.zeros(topology.n_agents)
    np.add.at(iota, topology.dst[live & leader] - 1, 1.0)
    return agent_live.astype(float), np.minimum(iota, 1.0)


def unreachable_parts_strongly_connected(topology: Topology, live: np.ndarray) -> bool:
    """
    Whether every connected part of the unreachable agents' graph under hybrid is strong.

    Under protocol ``'hybrid'`` (exact reachability) the unreachable agents keep their live
    arcs among themselves, a Laplacian ``L_diamond``.  A positive diagonal ``Theta`` with
    ``sym(Theta L_diamond) >= 0`` exists when every weakly connected part of that graph is
    strongly connected (``Theta`` = the left null vectors of the parts), and for no directed
    chain: this is the check behind the divergence bound of the unreachable agents under
    hybrid (docs/claims.md).

    Parameters
    ----------
    topology : Topology
        The healthy graph.
    live : ndarray of bool, shape (E,)
        Which arcs are up.

    Returns
    -------
    bool
        True also when the unreachable agents have no arc among them (nothing couples).

    """
    ell = reachable(topology, live)
    weights, _ = mapped_weights(topology, live, ell, 'hybrid')
    agent = ~topology.is_leader_arc & (weights > 0) & ~ell[topology.dst - 1]
    n = topology.n_agents
    adj = np.zeros((n, n), dtype=bool)
    adj[topology.dst[agent] - 1, topology.src[agent] - 1] = True
    # Transitive closure (N is small): reach[i, j] = j reaches i over the live hybrid arcs.
    reach = adj | np.eye(n, dtype=bool)
    for k in range(n):
        reach |= reach[:, [k]] & reach[[k], :]
    both = reach & reach.T
    weak = adj | adj.T
    return bool(np.all(both[weak]))


def laplacian_matrices(topology: Topology, weights: np.ndarray,
                       iota: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Adjacency-derived ``L = D - A``, ``S = diag(iota)`` and ``H = L + S`` (N x N)."""
    n = topology.n_agents
    adj = np.zeros((n, n))
    agent = ~topology.is_leader_arc
    np.add.at(adj, (topology.dst[agent] - 1, topology.src[agent] - 1), weights[agent])
    lap = np.diag(adj.sum(axis=1)) - adj
    pin = np.diag(np.asarray(iota, dtype=float))
    return lap, pin, lap + pin


def theta_for(h_matrix: np.ndarray) -> np.ndarray:
    """
    Diagonal ``Theta`` with ``sym(Theta H) > 0`` for a nonsingular M-matrix ``H`` (Lemma 1).

    Uses Qu's construction ``theta_i = q_i / p_i`` with ``p = H^{-1} 1`` and
    ``q = H^{-T} 1`` (both positive for a nonsingular M-matrix).

    Raises
    ------
    ValueError
        If ``H`` is singular or not an M-matrix (some agent unreachable).

    """
    h_matrix = np.asarray(h_matrix, dtype=float)
    ones = np.ones(h_matrix.shape[0])
    try:
        p = np.linalg.solve(h_matrix, ones)
        q = np.linalg.solve(h_matrix.T, ones)
    except np.linalg.LinAlgError:
        raise ValueError('H is singular: some agent is not reachable from the leader') from None
    if np.any(p <= 0) or np.any(q <= 0):
        raise ValueError('H is not a nonsingular M-matrix')
    return np.diag(q / p)


def union_depth(topology: Topology) -> int:
    """Largest shortest-path hop count from the leader in the healthy graph."""
    dist = hop_distance(topology)
    if np.any(dist < 0):
        raise ScenarioError('arcs: the healthy graph has no spanning tree rooted at the leader')
    return int(dist.max())


def arcs_from_pairs(pairs: Iterable[Iterable[int]]) -> np.ndarray:
    """Convert an iterable of ``(src, dst)`` pairs to an ``(E, 2)`` int array."""
    return np.array([tuple(int(v) for v in p) for p in pairs], dtype=np.int64).reshape(-1, 2)


def clustered_arcs(n_agents: int, cluster_size: int = 8) -> np.ndarray:
    """
    Arcs of a generated graph shaped like ``paper_manipulators_30``'s, for any ``N``.

    Agents are split into consecutive clusters of ``cluster_size``; the first agent of each
    cluster is pinned (arc from the leader).  Inside a cluster, local agent ``j >= 1`` hears
    local agent ``(j - 1) // 2`` (a binary tree under the pin), the last agent and its parent
    hear each other (a 2-cycle) and local agent 2 also hears agent 1; cluster ``k``'s last
    agent feeds local agent 1 of cluster ``k + 1`` (a ring of clusters).  Deterministic: the
    graph depends on ``N`` and ``cluster_size`` only.

    Parameters
    ----------
    n_agents : int
        Number of followers ``N`` (>= 1).
    cluster_size : int
        Agents per cluster (>= 2); the last cluster takes the remainder.

    Returns
    -------
    ndarray of int, shape (E, 2)
        ``(src, dst)`` rows, leader arcs first.

    """
    if n_agents < 1 or cluster_size < 2:
        raise ScenarioError('generate: need agents >= 1 and cluster_size >= 2')
    starts = list(range(1, n_agents + 1, cluster_size))
    arcs = [(0, s) for s in starts]
    clusters = [list(range(s, min(s + cluster_size, n_agents + 1))) for s in starts]
    for members in clusters:
        for j in range(1, len(members)):
            arcs.append((members[(j - 1) // 2], members[j]))
        if len(members) >= 3:
            last, parent = members[-1], members[(len(members) - 2) // 2]
            if parent != members[0]:
                arcs.append((last, parent))
            arcs.append((members[1], members[2]))
    if len(clusters) > 1:
        for k, members in enumerate(clusters):
            nxt = clusters[(k + 1) % len(clusters)]
            if len(nxt) > 1 and (members[-1], nxt[1]) not in arcs:
                arcs.append((members[-1], nxt[1]))
    return arcs_from_pairs(dict.fromkeys(arcs))
