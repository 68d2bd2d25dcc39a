"""The distributed observer of Sec. 5.2 in the simulator (the nodes do not run it yet)."""

from conftest import small_scenario_dict
from mas_sync_ros.core.agent import AgentSpec
from mas_sync_ros.core.errors import ScenarioError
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


def test_observer_validation_and_nodes_refuse_it():
    with pytest.raises(ScenarioError, match='observer.C: .*not observable'):
        scenario_from_dict(small_scenario_dict(observer={'C': [[0.0, 0.0, 0.0, 0.0]]}))
    with pytest.raises(ScenarioError, match='observer.C: needs 4 columns'):
        scenario_from_dict(small_scenario_dict(observer={'C': [[1.0, 0.0]]}))
    sc = load_scenario('observer_manipulators_30', ['horizon=1'])
    with pytest.raises(ScenarioError, match='simulator only'):
        AgentSpec.from_scenario(sc, 1)
    res = simulate(sc, seed=1)
    assert np.all(np.isfinite(res.e))
