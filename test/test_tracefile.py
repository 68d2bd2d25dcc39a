"""One trace writer: the simulator and the monitor write trace.csv through TraceRecord."""

import dataclasses
import json
import os
import subprocess
import sys

from mas_sync_ros.core.graph import reachable
from mas_sync_ros.core.metrics import write_run
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace, trace_columns, TraceRecord, TraceWriter
import numpy as np
import pytest

#: Grid the records of the same-records test are rounded to, so that x0 + e and x - x0 are
#: exact in float64 and both writers see bit-identical numbers.
GRID = 2.0 ** -30


@pytest.mark.unit
def test_absent_agents_get_no_row_and_cells_keep_their_format(tmp_path):
    x0 = np.array([1.0, -2.0])
    rec = TraceRecord.from_states(0.25, x0, {1: (np.array([1.5, -2.0]), 3.0, True),
                                             3: (np.array([1.0, -1.0]), np.nan, False)},
                                  true=np.array([True, True, False]))
    np.testing.assert_array_equal(rec.reported, [True, False, True])
    np.testing.assert_array_equal(rec.error_norm, [0.5, np.nan, 1.0])
    with TraceWriter(tmp_path / 'trace.csv', 2) as writer:
        writer.write(rec)
    lines = (tmp_path / 'trace.csv').read_text().splitlines()
    assert lines == [
        ','.join(trace_columns(2)),
        '0.25,0,1.0,-2.0,0.0,0.0,0.0,0.0,,1,1',
        f'0.25,1,1.5,-2.0,0.5,0.0,0.5,{0.5 / 5.0 ** 0.5!r},3.0,1,1',
        f'0.25,3,1.0,-1.0,0.0,1.0,1.0,{1.0 / 5.0 ** 0.5!r},,0,0',
    ]
    tr = read_trace(tmp_path / 'trace.csv')
    assert np.isnan(tr['error_norm'][0, 2]) and tr['error_norm'][0, 3] == 1.0


@pytest.mark.unit
def test_a_zero_reference_gives_an_infinite_relative_error(tmp_path):
    rec = TraceRecord(t=0.0, x0=np.zeros(2), e=np.ones((2, 2)), gain=np.ones(2),
                      believed=np.ones(2, bool), true=np.ones(2, bool),
                      present=np.array([True, False]))
    np.testing.assert_array_equal(rec.relative_error, [np.inf, np.nan])


def _on_grid(result):
    """Return the same run with its leader states and errors rounded to GRID."""
    return dataclasses.replace(result, x0=np.round(result.x0 / GRID) * GRID,
                               e=np.round(result.e / GRID) * GRID)


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'mas_sync_ros.cli', *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.node
def test_the_monitor_writes_the_simulator_trace_byte_for_byte(tmp_path):
    """The same records through the monitor's code and the simulator's: the same bytes."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from mas_sync_ros.nodes.monitor import Monitor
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
