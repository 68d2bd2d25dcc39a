"""Algorithm 1's announcement rule against the centralized BFS."""

from mas_sync_ros.core.graph import hop_distance, reachable, Topology
from mas_sync_ros.core.reachability import (announce, is_reachable, NO_STAMP,
                                            ReachabilityConfig, UNREACHABLE_HOPS)
import numpy as np
import pytest


pytestmark = pytest.mark.unit

H = 0.01  # control period [s]


class Network:
    """All agents running the rule once per tick, as in the sampled contract."""

    def __init__(self, topo, max_hops):
        self.topo = topo
        self.max_age = ReachabilityConfig.for_hops(max_hops, H).max_age
        self.stamp = np.full(topo.n_agents, NO_STAMP)
        self.hops = np.full(topo.n_agents, UNREACHABLE_HOPS)
        self.k = 0

    def tick(self, live):
        topo = self.topo
        leader = topo.is_leader_arc
        pin = np.zeros(topo.n_agents, bool)
        pin[topo.dst[live & leader] - 1] = True
        heard = live & ~leader
        src, dst = topo.src[heard] - 1, topo.dst[heard] - 1
        self.stamp, self.hops = announce(self.k * H, pin, dst, self.stamp[src],
                                         self.hops[src], self.max_age)
        self.k += 1
        return is_reachable(self.stamp)


def naive_boolean(topo, live, ell):
    """l_i = pinned OR any live in-neighbour's l_j, never reset: the broken reading."""
    out = ell.copy()
    for (s, d), up in zip(topo.arcs, live):
        if up and (s == 0 or ell[s - 1]):
            out[d - 1] = True
    return out


def test_cycle_after_break_naive_rule_stays_wrong_ours_recovers():
    # 0->1, 1->2, 2->3, 3->2 all up; then 1->2 fails.
    topo = Topology(3, np.array([(0, 1), (1, 2), (2, 3), (3, 2)]))
    up = np.ones(4, bool)
    broken = np.array([True, False, True, True])
    net = Network(topo, max_hops=3)
    ell_naive = np.zeros(3, bool)
    for _ in range(5):
        ell = net.tick(up)
        ell_naive = naive_boolean(topo, up, ell_naive)
    assert ell.all() and ell_naive.all()
    history = []
    for _ in range(50):
        history.append(net.tick(broken))
        ell_naive = naive_boolean(topo, broken, ell_naive)
    assert ell_naive.tolist() == [True, True, True]  # wrong forever on the 2 <-> 3 cycle
    truth = reachable(topo, broken)
    assert truth.tolist() == [True, False, False]
    wrong = [k for k, ell in enumerate(history) if not np.array_equal(ell, truth)]
    assert max(wrong) + 1 <= 3 - 1  # stale belief lasts at most max_hops - 1 ticks


def random_topology(rng, n):
    pins = rng.choice(np.arange(1, n + 1), size=int(rng.integers(1, 4)), replace=False)
    arcs = [(0, int(p)) for p in pins]
    # A random spanning structure from the pins plus random extra arcs (cycles included).
    order = rng.permutation([i for i in range(1, n + 1) if i not in pins])
    placed = list(pins)
    for i in order:
        arcs.append((int(rng.choice(placed)), int(i)))
        placed.append(i)
    for _ in range(n):
        s, d = rng.integers(1, n + 1, size=2)
        if s != d and (int(s), int(d)) not in arcs:
            arcs.append((int(s), int(d)))
    return Topology(n, np.array(arcs))


def test_agrees_with_bfs_over_thousands_of_random_switches():
    """
    After each switch, with links then held, the rule reaches BFS's answer in bounded time.

    Measured bounds (asserted): a stale 'reachable' clears within max_hops - 1 ticks of the
    break; a repair is learned within (new hop distance - 1) ticks.  With max_hops = N no
    reachable agent is ever missed once settled.
    """
    rng = np.random.default_rng(2024)
    switches = 0
    worst_false_pos = 0
    worst_false_neg_excess = -10
    for _ in range(60):
        n = int(rng.integers(3, 25))
        topo = random_topology(rng, n)
        net = Network(topo, max_hops=n)
        live = rng.random(topo.n_arcs) < 0.6
        for _ in range(2 * n):
            net.tick(live)
        for _ in range(40):
            flip = rng.random(topo.n_arcs) < 0.2
            live = live ^ flip
            switches += int(flip.sum())
            truth = reachable(topo, live)
            dist = hop_distance(topo, live)
            first_ok = np.full(n, -1)
            last_fp = np.full(n, -1)
            for k in range(2 * n + 2):
                ell = net.tick(live)
                fp = ell & ~truth
                last_fp[fp] = k
                newly = (first_ok < 0) & (ell == truth)
                first_ok[newly] = k
                first_ok[ell != truth] = -1
            assert np.array_equal(ell, truth), 'did not settle on the BFS answer'
            worst_false_pos = max(worst_false_pos, int(last_fp.max()) + 1)
            assert last_fp.max() + 1 <= n - 1
            repaired = truth & (first_ok > 0)
            if np.any(repaired):
                excess = first_ok[repaired] - (dist[repaired] - 1)
                worst_false_neg_excess = max(worst_false_neg_excess, int(excess.max()))
                assert np.all(excess <= 0)
            # Hop counts of reachable agents equal the BFS distance once settled.
            np.testing.assert_array_equal(net.hops[truth] + 1, dist[truth])
    assert switches > 2000
    assert worst_false_pos >= 1  # the stale window does occur, so the bound is exercised


def test_max_hops_bounds_the_stale_window_independently_of_n():
    # A long chain with a cycle at the end: with max_hops = 3 the stale belief on the cycle
    # clears in at most 2 ticks, whatever N is; agents beyond 3 hops are never believed
    # reachable (safe false negative).
    for n in (5, 20, 60):
        arcs = [(0, 1)] + [(i, i + 1) for i in range(1, n)] + [(n, n - 1)]
        topo = Topology(n, np.array(arcs))
        net = Network(topo, max_hops=3)
        up = np.ones(len(arcs), bool)
        for _ in range(n + 2):
            ell = net.tick(up)
        assert ell.tolist() == [True] * 3 + [False] * (n - 3)
        cut = up.copy()
        cut[0] = False
        stale = [net.tick(cut).any() for _ in range(10)]
        assert sum(stale) <= 2 and not any(stale[2:])


def test_asynchronous_stamps_expire_by_the_clock():
    # One agent hearing a neighbour whose last announcement is old: void once past max_age,
    # however often it is re-heard.
    stamp, hops = announce(1.0, np.array([False]), np.array([0]), np.array([0.5]),
                           np.array([2]), max_age=0.6)
    assert stamp[0] == 0.5 and hops[0] == 3
    stamp, hops = announce(1.2, np.array([False]), np.array([0]), np.array([0.5]),
                           np.array([2]), max_age=0.6)
    assert not is_reachable(stamp)[0] and hops[0] == UNREACHABLE_HOPS
    # The freshest of several neighbours wins; ties go to the fewest hops.
    stamp, hops = announce(1.0, np.array([False]), np.array([0, 0, 0]),
                           np.array([0.9, 0.95, 0.95]), np.array([1, 4, 2]), max_age=0.6)
    assert stamp[0] == 0.95 and hops[0] == 3
