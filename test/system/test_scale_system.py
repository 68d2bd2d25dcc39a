"""
Lockstep runs of many agents per process equal the sampled simulation (issue 22, item 0).

The installed executables, started by the spawner on loopback and a domain id of their own;
the package is built with colcon into a temporary prefix.
"""

import json
import os
from pathlib import Path

from mas_sync_ros.core import codes
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.spawner import plan, supervise
import numpy as np
import pytest

pytestmark = pytest.mark.system

REPO = Path(__file__).resolve().parents[2]
#: Lockstep run vs the sampled simulation of its links, on every error norm.
LOCKSTEP_TOLERANCE = 1e-9


@pytest.mark.parametrize('agents, per_process, domain_offset', [
    (150, 150, 41),  # one process: its 150 nodes took longer to start than the injector
    (200, 100, 42),  # two processes of 100
])
def test_many_agents_per_process_equal_the_sampled_simulation(prefix, tmp_path, agents,
                                                              per_process, domain_offset):
    # Within the first second these agents' links change 226 (150) and 306 (200) times.
    # The injector published them all at start-up; the /links history keeps 200, so the
    # followers, matching later, missed the first ones and ran on the state of t = 0:
    # 0.889 (150 in one) and 1.3 (2 x 100) from the simulation, and the run exited 0.
    out = tmp_path / 'run'
    horizon = 1.0
    code = supervise.run(plan.RunConfig(prefix, 'clustered_manipulators', agents, out,
                                        (os.getpid() + domain_offset) % 90 + 5, duration=240,
                                        per_process=per_process, agents=agents, horizon=horizon))
    summary = json.loads((out / 'summary.json').read_text())
    assert code == codes.EXIT_OK, summary.get('degraded_reasons')
    check = summary['reference_check']
    assert check['equal'] and check['agent_records'] == agents * 21
    assert check['max_difference'] <= LOCKSTEP_TOLERANCE
    # Independently of the spawner's check: the run's error norms are the simulation's.
    sc = load_scenario('clustered_manipulators',
                       [f'agents={agents}', f'horizon={horizon}', 'mode=sampled'])
    res = simulate(sc, seed=1)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                               atol=LOCKSTEP_TOLERANCE)
    np.testing.assert_array_equal(tr['reachable'][:, 1:].astype(bool), res.believed)
