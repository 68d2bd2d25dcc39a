from mas_sync_ros.core.graph import (has_spanning_tree, hop_distance, laplacian_matrices,
                                     mapped_weights, reachable, theta_for, Topology,
                                     unreachable_parts_strongly_connected)
from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import pytest


pytestmark = pytest.mark.unit


def reachable_by_matrix_powers(topo, live):
    """Compute l_i by the paper's construction: sum_k A^k of the graph with the leader."""
    n = topo.n_agents
    adj = np.zeros((n + 1, n + 1))
    for (s, d), up in zip(topo.arcs, live):
        if up:
            adj[d, s] = 1.0
    total = np.zeros_like(adj)
    power = np.eye(n + 1)
    for _ in range(n + 1):
        power = np.minimum(power @ adj + power, 1.0)
        total += power
    return total[1:, 0] > 0


def random_topology(rng, n, p):
    arcs = [(0, int(i)) for i in rng.choice(np.arange(1, n + 1), size=2, replace=False)]
    arcs += [(j, i) for i in range(1, n + 1) for j in range(1, n + 1)
             if i != j and rng.random() < p]
    return Topology(n, np.array(arcs))


def test_bfs_reachability_agrees_with_matrix_powers():
    rng = np.random.default_rng(3)
    for _ in range(300):
        topo = random_topology(rng, int(rng.integers(2, 12)), 0.2)
        live = rng.random(topo.n_arcs) < 0.6
        np.testing.assert_array_equal(reachable(topo, live),
                                      reachable_by_matrix_powers(topo, live))


def test_mapping_splits_the_graph_as_lemma_3_says():
    rng = np.random.default_rng(4)
    for _ in range(200):
        topo = random_topology(rng, 10, 0.25)
        live = rng.random(topo.n_arcs) < 0.6
        ell = reachable(topo, live)
        w, iota = mapped_weights(topo, live, ell, 'ntm')
        agent = ~topo.is_leader_arc
        src_l = ell[np.maximum(topo.src, 1) - 1]
        dst_l = ell[topo.dst - 1]
        kept = agent & live & src_l & dst_l
        np.testing.assert_array_equal(w > 0, kept)  # arcs inside the reachable part kept
        assert not np.any(w[agent & ~(src_l & dst_l)])  # all others removed
        # Every pinned agent with a live leader arc is in the reachable part.
        assert np.all(ell[iota > 0])
        _, _, h = laplacian_matrices(topo, w, iota)
        star = np.nonzero(ell)[0]
        if len(star):
            # H restricted to the reachable part is a nonsingular M-matrix (Lemma 1 applies).
            theta = theta_for(h[np.ix_(star, star)])
            hs = h[np.ix_(star, star)]
            assert np.linalg.eigvalsh(theta @ hs + hs.T @ theta).min() > 0
        plain_w, _ = mapped_weights(topo, live, ell, 'plain')
        np.testing.assert_array_equal(plain_w > 0, agent & live)


def test_hybrid_couples_an_unreachable_pair_on_a_cycle():
    # Pin 1 -> 2, and the cycle 2 <-> 3 behind it; the arc 1 -> 2 is down, so 2 and 3 are
    # unreachable and hear only each other.
    topo = Topology(3, np.array([(0, 1), (1, 2), (2, 3), (3, 2)]))
    live = np.array([True, False, True, True])
    ell = reachable(topo, live)
    np.testing.assert_array_equal(ell, [True, False, False])
    w, iota = mapped_weights(topo, live, ell, 'hybrid')
    np.testing.assert_array_equal(w, [0, 0, 1, 1])
    np.testing.assert_array_equal(iota, [1, 0, 0])
    lap, _, h = laplacian_matrices(topo, w, iota)
    np.testing.assert_array_equal(h, [[1, 0, 0], [0, 1, -1], [0, -1, 1]])
    # The mapping isolates both; plain keeps the same two arcs (nothing else is live).
    np.testing.assert_array_equal(mapped_weights(topo, live, ell, 'ntm')[0], [0, 0, 0, 0])
    np.testing.assert_array_equal(mapped_weights(topo, live, ell, 'plain')[0], [0, 0, 1, 1])


def test_hybrid_drops_an_unreachable_in_neighbour_of_a_reachable_agent():
    # 1 is pinned and also hears 2; 2 hears 3; nothing reachable feeds 2 or 3.
    topo = Topology(3, np.array([(0, 1), (2, 1), (3, 2)]))
    live = np.ones(3, dtype=bool)
    ell = reachable(topo, live)
    np.testing.assert_array_equal(ell, [True, False, False])
    w, _ = mapped_weights(topo, live, ell, 'hybrid')
    np.testing.assert_array_equal(w, [0, 0, 1])      # 2 -> 1 dropped, 3 -> 2 kept
    np.testing.assert_array_equal(mapped_weights(topo, live, ell, 'ntm')[0], [0, 0, 0])
    np.testing.assert_array_equal(mapped_weights(topo, live, ell, 'plain')[0], [0, 1, 1])
    # With announced (possibly stale) reachability the rule is per receiver: an agent that
    # believes itself unreachable keeps every live arc, even from a reachable neighbour.
    w, _ = mapped_weights(topo, live, np.array([False, True, False]), 'hybrid')
    np.testing.assert_array_equal(w, [0, 1, 0])


def test_hybrid_splits_the_graph_into_the_mapped_reachable_part_and_plain_rest():
    rng = np.random.default_rng(11)
    for _ in range(200):
        topo = random_topology(rng, 10, 0.25)
        live = rng.random(topo.n_arcs) < 0.6
        ell = reachable(topo, live)
        w, iota = mapped_weights(topo, live, ell, 'hybrid')
        w_ntm, _ = mapped_weights(topo, live, ell, 'ntm')
        w_plain, _ = mapped_weights(topo, live, ell, 'plain')
        dst_l = ell[topo.dst - 1]
        # Reachable receivers: the mapping's arcs; unreachable receivers: plain's arcs.
        np.testing.assert_array_equal(w[dst_l], w_ntm[dst_l])
        np.testing.assert_array_equal(w[~dst_l], w_plain[~dst_l])
        _, _, h = laplacian_matrices(topo, w, iota)
        _, _, h_ntm = laplacian_matrices(topo, w_ntm, iota)
        star, dia = np.nonzero(ell)[0], np.nonzero(~ell)[0]
        # Block diagonal: no coupling between the parts in either direction, the reachable
        # block is the mapping's (Theorem 1's H_star), the other a Laplacian (rows sum to 0).
        assert not np.any(h[np.ix_(star, dia)]) and not np.any(h[np.ix_(dia, star)])
        np.testing.assert_array_equal(h[np.ix_(star, star)], h_ntm[np.ix_(star, star)])
        np.testing.assert_allclose(h[np.ix_(dia, dia)].sum(axis=1), 0.0)


def test_unreachable_parts_strong_for_a_cycle_not_for_a_chain():
    topo = Topology(3, np.array([(0, 1), (1, 2), (2, 3), (3, 2)]))
    cycle = np.array([True, False, True, True])     # 2 <-> 3 cut off: strongly connected
    chain = np.array([True, False, True, False])    # only 2 -> 3: a chain
    assert unreachable_parts_strongly_connected(topo, cycle)
    assert not unreachable_parts_strongly_connected(topo, chain)
    assert unreachable_parts_strongly_connected(topo, np.ones(4, bool))  # all reachable
    # For the cycle the left null vector of L_diamond gives sym(Theta L) >= 0; for the chain
    # no positive diagonal Theta does (det of sym(Theta L) = -theta_3^2 / 4 < 0).
    for live, ok in ((cycle, True), (chain, False)):
        w, iota = mapped_weights(topo, live, reachable(topo, live), 'hybrid')
        lap = laplacian_matrices(topo, w, iota)[0][1:, 1:]
        thetas = np.vstack([np.ones(2), np.random.default_rng(0).uniform(0.01, 1, (500, 2))])
        best = max(np.linalg.eigvalsh(np.diag(th) @ lap + lap.T @ np.diag(th)).min()
                   for th in thetas)
        assert (best > -1e-12) == ok


def test_unknown_protocol_is_an_error():
    topo = Topology(2, np.array([(0, 1), (1, 2)]))
    with pytest.raises(ValueError, match='hybrid'):
        mapped_weights(topo, np.ones(2, bool), np.ones(2, bool), 'gossip')


def test_hop_distance_and_spanning_tree():
    topo = Topology(4, np.array([(0, 1), (1, 2), (2, 3), (3, 4), (1, 4)]))
    np.testing.assert_array_equal(hop_distance(topo), [1, 2, 3, 2])
    assert has_spanning_tree(topo)
    live = np.array([True, False, True, True, True])
    np.testing.assert_array_equal(reachable(topo, live), [True, False, False, True])
    assert not has_spanning_tree(topo, live)


def test_theta_rejects_singular_h():
    topo = Topology(2, np.array([(0, 1), (1, 2)]))
    w, iota = mapped_weights(topo, np.array([False, True]), np.zeros(2, bool), 'plain')
    _, _, h = laplacian_matrices(topo, w, iota)
    with pytest.raises(ValueError, match='singular'):
        theta_for(h)


def test_packaged_manipulator_graph_follows_the_text():
    sc = load_scenario('paper_manipulators_30')
    assert sc.n_agents == 30
    assert sc.topology.pins.tolist() == [1, 2, 16, 23]
    assert has_spanning_tree(sc.topology)
    # Sparse: every agent hears at most 2 agents.
    assert sc.topology.in_degree().max() <= 2
