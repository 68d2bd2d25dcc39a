"""The centralized simulator against independent computations."""

import gc
import json
import tracemalloc

from conftest import small_scenario_dict
from mas_sync_ros.core.gains import design_gains
from mas_sync_ros.core.graph import reachable
from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.metrics import summarize, write_run
from mas_sync_ros.core.scenario import load_scenario, scenario_from_dict
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
import numpy as np
import pytest
from scipy.integrate import solve_ivp


pytestmark = pytest.mark.unit

SUMMARY_KEYS = ('scenario', 'seed', 'protocol', 'gain', 'mode', 'horizon_s', 'n_agents',
                'final_max_error', 'final_max_relative_error', 'max_error_at',
                'mean_unreachable_agents', 'reachable_fraction', 'final_gains')
#: Gain cap of the adaptive runs compared with the reference (uncapped, a sampled adaptive
#: run diverges: see test_uncapped_adaptive_sampled_run_diverges).
CAP = 8.0


def reference_sampled(sc, seed, schedule):
    """
    Run the sampled contract written out agent by agent, with absolute states.

    Independent of the simulator's vectorized code: plain loops, absolute x_i (as a node
    holds them), its own RK4, its own announcement bookkeeping.
    """
    plant, ctl, sim, topo = sc.plant, sc.control, sc.simulation, sc.topology
    d = design_gains(plant, k_star=ctl.k_star)
    n_agents, h = topo.n_agents, sim.control_period
    max_age = (sc.max_hops() - 0.5) * h
    x0 = sc.initial.leader.copy()
    x = sc.initial.follower_states(n_agents, seed)
    gamma = np.full(n_agents, ctl.gamma0)
    stamp = [None] * n_agents
    errs = []
    n_ticks = int(round(sim.horizon / h))
    for k in range(n_ticks + 1):
        t = k * h
        live = schedule.state_at(t)
        new_stamp = [None] * n_agents
        for i in range(1, n_agents + 1):
            cands = []
            pinned = False
            for a, (s, dd) in enumerate(topo.arcs):
                if dd != i or not live[a]:
                    continue
                if s == 0:
                    pinned = True
                elif stamp[s - 1] is not None:
                    cands.append(stamp[s - 1])
            if pinned:
                new_stamp[i - 1] = t
            elif cands and t - max(cands) <= max_age + 1e-9:
                new_stamp[i - 1] = max(cands)
        stamp = new_stamp
        ell = [s is not None for s in stamp]
        if k % int(round(sim.record_period / h)) == 0:
            errs.append(np.linalg.norm(x - x0, axis=1))
        if k == n_ticks:
            break
        u = np.zeros((n_agents, plant.m))
        rates = np.zeros(n_agents)
        for i in range(1, n_agents + 1):
            xi = np.zeros(plant.n)
            for a, (s, dd) in enumerate(topo.arcs):
                if dd != i or not live[a]:
                    continue
                if s == 0:
                    xi += x0 - x[i - 1]
                elif ctl.protocol == 'plain' or (ell[i - 1] and ell[s - 1]) or (
                        ctl.protocol == 'hybrid' and not ell[i - 1]):
                    xi += x[s - 1] - x[i - 1]
            if ctl.gain == 'fixed':
                g = ctl.kappa
            else:
                rates[i - 1] = xi @ d.P @ xi
                g = min(gamma[i - 1] + rates[i - 1], CAP)
            u[i - 1] = g * (d.calK @ xi)
        dt = h / sim.substeps

        def f(z, uu):
            return plant.rhs(z, uu)

        for _ in range(sim.substeps):
            for arr, uu in ((x, u), (x0[None, :], None)):
                k1 = f(arr, uu)
                k2 = f(arr + 0.5 * dt * k1, uu)
                k3 = f(arr + 0.5 * dt * k2, uu)
                k4 = f(arr + dt * k3, uu)
                arr += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        gamma = np.minimum(gamma + h * rates, CAP)
    return np.array(errs)


@pytest.mark.parametrize('protocol', ['ntm', 'plain', 'hybrid'])
@pytest.mark.parametrize('gain', ['fixed', 'adaptive'])
def test_sampled_matches_independent_absolute_state_implementation(protocol, gain):
    sc = scenario_from_dict(small_scenario_dict(
        control={'protocol': protocol, 'gain': gain, 'gain_cap': CAP},
        simulation={'horizon': 3.0, 'substeps': 2}))
    res = simulate(sc, seed=5)
    ref = reference_sampled(sc, 5, res.schedule)
    np.testing.assert_allclose(res.error_norm, ref, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize('mode', ['sampled', 'continuous'])
def test_hybrid_is_its_own_protocol_in_both_modes(mode):
    # Agents 2 and 3 form a cycle behind the pin's arc 1 -> 2.  While that arc is down the
    # mapping isolates both and hybrid couples them to each other (as plain does); while
    # 2 is reachable and 3 is not (3 -> 2 up, 2 -> 3 down), plain lets 3 pull 2 and hybrid
    # does not (as the mapping).  So hybrid equals neither of the others.
    runs = {p: simulate(scenario_from_dict(small_scenario_dict(
        control={'protocol': p, 'gain': 'fixed'},
        simulation={'mode': mode, 'horizon': 4.0})), seed=5) for p in ('ntm', 'plain', 'hybrid')}
    assert np.array_equal(runs['ntm'].true, runs['hybrid'].true)  # the same links
    for other in ('ntm', 'plain'):
        assert np.abs(runs['hybrid'].error_norm - runs[other].error_norm).max() > 1e-3, other
    # The pinned agent 1 hears nobody else, so its error is the same under all three (to
    # rounding in the sampled mode, to the solver's step choices in the continuous one).
    atol = 1e-12 if mode == 'sampled' else 1e-6
    for other in ('ntm', 'plain'):
        np.testing.assert_allclose(runs['hybrid'].error_norm[:, 0], runs[other].error_norm[:, 0],
                                   rtol=0, atol=atol)


def test_sampled_approaches_continuous_as_period_shrinks():
    def run(**simulation):
        return simulate(scenario_from_dict(small_scenario_dict(
            control={'gain': 'fixed', 'kappa': 3.0},
            simulation={'horizon': 3.0, 'record_period': 0.1, **simulation})), seed=2)

    cont = run(mode='continuous')
    gaps = [np.abs(run(control_period=h).error_norm - cont.error_norm).max()
            for h in (0.02, 0.005)]
    # The sampled run's hold and one-hop-per-tick reachability both vanish as h -> 0.
    assert gaps[1] < gaps[0] / 2.5
    assert gaps[1] < 0.05


def test_all_links_up_converges_exponentially():
    data = small_scenario_dict(control={'gain': 'fixed', 'kappa': 5.0},
                               simulation={'horizon': 20.0})
    data['links'] = {'model': 'exponential', 'failure_rate': 1e-9, 'repair_rate': 1.0}
    res = simulate(scenario_from_dict(data), seed=1)
    err = res.error_norm.max(axis=1)
    assert err[-1] < 1e-4 * err[0]
    assert np.all(res.believed[20:]) and np.all(res.true)


def test_mapping_isolates_unreachable_agents():
    # Agent 3 hears only agent 2, whose only path (1 -> 2) is down from t = 0: with the
    # mapping, agent 3 gets no input, so its error follows the open-loop error dynamics.
    data = small_scenario_dict(control={'gain': 'fixed', 'protocol': 'ntm'},
                               simulation={'horizon': 2.0})
    up0 = [True, False, True, True]
    data['links'] = {'model': 'scripted', 'events': [], 'initial_up': up0}
    sc = scenario_from_dict(data)
    res = simulate(sc, seed=3)
    assert not res.believed[:, 1:].any() and not res.true[:, 1:].any()
    # Open-loop error dynamics of agent 2 and 3 from their initial errors.
    e0 = res.e[0, 1:].ravel()
    x00 = res.x0[0]

    def rhs(_t, y):
        x0, e = y[:4], y[4:].reshape(2, 4)
        de = e @ sc.plant.A.T + sc.plant.nonlinearity_diff(x0, e)
        return np.concatenate([sc.plant.rhs(x0[None, :])[0], de.ravel()])

    sol = solve_ivp(rhs, (0, 2.0), np.concatenate([x00, e0]), rtol=1e-10, atol=1e-12,
                    t_eval=res.t)
    np.testing.assert_allclose(res.e[:, 1:].reshape(len(res.t), -1), sol.y[4:].T, atol=1e-6)


def test_reproducible_and_replayable(tmp_path):
    sc = load_scenario('paper_manipulators_30', ['horizon=3'])
    a = simulate(sc, seed=11)
    b = simulate(sc, seed=11)
    np.testing.assert_array_equal(a.e, b.e)
    summary = write_run(a, tmp_path)
    saved = LinkSchedule.load(tmp_path / 'links.json', sc.topology)
    replay = simulate(sc, seed=11, schedule=saved)
    np.testing.assert_array_equal(replay.e, a.e)
    c = simulate(sc, seed=12)
    assert not np.array_equal(c.e, a.e)
    for key in SUMMARY_KEYS:
        assert key in summary
    on_disk = json.loads((tmp_path / 'summary.json').read_text())
    assert on_disk['final_max_error'] == pytest.approx(a.error_norm[-1].max())
    assert len(on_disk['reachable_fraction']) == 30


def test_trace_round_trip_and_true_reachability(tmp_path):
    sc = load_scenario('paper_manipulators_30', ['horizon=2'])
    res = simulate(sc, seed=4)
    write_run(res, tmp_path)
    tr = read_trace(tmp_path / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=1e-12)
    np.testing.assert_allclose(tr['x'][:, 0], res.x0)
    for r, t in enumerate(res.t):
        np.testing.assert_array_equal(tr['reachable_true'][r, 1:].astype(bool),
                                      reachable(sc.topology, res.schedule.state_at(t)))


def test_uncapped_adaptive_sampled_run_diverges_and_the_auto_cap_prevents_it():
    def run(cap):
        return summarize(simulate(scenario_from_dict(small_scenario_dict(
            control={'gain': 'adaptive', 'gain_cap': cap},
            simulation={'horizon': 3.0})), seed=5))

    assert run('none')['diverged']
    capped = run('auto')
    assert not capped['diverged']
    assert capped['max_applied_gain'] <= max(capped['gain_cap']) + 1e-12


def test_divergence_is_reported_not_raised():
    sc = load_scenario('paper_motors_4', ['gain=fixed', 'kappa=50', 'horizon=5'])
    res = simulate(sc, seed=1)
    s = summarize(res)
    assert s['diverged'] and s['final_max_error'] is None
    assert s['fixed_gain_zoh_ok'] is False
    assert s['diverged_at_s'] < 5.0


@pytest.mark.parametrize('name', ['paper_manipulators_30', 'paper_motors_4',
                                  'counterexample_3'])
@pytest.mark.parametrize('mode', ['sampled', 'continuous'])
def test_packaged_scenarios_run_in_both_modes(name, mode):
    res = simulate(load_scenario(name, [f'mode={mode}', 'horizon=1.5']), seed=1)
    s = summarize(res)
    assert s['mode'] == mode and not s['diverged']
    assert np.all(np.isfinite(res.e))


@pytest.mark.unit
def test_continuous_runs_keep_no_memory():
    """A continuous run frees what it allocated: a study of many runs stays flat."""
    # scipy 1.17's LSODA kept every solve_ivp call's work arrays (one call per link
    # segment): 235 MB per paper_manipulators_30 run, ~11 GB over check_claims.py --seeds 5;
    # three counterexample_3 runs kept 400 KiB here.
    sc = load_scenario('counterexample_3', ['mode=continuous', 'horizon=10'])
    simulate(sc, seed=1)  # imports, caches
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for seed in (1, 2, 3):
            simulate(sc, seed=seed)
        gc.collect()
        kept = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert kept < 64 * 1024, f'{kept} bytes kept by three continuous runs'
