"""A lockstep distributed run with message loss and delay equals the simulation (one model)."""

from importlib import resources
import json

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.spawner import plan, supervise
import numpy as np
import pytest
from support import runs
import yaml

pytestmark = pytest.mark.system


def test_lossy_delayed_lockstep_run_equals_the_simulation(prefix, tmp_path):
    # Agents 1 and 2 in one follower_group (the arc 2 -> 1 in memory), 3 on its own: the
    # model drops and delays on hosted and outside arcs alike, as the simulator does.
    text = (resources.files('mas_sync_ros') / 'scenarios' / 'counterexample_3.yaml').read_text()
    data = yaml.safe_load(text)
    data['simulation'].update(horizon=3.0, max_delay_ticks=1)
    data['faults'] = {'loss': 0.1, 'delay_ticks': 1}
    path = tmp_path / 'lossy_counterexample_3.yaml'
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, str(path), 3, out, runs.domain(31), seed=6,
                                        duration=180, per_process=2))
    assert code == 0  # the injected loss is not lateness: the run is not degraded
    sc = load_scenario(str(path))
    res = simulate(sc, seed=6)
    clean = simulate(load_scenario(str(path), ['loss=0', 'delay_ticks=0']), seed=6)
    assert np.abs(res.error_norm - clean.error_norm).max() > 1e-3  # the faults act
    runs.assert_matches_simulator(out, res)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=1e-9)
    summary = json.loads((out / 'summary.json').read_text())
    assert not summary['degraded'] and summary['missing_records'] == [0] * 3
    for i in (1, 2, 3):
        stats = json.loads((out / 'agents' / f'agent_{i:02d}.json').read_text())
        assert stats['late_ticks'] == 0 and stats['max_used_age_ticks'] == 1
