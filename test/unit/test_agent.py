"""One follower's core (a one-agent GroupCore, what a follower node runs) against the simulator."""

from conftest import small_scenario_dict
from mas_sync_ros.core.agent import LeaderCore, Sample
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.scenario import load_scenario, scenario_from_dict
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def run_lockstep(sc, seed, schedule, corrupt=None):
    """Step N one-agent cores and a LeaderCore tick by tick, exchanging samples as messages."""
    n = sc.n_agents
    topo = sc.topology
    sim = sc.simulation
    agents = [GroupCore.from_scenario(sc, [i + 1], seed) for i in range(n)]
    leader = LeaderCore(sc.plant, sc.initial.leader, sim.control_period, sim.substeps,
                        sc.observer_c)
    x0 = leader.x.copy()
    n_ticks = int(round(sim.horizon / sim.control_period))
    every = int(round(sim.record_period / sim.control_period))
    errs = []
    for k in range(n_ticks + 1):
        live = schedule.state_at(k * sim.control_period)
        for a in agents:
            if a.spec.pinned_ids:
                assert a.offer_leader(k, leader.output()) is None
        published = [a.announce(live)[0] for a in agents]
        for (src, dst) in topo.arcs[~topo.is_leader_arc]:
            sample = published[src - 1]
            if corrupt is not None:
                for bad in corrupt(k, src, dst, sample):
                    assert agents[dst - 1].offer_sample(int(src), bad) is not None
            assert agents[dst - 1].offer_sample(int(src), sample) is None
        if k % every == 0:
            errs.append([np.linalg.norm(a.x[0] - x0) for a in agents])
        if k == n_ticks:
            break
        for a in agents:
            a.control(live)
        x0 = leader.step()
    return np.array(errs), agents


@pytest.mark.parametrize('name, sets', [
    ('paper_manipulators_30', ['horizon=4']),
    ('paper_manipulators_30', ['horizon=4', 'protocol=plain', 'gain=fixed']),
    ('paper_motors_4', ['horizon=13']),
    ('paper_motors_4', ['horizon=6', 'protocol=hybrid', 'gain=fixed']),
    ('paper_manipulators_30', ['horizon=3', 'protocol=hybrid']),
    ('counterexample_3', ['horizon=4', 'gain=fixed']),
    # Local observers: the pins get y0 = C x0 only, the coupling compares outputs.
    ('observer_counterexample_3', ['horizon=4']),
    ('observer_counterexample_3', ['horizon=4', 'protocol=plain', 'gain=fixed']),
    ('observer_manipulators_30', ['horizon=3']),
])
def test_lockstep_agents_reproduce_the_sampled_simulator(name, sets):
    sc = load_scenario(name, sets)
    res = simulate(sc, seed=3)
    errs, _ = run_lockstep(sc, 3, res.schedule)
    # The agents hold absolute states, the simulator errors: equal to rounding.
    np.testing.assert_allclose(errs, res.error_norm, rtol=1e-7, atol=1e-9)


def test_malformed_samples_are_rejected_counted_and_harmless():
    sc = scenario_from_dict(small_scenario_dict(simulation={'horizon': 1.0}))
    res = simulate(sc, seed=2)

    def corrupt(k, src, dst, sample):
        if k % 7:
            return []
        return [Sample(sample.tick, np.full(3, 1.0)),                      # wrong length
                Sample(sample.tick, np.full(4, np.nan)),                   # NaN
                Sample(sample.tick, np.full(4, np.inf)),                   # Inf
                Sample(sample.tick, sample.x, stamp=float('nan')),         # bad announcement
                Sample(sample.tick, sample.x, stamp=sample.tick * 1.0 + 5),  # future stamp
                Sample(sample.tick + 5, sample.x)]                         # tick from the future

    errs, agents = run_lockstep(sc, 2, res.schedule, corrupt=corrupt)
    np.testing.assert_allclose(errs, res.error_norm, rtol=1e-7, atol=1e-9)
    for a in agents:
        if a.spec.agent_ids == (1,):
            continue  # agent 1 hears only the leader
        counts = a.rejected[0]
        for reason in ('wrong_length', 'non_finite', 'bad_announcement', 'future'):
            assert counts[reason] > 0
        assert np.all(np.isfinite(a.x))


def test_unknown_sender_and_stale_samples():
    sc = scenario_from_dict(small_scenario_dict())
    a = GroupCore(GroupSpec.from_scenario(sc, [2]), np.zeros((1, 4)))
    assert a.offer_sample(3, Sample(0, np.zeros(4))) is None
    assert a.offer_sample(1, Sample(0, np.zeros(4))) is None
    assert a.offer_sample(2, Sample(0, np.zeros(4))) == 'unknown_sender'  # itself
    assert a.offer_sample(7, Sample(0, np.zeros(4))) == 'unknown_sender'
    assert a.offer_leader(0, np.zeros(4)) == 'unknown_sender'  # agent 2 is not pinned
    # No hosted agent hears those senders: counted, but for none of them.
    assert a.rejected_unattributed == {'unknown_sender': 3} and not a.rejected[0]
    a.control(np.ones(sc.topology.n_arcs, bool))
    assert a.offer_sample(3, Sample(1, np.zeros(4))) is None
    assert a.offer_sample(3, Sample(0, np.zeros(4))) == 'stale'
    assert a.rejected[0] == {'stale': 1}
    with pytest.raises(ValueError, match='outside'):
        GroupSpec.from_scenario(sc, [4])


def test_missing_neighbour_data_means_not_available():
    # Agent 2 of the small scenario, all links up, but agent 1 never reports: it must not be
    # announced reachable nor use anything, and its state stays finite.
    sc = scenario_from_dict(small_scenario_dict())
    a = GroupCore(GroupSpec.from_scenario(sc, [2]), np.ones((1, 4)))
    up = np.ones(sc.topology.n_arcs, bool)
    for _ in range(20):
        s = a.announce(up)[0]
        r = a.control(up).agent(0)
        assert not np.isfinite(s.stamp)
        assert r.neighbours_used == 0 and r.neighbours_missing == 2
    assert np.all(np.isfinite(a.x))


def test_join_at_restarts_mid_run():
    sc = scenario_from_dict(small_scenario_dict())
    a = GroupCore(GroupSpec.from_scenario(sc, [1]), np.ones((1, 4)))
    a.join_at(120)
    assert a.tick == 120
    assert a.offer_leader(120, np.zeros(4)) is None
    up = np.ones(sc.topology.n_arcs, bool)
    s = a.announce(up)[0]
    assert s.tick == 120 and s.stamp == pytest.approx(1.2) and s.hops == 0
    r = a.control(up).agent(0)
    assert r.pinned and a.tick == 121
