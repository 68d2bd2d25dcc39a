"""The distributed observer of Sec. 5.2: gains in output space, simulator, one agent's core."""

from conftest import small_scenario_dict
from mas_sync_ros.core.agent import LeaderCore
from mas_sync_ros.core.control import omega
from mas_sync_ros.core.design import scenario_design
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.scenario import load_scenario, scenario_from_dict
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ANGLE_ONLY = [[1.0, 0.0, 0.0, 0.0]]


def test_observer_with_all_links_up_estimates_the_state():
    """Only the pin measures y0 = q1; with the links up every estimate converges to x0."""
    data = small_scenario_dict(observer={'C': ANGLE_ONLY},
                               control={'gain': 'fixed', 'kappa': 0.1, 'protocol': 'ntm'},
                               simulation={'horizon': 60.0, 'record_period': 0.5})
    data['links'] = {'model': 'exponential', 'failure_rate': 1e-9, 'repair_rate': 1.0}
    for mode in ('sampled', 'continuous'):
        data['simulation']['mode'] = mode
        res = simulate(scenario_from_dict(data), seed=1)
        err = res.error_norm.max(axis=1)
        assert err[-1] < 1e-3 * err[0], mode


def test_observer_injection_is_calk_c_not_b_calk():
    # The same scenario as followers and as observers gives different error trajectories.
    base = small_scenario_dict(control={'gain': 'fixed', 'kappa': 0.1},
                               simulation={'horizon': 2.0})
    obs = small_scenario_dict(observer={'C': ANGLE_ONLY}, control={'gain': 'fixed',
                                                                   'kappa': 0.1},
                              simulation={'horizon': 2.0})
    a = simulate(scenario_from_dict(base), seed=1)
    b = simulate(scenario_from_dict(obs), seed=1)
    assert not np.allclose(a.e, b.e)
    np.testing.assert_allclose(a.x0, b.x0)  # same external system / leader


def test_observer_validation():
    with pytest.raises(ScenarioError, match='observer.C: .*not observable'):
        scenario_from_dict(small_scenario_dict(observer={'C': [[0.0, 0.0, 0.0, 0.0]]}))
    with pytest.raises(ScenarioError, match='observer.C: needs 4 columns'):
        scenario_from_dict(small_scenario_dict(observer={'C': [[1.0, 0.0]]}))


def test_output_space_quantities_equal_the_state_space_ones():
    # omega = ||K zeta||_P^2 with zeta = C xi, and calK zeta = (calK C) xi, for random xi.
    sc = load_scenario('observer_counterexample_3')
    d = scenario_design(sc)
    xi = np.random.default_rng(4).normal(size=(50, 4))
    zeta = d.output(xi)
    assert zeta.shape == (50, 2)
    np.testing.assert_allclose(omega(zeta, d.omega_weight),
                               omega(xi, d.C.T @ d.K.T @ d.P @ d.K @ d.C), rtol=1e-12)
    np.testing.assert_allclose(zeta @ d.injection().T, xi @ d.state_injection().T,
                               rtol=1e-12, atol=1e-14)


def test_observer_agent_takes_outputs_only_from_the_leader():
    sc = load_scenario('observer_manipulators_30', ['horizon=1'])
    x0 = sc.initial.leader
    pinned = GroupCore(GroupSpec.from_scenario(sc, [1]), np.zeros((1, 4)))
    assert pinned.spec.is_observer and pinned.spec.leader_dim == 1
    # The full state is not what a measuring agent gets: rejected as wrong-sized.
    assert pinned.offer_leader(0, x0) == 'wrong_length'
    assert pinned.offer_leader(0, sc.observer_c @ x0) is None
    assert pinned.offer_leader(0, np.array([np.nan])) == 'non_finite'
    # An agent without a pin link does not measure y0 at all.
    other = GroupCore(GroupSpec.from_scenario(sc, [3]), np.zeros((1, 4)))
    assert other.offer_leader(0, sc.observer_c @ x0) == 'unknown_sender'
    leader = LeaderCore(sc.plant, x0, 0.01, 1, sc.observer_c)
    np.testing.assert_allclose(leader.output(), [x0[0]])
    assert LeaderCore(sc.plant, x0, 0.01, 1).output().shape == (4,)


@pytest.mark.parametrize('name', ['observer_manipulators_30', 'observer_counterexample_3'])
def test_packaged_observer_scenarios_couple_only_the_agents_that_can_reach_the_leader(name):
    """
    Under the mapping an observer that never believes itself reachable gets no injection.

    Its estimate then runs open loop, so its error trajectory is the same whatever the gain
    law (fixed or adaptive, different values) and its adaptive gain does not move; the
    agents that are coupled do depend on the gain law, and their adaptive gains move.
    """
    runs = {gain: simulate(load_scenario(name, ['horizon=1', 'protocol=ntm', f'gain={gain}']),
                           seed=1) for gain in ('fixed', 'adaptive')}
    fixed, adaptive = runs['fixed'], runs['adaptive']
    assert fixed.scenario.observer_c is not None
    np.testing.assert_array_equal(fixed.x0, adaptive.x0)  # one external system, one seed
    np.testing.assert_array_equal(fixed.believed, adaptive.believed)
    never = ~fixed.believed.any(axis=0)
    assert never.any() and not never.all()
    np.testing.assert_array_equal(fixed.e[:, never], adaptive.e[:, never])
    np.testing.assert_array_equal(adaptive.gain[-1, never], adaptive.gain[0, never])
    assert not np.allclose(fixed.e[:, ~never], adaptive.e[:, ~never])
    assert np.any(adaptive.gain[:, ~never] != adaptive.gain[0, ~never])


def test_small_observer_converges_under_faults_with_the_mapping_only():
    # The counterexample's cycle: every agent is reachable a third of the time, above this
    # observer's break-even fraction (decay 0.96 1/s vs growth 0.109 1/s).
    ends = {}
    for protocol in ('ntm', 'plain'):
        res = simulate(load_scenario('observer_counterexample_3', [f'protocol={protocol}']),
                       seed=1)
        err = res.error_norm.max(axis=1)
        ends[protocol] = err[-1] / err[0]
    assert ends['ntm'] < 1e-2
    assert ends['plain'] > 10 * ends['ntm']
