"""The monitor's trace: the same records through its code and the simulator's, the same bytes."""

import dataclasses
import json
import os
import subprocess
import sys

import pytest

rclpy = pytest.importorskip('rclpy')  # noqa: I100 - skip the module where ROS is missing

from mas_sync_ros.core.graph import reachable  # noqa: E402, I100
from mas_sync_ros.core.metrics import write_run  # noqa: E402
from mas_sync_ros.core.scenario import load_scenario  # noqa: E402
from mas_sync_ros.core.simulate import simulate  # noqa: E402
from mas_sync_ros.nodes.monitor import Monitor  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

#: Grid the records are rounded to, so that x0 + e and x - x0 are exact in float64 and both
#: writers see bit-identical numbers.
GRID = 2.0 ** -30


def _on_grid(result):
    """Return the same run with its leader states and errors rounded to GRID."""
    return dataclasses.replace(result, x0=np.round(result.x0 / GRID) * GRID,
                               e=np.round(result.e / GRID) * GRID)


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.node
def test_the_monitor_writes_the_simulator_trace_byte_for_byte(tmp_path):
    """The same records through the monitor's code and the simulator's: the same bytes."""
    name = 'counterexample_3'
    sc = load_scenario(name, ['horizon=2'])
    res = _on_grid(simulate(sc, seed=3))
    assert np.abs(res.x0).max() < 2.0 ** 20  # exact sums on the grid
    write_run(res, tmp_path / 'sim')
    os.environ['ROS_DOMAIN_ID'] = str(os.getpid() % 90 + 5)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_LOG_DIR', str(tmp_path / 'ros_log'))
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = Monitor(context=ctx, parameter_overrides=[
            Parameter('scenario', value=name), Parameter('seed', value=3),
            Parameter('horizon', value=2.0), Parameter('run_dir', value=str(tmp_path / 'mon')),
            Parameter('record_bag', value=False)])
        try:
            h = sc.simulation.control_period
            for r, t in enumerate(res.t):
                # What the monitor receives: the injector's link state, the agents' samples.
                node.links.add(float(t), res.schedule.state_at(float(t)))
                assert np.array_equal(
                    reachable(sc.topology, res.schedule.state_at(float(t))), res.true[r])
                got = {i: (res.x0[r] + res.e[r, i - 1], res.gain[r, i - 1],
                           bool(res.believed[r, i - 1])) for i in range(1, sc.n_agents + 1)}
                node._write(int(round(t / h)), res.x0[r], got)
            node.on_exit()
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    sim = (tmp_path / 'sim' / 'trace.csv').read_bytes()
    mon = (tmp_path / 'mon' / 'trace.csv').read_bytes()
    assert sim.count(b'\n') == len(res.t) * (sc.n_agents + 1) + 1
    assert mon == sim
    # One reader, one comparison and one report for both.
    cmp = _cli('compare', str(tmp_path / 'sim'), str(tmp_path / 'mon'), '--tol', '0',
               '--json')
    assert cmp.returncode == 0, cmp.stdout + cmp.stderr
    result = json.loads(cmp.stdout.splitlines()[-1])
    assert result['overall'] == 0.0 and result['common_records'] == len(res.t)
    sim_summary = json.loads((tmp_path / 'sim' / 'summary.json').read_text())
    mon_summary = json.loads((tmp_path / 'mon' / 'summary.json').read_text())
    assert mon_summary['final_max_error'] == sim_summary['final_max_error']
    for run in ('sim', 'mon'):
        rep = _cli('report', str(tmp_path / run))
        assert rep.returncode == 0, rep.stderr
        assert list((tmp_path / run / 'report').glob('*.png'))
