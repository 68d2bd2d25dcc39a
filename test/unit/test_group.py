"""Grouped agents as one vectorized core against the per-agent oracle and the simulator."""

from mas_sync_ros.core.agent import LeaderCore, Sample
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest
from support.agent_oracle import AgentCore, AgentSpec

pytestmark = pytest.mark.unit

#: Agreement of the grouped core with AgentCores and with the simulator (absolute states).
TOLERANCE = 1e-12
THIRDS = [range(1, 11), range(11, 21), range(21, 31)]
ALL_30 = [range(1, 31)]


def _delay(delays, src, dst, group_of):
    """Ticks a sample of ``src`` takes to reach ``dst`` (0 inside a group)."""
    if group_of[src] == group_of[dst]:
        return 0
    return delays.get((src, group_of[dst]), 0) if delays else 0


def run_both(sc, seed, schedule, groups, delays=None):
    """
    Step AgentCores and GroupCores side by side, tick by tick, and compare every tick.

    ``delays[(src, g)]`` delays the samples of ``src`` to every agent of group ``g`` by that
    many ticks, for both worlds alike (between agents of one group there is no delay).
    Returns the error norms at the record ticks (as the simulator records them), the
    believed reachability there, and both worlds' cores.
    """
    n = sc.n_agents
    topo, sim = sc.topology, sc.simulation
    xs = sc.initial.follower_states(n, seed)
    agents = [AgentCore(AgentSpec.from_scenario(sc, i + 1), xs[i]) for i in range(n)]
    cores = [GroupCore.from_scenario(sc, list(g), seed) for g in groups]
    group_of = {a: gi for gi, g in enumerate(groups) for a in g}
    leader = LeaderCore(sc.plant, sc.initial.leader, sim.control_period, sim.substeps,
                        sc.observer_c)
    x0 = leader.x.copy()
    n_ticks = int(round(sim.horizon / sim.control_period))
    every = int(round(sim.record_period / sim.control_period))
    arcs = topo.arcs[~topo.is_leader_arc]
    published = {}
    errs, believed = [], []
    for k in range(n_ticks + 1):
        live = schedule.state_at(k * sim.control_period)
        y0 = leader.output()
        for a in agents:
            if 0 in a.spec.in_src:
                assert a.offer_leader(k, y0) is None
        for c in cores:
            if c.spec.pinned_ids:
                assert c.offer_leader(k, y0) is None
        own = [a.announce(live[list(a.spec.in_arcs)]) for a in agents]
        mine = [c.announce(live) for c in cores]
        for c, samples in zip(cores, mine):
            for a_id, s in zip(c.spec.agent_ids, samples):
                published[(a_id, k)] = s
                ref = own[a_id - 1]
                assert s.tick == ref.tick == k
                np.testing.assert_allclose(s.x, ref.x, rtol=0, atol=TOLERANCE)
                assert s.stamp == ref.stamp and s.hops == ref.hops, (a_id, k)
        for src, dst in arcs:
            d = _delay(delays, src, dst, group_of)
            if (src, k - d) in published:
                r = agents[dst - 1].offer_sample(int(src), published[(src, k - d)])
                assert r is None, r
        for gi, c in enumerate(cores):
            for src in c.spec.outside_sources:
                d = delays.get((src, gi), 0) if delays else 0
                if (src, k - d) in published:
                    assert c.offer_sample(src, published[(src, k - d)]) is None
        if k % every == 0:
            errs.append([np.linalg.norm(a.x - x0) for a in agents])
            believed.append([np.isfinite(a.stamp) for a in agents])
        if k == n_ticks:
            break
        ref = [a.control(live[list(a.spec.in_arcs)]) for a in agents]
        for c in cores:
            res = c.control(live)
            for row, a_id in enumerate(c.spec.agent_ids):
                want, got = ref[a_id - 1], res.agent(row)
                assert got.gain == pytest.approx(want.gain, rel=TOLERANCE, abs=TOLERANCE)
                assert (got.reachable, got.pinned, got.late, got.neighbours_used,
                        got.neighbours_missing) == (want.reachable, want.pinned, want.late,
                                                    want.neighbours_used,
                                                    want.neighbours_missing), (a_id, k)
                np.testing.assert_allclose(c.x[row], agents[a_id - 1].x, rtol=0,
                                           atol=TOLERANCE)
                assert c.gamma[row] == pytest.approx(agents[a_id - 1].gamma, rel=TOLERANCE)
        x0 = leader.step()
    for c in cores:
        for row, a_id in enumerate(c.spec.agent_ids):
            a = agents[a_id - 1]
            assert c.late_ticks[row] == a.late_ticks
            assert c.max_used_age[row] == a.max_used_age
            assert c.controlled_ticks == a.controlled_ticks
            assert c.rejected[row] == a.rejected
    return np.array(errs), np.array(believed), agents, cores


@pytest.mark.parametrize('name, sets, layouts', [
    ('paper_manipulators_30', ['horizon=2'], [THIRDS, ALL_30]),
    ('paper_manipulators_30', ['horizon=2', 'protocol=plain'], [THIRDS]),
    ('paper_manipulators_30', ['horizon=2', 'protocol=hybrid'], [THIRDS]),
    ('paper_manipulators_30', ['horizon=2', 'gain=fixed'], [THIRDS]),
    ('observer_counterexample_3', ['horizon=3'], [[(1, 2), (3,)], [(1, 2, 3)], [(2,)] + [
        (1,), (3,)]]),
    ('observer_manipulators_30', ['horizon=1'], [THIRDS]),
    ('observer_manipulators_30', ['horizon=1', 'protocol=hybrid'], [THIRDS]),
])
def test_groups_equal_agent_cores_and_the_sampled_simulator(name, sets, layouts):
    sc = load_scenario(name, sets + ['mode=sampled'])
    res = simulate(sc, seed=3)
    assert res.believed.any() and not res.believed.all()  # reachability changes (links fail)
    for groups in layouts:
        errs, believed, _, _ = run_both(sc, 3, res.schedule, groups)
        np.testing.assert_allclose(errs, res.error_norm, rtol=0, atol=TOLERANCE)
        np.testing.assert_array_equal(believed, res.believed)


def test_late_outside_samples_are_aligned_or_absent_as_in_agent_cores():
    # D = 1: samples from agents 1..10 reach the group 11..20 one tick late (used, aligned),
    # those from 21..30 two ticks late (absent); the group 21..30 hears 11..20 on time.
    sc = load_scenario('paper_manipulators_30', ['horizon=1', 'max_delay_ticks=1',
                                                 'mode=sampled'])
    schedule = sc.link_schedule(2)
    delays = {**{(s, 1): 1 for s in range(1, 11)}, **{(s, 1): 2 for s in range(21, 31)},
              **{(s, 0): 1 for s in range(11, 31)}}
    errs, _, agents, cores = run_both(sc, 2, schedule, THIRDS, delays)
    middle = cores[1]
    hears_late = [i for i, a in enumerate(middle.spec.agent_ids)
                  if set(middle.spec.sources_of(a)) & set(range(1, 11))]
    hears_absent = [i for i, a in enumerate(middle.spec.agent_ids)
                    if set(middle.spec.sources_of(a)) & set(range(21, 31))]
    assert hears_late and hears_absent
    # Late inputs were counted (while their links were up), and a used sample was one tick
    # old at most (two ticks old ones were absent, never used).
    assert all(middle.late_ticks[i] > 0 for i in hears_late + hears_absent)
    assert max(middle.max_used_age[i] for i in hears_late) == 1
    assert np.all(np.isfinite(errs))


def test_late_sample_one_tick_old_is_used_two_ticks_old_is_absent():
    # Agent 3 of paper_manipulators_30 hears agents 1 and 30 (outside the group {3}); D = 1.
    sc = load_scenario('paper_manipulators_30', ['max_delay_ticks=1'])
    spec = AgentSpec.from_scenario(sc, 3)
    assert set(spec.in_src) == {1, 30}
    ref = AgentCore(spec, sc.initial.leader + 0.1)
    group = GroupCore(GroupSpec.from_scenario(sc, [3]), (sc.initial.leader + 0.1)[None, :])
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    for _ in range(3):
        ref.announce(live[list(spec.in_arcs)])
        group.announce(live)
        ref.control(live[list(spec.in_arcs)])
        group.control(live)
    x_other = sc.initial.leader.copy()
    for core in (ref, group):
        assert core.offer_sample(1, Sample(1, x_other)) is None   # 2 ticks old at tick 3
        # 1 tick old, and announcing a fresh path, so the agent is reachable and uses it.
        assert core.offer_sample(30, Sample(2, x_other, stamp=0.02, hops=0)) is None
    ref.announce(live[list(spec.in_arcs)])
    group.announce(live)
    want = ref.control(live[list(spec.in_arcs)])
    got = group.control(live).agent(0)
    assert got.neighbours_missing == want.neighbours_missing == 1  # agent 1's sample
    assert got.late and want.late
    assert group.late_ticks[0] == ref.late_ticks == 4
    assert group.max_used_age[0] == ref.max_used_age == 1
    np.testing.assert_allclose(group.x[0], ref.x, rtol=0, atol=TOLERANCE)
    assert got.reachable and got.neighbours_used == 1 and not np.allclose(want.u, 0.0)
    np.testing.assert_allclose(got.u, want.u, rtol=0, atol=TOLERANCE)


def test_rejections_are_counted_per_receiving_agent_as_agent_cores_do():
    sc = load_scenario('paper_manipulators_30')
    group = GroupCore.from_scenario(sc, range(11, 21), 1)
    src = group.spec.outside_sources[0]
    receivers = group.spec.receivers_of(src)
    refs = {a: AgentCore(AgentSpec.from_scenario(sc, a), np.zeros(4)) for a in receivers}
    bad = [Sample(0, np.zeros(3)), Sample(0, np.full(4, np.nan)),
           Sample(0, np.zeros(4), stamp=float('nan')), Sample(5, np.zeros(4)),
           Sample(0, np.zeros(4), stamp=3.0)]
    for s in bad:
        want = {refs[a].offer_sample(src, s) for a in receivers}
        assert {group.offer_sample(src, s)} == want and None not in want
    assert group.offer_sample(src, Sample(1, np.zeros(4))) is None
    assert group.offer_sample(src, Sample(0, np.zeros(4))) == 'stale'
    for a in receivers:
        assert refs[a].offer_sample(src, Sample(1, np.zeros(4))) is None
        assert refs[a].offer_sample(src, Sample(0, np.zeros(4))) == 'stale'
        assert group.rejected[group.local_index(a)] == refs[a].rejected
    others = [a for a in group.spec.agent_ids if a not in receivers]
    assert all(not group.rejected[group.local_index(a)] for a in others)
    # A hosted agent's samples never come as messages; an unknown sender is unattributed.
    assert group.offer_sample(12, Sample(0, np.zeros(4))) == 'unknown_sender'
    assert group.rejected_unattributed['unknown_sender'] == 1
    # Agent 16 is the pin among 11..20; agent 12 is not pinned, as its AgentCore says too.
    assert group.spec.pinned_ids == (16,)
    assert group.offer_leader(0, np.zeros(4)) is None and group.has_leader_sample(0, 16)
    ref12 = AgentCore(AgentSpec.from_scenario(sc, 12), np.zeros(4))
    before = group.rejected[group.local_index(12)]['unknown_sender']
    assert group.offer_leader(0, np.zeros(4), agents=[12]) == ref12.offer_leader(
        0, np.zeros(4)) == 'unknown_sender'
    assert group.rejected[group.local_index(12)]['unknown_sender'] == before + 1
    assert group.offer_leader(0, np.zeros(3)) == 'wrong_length'
    assert group.rejected[group.local_index(16)] == {'wrong_length': 1}


def test_skip_to_and_join_at_equal_agent_cores():
    sc = load_scenario('paper_manipulators_30', ['max_delay_ticks=1'])
    ids = [3, 4, 5]
    refs = [AgentCore(AgentSpec.from_scenario(sc, a), sc.initial.leader + 0.1 * a)
            for a in ids]
    group = GroupCore(GroupSpec.from_scenario(sc, ids),
                      np.array([sc.initial.leader + 0.1 * a for a in ids]))
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    for r in refs:
        r.announce(live[list(r.spec.in_arcs)])
    group.announce(live)
    assert group.skip_to(7) == 7
    for r in refs:
        assert r.skip_to(7) == 7
    for row, r in enumerate(refs):
        np.testing.assert_allclose(group.x[row], r.x, rtol=0, atol=TOLERANCE)
    assert group.tick == 7 and group.skipped_ticks == 7
    assert not np.isfinite(group.stamp).any()
    group.join_at(20)
    assert group.tick == 20 and group.skip_to(5) == 0
    stats = group.statistics(1)
    assert stats['agent_id'] == 4 and stats['skipped_ticks'] == 7 and stats['tick'] == 20


def test_group_spec_rejects_bad_agent_lists():
    sc = load_scenario('counterexample_3')
    for ids in ([], [1, 1], [0], [4]):
        with pytest.raises(ValueError):
            GroupSpec.from_scenario(sc, ids)


def test_a_link_state_changed_in_place_is_seen_and_a_read_only_one_is_reused():
    # The core caches what a link state means; a writeable array the caller changes in place
    # (as the faults simulator does) must not be taken for the state seen before.
    sc = load_scenario('paper_manipulators_30')
    spec = AgentSpec.from_scenario(sc, 3)
    group = GroupCore(GroupSpec.from_scenario(sc, [3]), (sc.initial.leader + 0.1)[None, :])
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    assert group.missing_sources(0, live) == [1, 30]
    live[spec.in_arcs[list(spec.in_src).index(30)]] = False
    assert group.missing_sources(0, live) == [1]
    frozen = live.copy()
    frozen.flags.writeable = False
    assert group.missing_sources(0, frozen) == [1]
    assert group.missing_sources(0, frozen) == [1]
    live[:] = False
    assert group.missing_sources(0, live) == []


def test_gains_are_the_ticks_own_and_change_nothing():
    sc = load_scenario('paper_manipulators_30', ['horizon=1', 'mode=sampled'])
    schedule = sc.link_schedule(2)
    core = GroupCore.from_scenario(sc, THIRDS[1], 2)
    for k in range(5):
        live = schedule.state_at(k * sc.simulation.control_period)
        core.announce(live)
        before = (core.tick, core.x.copy(), core.gamma.copy(), core.late_ticks.copy(),
                  core.controlled_ticks)
        gains = core.gains(live)
        assert core.tick == before[0] and core.controlled_ticks == before[4]
        for now, then in zip((core.x, core.gamma, core.late_ticks), before[1:4]):
            np.testing.assert_array_equal(now, then)
        np.testing.assert_array_equal(core.control(live).gain, gains)


class _Delivery:
    """An input delivery for the tests: every sample on time, or none at all."""

    def __init__(self, deliver):
        self.deliver = deliver

    def delivered(self, arc, tick, upto):
        return self.deliver and tick <= upto

    def ideal(self, arc, upto, max_delay):
        return upto


@pytest.mark.parametrize('deliver', [True, False])
def test_an_input_delivery_decides_which_held_samples_the_core_uses(deliver):
    # Delivering everything on time is the core's own selection; delivering nothing leaves
    # every input absent (nobody reachable, nothing used) and every live input late.
    sc = load_scenario('paper_manipulators_30', ['horizon=1', 'mode=sampled'])
    schedule = sc.link_schedule(2)
    spec = GroupSpec.from_scenario(sc, THIRDS[0])
    xs = sc.initial.follower_states(sc.n_agents, 2)[:10]
    plain, seam = GroupCore(spec, xs), GroupCore(spec, xs, _Delivery(deliver))
    leader = LeaderCore(sc.plant, sc.initial.leader, sc.simulation.control_period,
                        sc.simulation.substeps)
    reached = False
    for k in range(20):
        live = schedule.state_at(k * sc.simulation.control_period)
        for core in (plain, seam):
            assert core.offer_leader(k, leader.output()) is None
            core.announce(live)
        reached |= bool(np.isfinite(plain.stamp).any())
        want, got = plain.control(live), seam.control(live)
        leader.step()
        if deliver:
            np.testing.assert_array_equal(seam.x, plain.x)
            np.testing.assert_array_equal(got.late, want.late)
        else:
            assert not np.isfinite(seam.stamp).any() and not got.arc_used.any()
            assert not got.pinned.any()
            heard = np.zeros(10, dtype=bool)
            heard[got.arc_dst[live[spec.arc_index]]] = True
            np.testing.assert_array_equal(got.late, heard)
    assert reached  # the core without a model had inputs to use
