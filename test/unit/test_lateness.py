"""Late data is safe by construction: the delay bound, the delay-aware gain cap, skipping."""

import dataclasses

from mas_sync_ros.core.agent import LeaderCore, Sample
from mas_sync_ros.core.design import scenario_design
from mas_sync_ros.core.gains import delayed_loop_matrix, zoh_critical_gain, zoh_matrices
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.integrate import rk4_hold
from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _radius(m):
    return float(np.max(np.abs(np.linalg.eigvals(m))))


@pytest.mark.parametrize('delay', [1, 2, 3])
def test_delay_aware_critical_gain_is_the_stability_edge(delay):
    sc = load_scenario('paper_manipulators_30')
    design = scenario_design(sc)
    h = sc.simulation.control_period
    g = zoh_critical_gain(sc.plant, design, h, delay)
    ad, integral = zoh_matrices(sc.plant.A, np.eye(sc.plant.n), h)
    bk = integral @ design.state_injection(sc.plant.B)
    # Below the limit every loop with a delay of 0..D periods is stable; just above it the
    # loop with the longest delay is not.
    for d in range(delay + 1):
        assert _radius(delayed_loop_matrix(ad, bk, 0.99 * g, d)) < 1.0
    assert _radius(delayed_loop_matrix(ad, bk, 1.01 * g, delay)) > 1.0
    assert g < zoh_critical_gain(sc.plant, design, h, delay - 1)


def test_zero_delay_keeps_the_plain_zoh_limit():
    sc = load_scenario('paper_manipulators_30')
    design = scenario_design(sc)
    h = sc.simulation.control_period
    g = zoh_critical_gain(sc.plant, design, h)
    assert zoh_critical_gain(sc.plant, design, h, 0) == g
    ad, integral = zoh_matrices(sc.plant.A, np.eye(sc.plant.n), h)
    bk = integral @ design.state_injection(sc.plant.B)
    np.testing.assert_array_equal(delayed_loop_matrix(ad, bk, g, 0), ad - g * bk)


def test_the_gain_cap_follows_the_delay_bound():
    cap0 = GroupSpec.from_scenario(load_scenario('paper_manipulators_30'), [5]).gain_cap[0]
    cap1 = GroupSpec.from_scenario(
        load_scenario('paper_manipulators_30', ['max_delay_ticks=1']), [5]).gain_cap[0]
    assert 0 < cap1 < cap0


def _pair(max_delay):
    """Agent 3 of paper_manipulators_30 (hears agent 1 and agent 30) as a follower's core."""
    sc = load_scenario('paper_manipulators_30', [f'max_delay_ticks={max_delay}'])
    spec = GroupSpec.from_scenario(sc, [3])
    assert spec.sources_of(3) == (1, 30)
    return sc, GroupCore(spec, (sc.initial.leader + 0.1)[None, :])


def test_a_sample_older_than_the_bound_is_absent():
    sc, core = _pair(1)
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    for k in range(3):
        core.announce(live)
        core.control(live)
    assert core.tick == 3
    # Agent 1's sample of tick 1 is two ticks old at tick 3: beyond D = 1, so absent.
    assert core.offer_sample(1, Sample(1, sc.initial.leader.copy())) is None
    assert core.offer_sample(30, Sample(2, sc.initial.leader.copy())) is None
    core.announce(live)
    result = core.control(live).agent(0)
    assert result.neighbours_missing == 1  # agent 1
    assert result.late
    assert core.late_ticks[0] == 4  # the first three ticks had no input either
    assert core.max_used_age[0] == 1  # agent 30's sample of tick 2 at tick 3


def test_current_samples_are_not_late():
    sc, core = _pair(1)
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    core.announce(live)
    for src in (1, 30):
        assert core.offer_sample(src, Sample(0, sc.initial.leader.copy())) is None
    result = core.control(live).agent(0)
    assert not result.late and result.neighbours_missing == 0
    assert core.late_ticks[0] == 0 and core.max_used_age[0] == 0


def test_skip_to_integrates_open_loop_and_counts():
    sc, core = _pair(1)
    x = core.x.copy()
    assert core.skip_to(7) == 7
    h, substeps = sc.simulation.control_period, sc.simulation.substeps
    expected = x
    for _ in range(7):
        expected = rk4_hold(sc.plant.rhs, expected, h, substeps)
    np.testing.assert_array_equal(core.x, expected)
    assert core.tick == 7 and core.skipped_ticks == 7
    assert not np.isfinite(core.stamp).any()
    assert core.skip_to(5) == 0  # never backwards
    # The history restarts at the new tick: an old neighbour sample cannot be aligned.
    live = np.ones(sc.topology.n_arcs, dtype=bool)
    assert core.offer_sample(1, Sample(6, sc.initial.leader.copy())) is None
    core.announce(live)
    assert core.control(live).agent(0).neighbours_missing == 2


def run_delayed(sc, delay, accept, ticks, seed=1):
    """
    Step every agent of ``sc`` with all links up, every sample delivered ``delay`` ticks late.

    Each agent is a one-agent core, as a follower node runs it.  ``accept`` overrides the
    agents' delay bound (the cap stays the scenario's).  Returns the largest tracking error
    per tick and the agents.
    """
    n, topo, sim = sc.n_agents, sc.topology, sc.simulation
    xs = sc.initial.follower_states(n, seed)
    agents = [GroupCore(dataclasses.replace(GroupSpec.from_scenario(sc, [i + 1]),
                                            max_delay_ticks=accept), xs[[i]])
              for i in range(n)]
    leader = LeaderCore(sc.plant, sc.initial.leader, sim.control_period, sim.substeps)
    live = np.ones(topo.n_arcs, dtype=bool)
    arcs = topo.arcs[~topo.is_leader_arc]
    queue = []  # (due tick, receiving agent or 0 for the pins, source, payload)
    errs = []
    for k in range(ticks):
        queue.append((k + delay, 0, 0, (k, leader.output())))
        due, queue = [m for m in queue if m[0] <= k], [m for m in queue if m[0] > k]
        for _, dst, src, payload in due:
            if dst == 0:
                for a in agents:
                    if a.spec.pinned_ids:
                        a.offer_leader(payload[0], payload[1], newest_allowed=k + 1)
            else:
                agents[dst - 1].offer_sample(src, payload, newest_allowed=k + 1)
        published = [a.announce(live)[0] for a in agents]
        for src, dst in arcs:
            queue.append((k + delay, int(dst), int(src), published[src - 1]))
        due, queue = [m for m in queue if m[0] <= k], [m for m in queue if m[0] > k]
        for _, dst, src, payload in due:  # delay 0: this tick's samples, as in lockstep
            agents[dst - 1].offer_sample(src, payload, newest_allowed=k + 1)
        for a in agents:
            a.control(live)
        leader.step()
        errs.append(max(np.linalg.norm(a.x[0] - leader.x) for a in agents))
    return np.array(errs), agents


@pytest.mark.slow
def test_samples_three_ticks_late_diverge_without_the_bound_and_not_with_it():
    # The mechanism of the realtime divergence: time-aligned coupling through samples three
    # periods old, at gains the zero-delay cap allows, is an unstable delayed loop.
    sc = load_scenario('paper_manipulators_30')
    unbounded, _ = run_delayed(sc, delay=3, accept=49, ticks=150)
    assert unbounded[-1] > 1e3
    # With the bound (D = 1) such samples are absent: no coupling through them, no
    # divergence; the agents drift open loop and every tick is counted late.
    bounded_sc = load_scenario('paper_manipulators_30', ['max_delay_ticks=1'])
    bounded, agents = run_delayed(bounded_sc, delay=3, accept=1, ticks=150)
    assert bounded.max() < 10.0
    assert all(a.late_ticks[0] == 150 for a in agents)


@pytest.mark.slow
def test_one_tick_late_samples_track_as_well_as_lockstep():
    sc = load_scenario('paper_manipulators_30', ['max_delay_ticks=1'])
    late, agents = run_delayed(sc, delay=1, accept=1, ticks=300)
    ideal, _ = run_delayed(sc, delay=0, accept=1, ticks=300)
    assert ideal[-1] < 0.7 * ideal[0]  # converging
    assert late[-1] < 2.0 * ideal[-1]
    assert all(a.max_used_age[0] == 1 for a in agents)
