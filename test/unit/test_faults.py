"""Message loss and delay at the receivers (core/faults.py): one model, simulator and nodes."""

import re

from mas_sync_ros.core import faults, simulate_faults
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.faults import FaultConfig, FaultModel
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.tool import cli
import numpy as np
import pytest
from support.events import run_events

pytestmark = pytest.mark.unit

TOLERANCE = 1e-12
THIRDS = [range(1, 11), range(11, 21), range(21, 31)]


def test_the_model_off_through_the_fault_path_equals_the_vector_simulator(monkeypatch):
    # The receivers' fault path with nothing dropped or delayed is the ordinary contract.
    sc = load_scenario('paper_manipulators_30', ['horizon=3'])
    ref = simulate(sc, seed=3)
    monkeypatch.setattr(FaultModel, 'for_seed', staticmethod(
        lambda config, seed: FaultModel(loss=0.0, delay_ticks=0, key=99)))
    res = simulate_faults.simulate_sampled_with_faults(sc, 3, ref.schedule, ref.design,
                                                       ref.gain_cap, None)
    assert res.believed.any() and not res.believed.all()
    np.testing.assert_allclose(res.error_norm, ref.error_norm, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.believed, ref.believed)
    np.testing.assert_allclose(res.gain, ref.gain, rtol=1e-12)


@pytest.mark.parametrize('name, sets, layouts', [
    ('counterexample_3', ['horizon=3', 'loss=0.2'], [[(1, 2), (3,)], [(1,), (2,), (3,)]]),
    ('counterexample_3', ['horizon=3', 'loss=0.1', 'max_delay_ticks=2', 'delay_ticks=2'],
     [[(1, 2, 3)], [(1,), (2,), (3,)]]),
    ('paper_manipulators_30', ['horizon=1', 'loss=0.05', 'max_delay_ticks=1',
                               'delay_ticks=1'], [THIRDS]),
    ('paper_manipulators_30', ['horizon=1', 'loss=0.2', 'protocol=plain'], [THIRDS]),
    ('observer_counterexample_3', ['horizon=2', 'loss=0.1'], [[(1, 2), (3,)]]),
])
def test_lossy_lockstep_steppers_equal_the_simulation_in_any_layout(name, sets, layouts):
    # What the nodes run (GroupSteppers fed in random order, any grouping of the agents)
    # equals the simulation with the same seed; no injected loss or delay counts as late.
    sc = load_scenario(name, sets)
    assert sc.faults.active
    res = simulate(sc, seed=2)
    assert res.extra['faults']['loss'] == sc.faults.loss
    clean = simulate(load_scenario(name, sets[:1] + ['loss=0', 'delay_ticks=0']), seed=2)
    assert np.abs(res.error_norm - clean.error_norm).max() > 1e-6  # the faults matter
    for groups in layouts:
        errs, believed = run_events(sc, 2, groups, np.random.default_rng(len(groups)))
        np.testing.assert_allclose(errs, res.error_norm, rtol=0, atol=TOLERANCE)
        np.testing.assert_array_equal(believed, res.believed)


def test_drops_are_seeded_per_arc_and_tick_and_have_the_rate():
    model = FaultModel.for_seed(FaultConfig(loss=0.05), seed=7)
    again = FaultModel.for_seed(FaultConfig(loss=0.05), seed=7)
    other = FaultModel.for_seed(FaultConfig(loss=0.05), seed=8)
    grid = [(a, t) for a in range(47) for t in range(3000)]
    drops = np.array([model.dropped(a, t) for a, t in grid])
    assert np.array_equal(drops, [again.dropped(a, t) for a, t in reversed(grid)][::-1])
    assert not np.array_equal(drops, [other.dropped(a, t) for a, t in grid])
    assert drops.mean() == pytest.approx(0.05, rel=0.1)
    per_arc = drops.reshape(47, 3000).mean(axis=1)
    assert per_arc.min() > 0.02 and per_arc.max() < 0.09
    assert FaultModel.for_seed(FaultConfig(), seed=7) is None  # switched off
    delayed = FaultModel.for_seed(FaultConfig(delay_ticks=2), seed=7)
    assert not delayed.delivered(0, 10, 11) and delayed.delivered(0, 10, 12)
    assert delayed.ideal(0, 12, 3) == 10 and delayed.ideal(0, 1, 3) is None


@pytest.mark.parametrize('sets, match', [
    (['loss=-0.1'], 'faults.loss: must be a finite number >= 0 and <= 1, got -0.1'),
    (['loss=1.5'], 'faults.loss: must be a finite number >= 0 and <= 1, got 1.5'),
    (['loss=often'], "faults.loss: must be a finite number >= 0 and <= 1, got 'often'"),
    (['delay_ticks=2'], 'faults.delay_ticks: 2 is more than simulation.max_delay_ticks'),
    (['delay_ticks=1.5', 'max_delay_ticks=2'], 'faults.delay_ticks: must be an integer'),
    (['faults.jitter=1'], '--set faults.jitter: no such scenario key'),
])
def test_fault_keys_are_validated(sets, match):
    with pytest.raises(ScenarioError, match=re.escape(match)):
        load_scenario('counterexample_3', sets)


def test_continuous_mode_refuses_the_fault_model(tmp_path, capsys):
    sc = load_scenario('counterexample_3', ['mode=continuous', 'loss=0.1'])
    with pytest.raises(ScenarioError, match='simulation.mode continuous has none'):
        simulate(sc)
    assert cli.main(['simulate', 'counterexample_3', '--set', 'mode=continuous', '--set',
                     'faults.loss=0.1', '--out', str(tmp_path / 'run'), '--quiet']) == 2
    assert capsys.readouterr().err.startswith('mas-sync: error: faults:')


def test_the_stream_of_the_model_is_its_own():
    # A fixed stream id: drops do not move when other random streams are added.
    assert faults.STREAM_FAULTS not in (1, 2, 3)
