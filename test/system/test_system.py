"""
Multi-process tests: the installed executables, started as ``ros2 run`` starts them.

Every process runs on loopback only (the project's Fast DDS profile) and on a domain id of
its own test run.  The package is built with colcon into a temporary prefix.
"""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from mas_sync_ros.core import codes, diagnostics, params
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, cli as spawn, plan, supervise
import numpy as np
import pytest
from support.runs import (assert_matches_simulator, domain as _domain, simulated,
                          spawn_argv as _spawn_argv, wait_for_line,
                          wait_under_way as _wait_under_way)

pytestmark = pytest.mark.system

REPO = Path(__file__).resolve().parents[2]


def _start_nodes(group, prefix, out, domain, horizon, parameters=()):
    """Start a 3-agent lockstep counterexample_3 run's nodes in ``group``; (commands, env)."""
    env = build.package_environment(prefix, loopback_environment(domain, out / 'dds'))
    cmds = dict(plan.node_commands(plan.RunConfig(prefix, 'counterexample_3', 3, out, domain,
                                                  horizon=horizon, parameters=parameters)))
    for name, argv in cmds.items():
        group.start(name, argv, env)
    return cmds, env


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_lockstep_equals_sampled_simulation_small(prefix, tmp_path, monkeypatch, executor):
    # Both executors the nodes can run under (MAS_SYNC_EXECUTOR) give the same run.
    monkeypatch.setenv('MAS_SYNC_EXECUTOR', executor)
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out,
                                        _domain(1 if executor == 'events' else 8), seed=4,
                                        duration=120, horizon=4.0))
    assert code == 0
    assert_matches_simulator(out, simulated('counterexample_3', 4, ['horizon=4']))
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['mode'] == 'distributed-lockstep' and summary['n_agents'] == 3
    # The injector saved the schedule it ran; it is the simulator's schedule for that seed.
    saved = json.loads((out / 'links.json').read_text())
    assert saved == load_scenario('counterexample_3', ['horizon=4']).link_schedule(4).to_dict()
    # The rosbag2 recording reads back with every topic and the expected counts.
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        # The leader's every tick; the agents' samples of the recorded ticks (every 50 ms),
        # which is all the monitor is sent.
        assert counts['/leader/state'] == 401
        for topic in ('/agent_01/record', '/agent_02/record', '/agent_03/record'):
            assert counts[topic] == 81, topic
        assert not any(topic.endswith('/state') and topic != '/leader/state'
                       for topic in counts)
        assert counts['/monitor/agents'] == counts['/monitor/unreachable'] == 81
        assert counts['/links'] >= 5
        conn = next(c for c in reader.connections if c.topic == '/agent_02/record')
        stamps = [ts for _, ts, _ in reader.messages(connections=[conn])]
        assert stamps[0] == 0 and stamps[-1] == 4_000_000_000  # sim-time stamps
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
        assert list(msg.name[-5:]) == ['announce.stamp', 'announce.hops', 'gain', 'tick',
                                       'late_ticks']
        assert msg.position[-1] == 0  # lockstep: no input was ever late
    # The report and the comparison work on a distributed run as on a simulated one.
    from mas_sync_ros.tool.report import report
    assert len(report(out, tmp_path / 'figures', agent=1)) == 6


def test_lockstep_equals_the_simulation_with_link_states_that_come_with_the_clock(
        prefix, tmp_path):
    # An injector without lookahead publishes the state of tick k as the clock reaches k
    # (what one starved on a loaded machine does): it races the clock to the followers.
    # Each state says until when it holds, so a follower waits for the next one instead of
    # computing the tick with the state before (a run of test_grouped_lockstep... differed
    # by 2.12 from the simulation when its injector was starved).
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, _domain(12), seed=4,
                                        duration=120, horizon=4.0,
                                        parameters=(('lookahead', '0.0'),)))
    assert code == 0
    assert_matches_simulator(out, simulated('counterexample_3', 4, ['horizon=4']))
    saved = json.loads((out / 'links.json').read_text())
    assert len(saved['events']) > 10  # changes enough to race
    for i in (1, 2, 3):
        stats = json.loads((out / 'agents' / f'agent_{i:02d}.json').read_text())
        assert stats['overdue_link_ticks'] == 0 and stats['late_link_states'] == 0, stats


def test_lockstep_distributed_observer_equals_sampled_simulation(prefix, tmp_path):
    """Three local observer nodes (Sec. 5.2): y0 = (q1, q2) to the measuring agents only."""
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'observer_counterexample_3', 3, out, _domain(7),
                                        seed=5, duration=120, horizon=4.0))
    assert code == 0
    res = simulated('observer_counterexample_3', 5, ['horizon=4'])
    assert_matches_simulator(out, res)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['observer'] and summary['error_quantity'].startswith('estimation error')
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for i in (1, 2, 3):  # every agent is pinned in one of the three topologies
            assert counts[f'/agent_0{i}/measurement'] == 401
        conn = next(c for c in reader.connections if c.topic == '/agent_02/measurement')
        _, _, raw = next(reader.messages(connections=[conn]))
        msg = reader.deserialize(raw, conn.msgtype)
        assert list(msg.name) == ['q1_rad', 'q2_rad', 'announce.stamp', 'announce.hops',
                                  'gain', 'tick', 'late_ticks']
        # y0 = C x0 of tick 0: the two angles of the external system's initial state.
        np.testing.assert_allclose(msg.position[:2], res.x0[0, :2])


#: The 30-agent lockstep layouts: (domain offset, RunConfig keywords, atol of the error norms
#: beyond assert_matches_simulator's, None for none).  The one-process-per-agent run was only
#: ever held to LOCKSTEP_TOLERANCE; a group process's run to 1e-9 as well.
THIRTY_AGENT_LAYOUTS = [
    pytest.param(2, {'duration': 400}, None, id='one_per_process', marks=pytest.mark.slow),
    pytest.param(22, {'duration': 300, 'per_process': 10}, 1e-9, id='ten_per_group_process'),
]


@pytest.mark.parametrize('offset, layout, exact_atol', THIRTY_AGENT_LAYOUTS)
def test_thirty_agents_lockstep_equals_sampled_simulation(prefix, tmp_path, offset, layout,
                                                          exact_atol):
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'paper_manipulators_30', 30, out,
                                        _domain(offset), seed=2, horizon=1.0, **layout))
    assert code == 0
    res = simulated('paper_manipulators_30', 2, ['horizon=1'])
    assert_matches_simulator(out, res)
    if exact_atol is not None:
        tr = read_trace(out / 'trace.csv')
        np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                                   atol=exact_atol)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['missing_records'] == [0] * 30


def test_malformed_messages_are_dropped_and_counted(prefix, tmp_path):
    out = tmp_path / 'run'
    domain = _domain(3)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        # A rogue publisher on agent 2's state topic (heard by agent 1): wrong length and
        # NaN.  Started once the run is under way: before it, the clock refuses to start
        # beside a foreign writer (test_foreign.py).
        # 100 s of sim time: the run (up to ~1000 ticks/s) lasts until the rogue is heard.
        run = group.start('run', _spawn_argv(prefix, out, domain, 100.0), dict(os.environ))
        _wait_under_way(out)
        env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start('rogue', [sys.executable, '-c', ROGUE], env)
        code = run.wait(timeout=180)
    # The run is right but says that a foreign writer was on one of its topics (issue 12).
    assert code == codes.EXIT_DEGRADED
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['degraded'] and '/agent_02/state' in summary['foreign_writers']
    assert [r for r in summary['degraded_reasons'] if r.startswith('foreign_writers: ')]
    stats = json.loads((out / 'agents' / 'agent_01.json').read_text())
    assert sum(stats['rejected'].values()) > 0
    # A spawner run has a run key: the rogue's samples fail their MAC before their fields
    # are read (the field checks themselves: test/unit/test_codec.py).
    assert set(stats['rejected']) == {'mac'}
    tr = read_trace(out / 'trace.csv')
    assert np.all(np.isfinite(tr['x'][:, 1:]))
    # The rogue messages changed nothing: the run still equals the simulation.
    assert_matches_simulator(out, simulated('counterexample_3', 1, ['horizon=100']))


ROGUE = """
from mas_sync_ros.ros.messages import EXTRA_FIELDS
from mas_sync_ros.ros.topics import STATE_QOS
from rclpy.node import Node
from sensor_msgs.msg import JointState
import time, rclpy
rclpy.init()
node = Node('rogue')
pub = node.create_publisher(JointState, '/agent_02/state', STATE_QOS)
names = ['q1', 'q2', 'q3', 'q4'] + list(EXTRA_FIELDS)
k = 0
while rclpy.ok():
    bad = JointState()
    bad.header.frame_id = 'agent_2'
    bad.name = names[:3]
    bad.position = [1.0, 2.0, 3.0]
    pub.publish(bad)
    nan = JointState()
    nan.header.frame_id = 'agent_2'
    nan.name = names
    nan.position = [float('nan')] * 4 + [0.0, 0.0, 1.0, 0.0]
    pub.publish(nan)
    rclpy.spin_once(node, timeout_sec=0.05)
"""


@pytest.mark.slow
def test_killed_follower_gap_and_rejoin(prefix, tmp_path):
    out = tmp_path / 'run'
    with supervise.ProcessGroup(out / 'logs') as group:
        cmds, env = _start_nodes(group, prefix, out, _domain(4), 25.0,
                                 (('tick_timeout', '1.5'), ('sample_timeout', '0.3')))
        trace = out / 'trace.csv'
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if trace.exists() and len(trace.read_text().splitlines()) > 4 * 40:
                break
            time.sleep(0.2)
        group.stop('agent_02')
        # Restarted only once the clock has gone on without it: a follower back within the
        # clock's tick_timeout leaves no gap (the test failed so, with the gap 0, on a quiet
        # machine).
        wait_for_line(out / 'logs' / 'clock.log', 'no sample from [2]', timeout_s=60.0)
        # Restarted by hand as --restart-followers does it: the run directory holds its
        # predecessor's statistics, which a restarted follower replaces.
        group.start('agent_02_restarted', cmds['agent_02'] + ['-p', 'restarted:=true'], env)
        clock = group.procs['clock']
        clock.wait(timeout=180)
        time.sleep(1.0)
    summary = json.loads((out / 'summary.json').read_text())
    tr = read_trace(trace)
    records = len(tr['t'])
    assert summary['missing_records'][1] > 0          # the gap of agent 2 is recorded
    # The others went on.  Around the rejoin one record of a neighbour was seen missing in
    # some runs (the rejoining agent's first ticks race its neighbours'); allow 1 %.
    for i in (0, 2):
        assert summary['missing_records'][i] <= 0.01 * records
        assert not np.isnan(tr['error_norm'][-1, i + 1])
    reported = ~np.isnan(tr['error_norm'][:, 2])
    assert reported[-1], 'the restarted follower did not rejoin'
    assert np.all(np.isfinite(tr['x'][reported, 2]))
    log = (out / 'logs' / 'agent_02_restarted.log').read_text()
    assert 'joining a run under way' in log


def test_a_killed_monitor_keeps_its_trace_and_its_bag_is_recoverable(prefix, tmp_path):
    out = tmp_path / 'run'
    with supervise.ProcessGroup(out / 'logs') as group:
        # A horizon the run cannot reach before the kill (it goes at up to ~1000 ticks/s).
        _start_nodes(group, prefix, out, _domain(10), 600.0)
        summary_path = out / 'summary.json'
        deadline = time.monotonic() + 90
        # Two progress periods: the summary has been rewritten and the bag flushed.
        while time.monotonic() < deadline:
            if summary_path.exists() and json.loads(summary_path.read_text())['records'] > 20:
                time.sleep(2 * 3.0)
                break
            time.sleep(0.2)
        monitor = group.procs['monitor']
        monitor.kill()  # SIGKILL: no on_exit, no bag finalization
        monitor.wait(timeout=10)
        summary = json.loads(summary_path.read_text())
    assert summary['bag_complete'] is False
    tr = read_trace(out / 'trace.csv')
    assert len(tr['t']) >= summary['records']  # every record the summary counted is in
    assert not np.isnan(tr['error_norm'][:summary['records']]).any()
    assert not (out / 'bag' / 'metadata.yaml').exists()
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'bag-recover',
                           str(out / 'bag')], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag_recovered']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    # The flushed part: at least the records the summary had counted.
    assert counts['/agent_02/record'] >= summary['records'] - 1
    assert counts['/monitor/agents'] >= summary['records'] - 1


def test_processes_are_cleaned_up(tmp_path):
    # ProcessGroup stops a child that ignores SIGINT.
    group = supervise.ProcessGroup(tmp_path)
    proc = group.start('stubborn', [sys.executable, '-c',
                                    'import signal, time\n'
                                    'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                                    'time.sleep(60)'], dict(os.environ))
    # Three that ignore SIGINT and SIGTERM: signalled together, killed after one grace
    # period of each signal (sequentially it would be three of each, over 24 s).
    deaf_code = ('import signal, time\n'
                 'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
                 'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
                 'time.sleep(60)')
    deaf = [group.start(f'deaf_{i}', [sys.executable, '-c', deaf_code], dict(os.environ))
            for i in range(3)]
    time.sleep(0.5)
    started = time.monotonic()
    group.stop_all()
    took = time.monotonic() - started
    assert proc.poll() is not None
    assert all(p.poll() == -signal.SIGKILL for p in deaf)
    assert took < supervise.SIGINT_GRACE_S + supervise.SIGTERM_GRACE_S + 4.0


def test_realtime_run_tracks_like_the_simulation(prefix, tmp_path):
    """Realtime clock, asynchronous agents: not equal to the simulation, but close to it."""
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, _domain(5),
                                        mode='realtime', duration=120, horizon=4.0))
    summary = json.loads((out / 'summary.json').read_text())
    # A loaded machine may deliver more than 1 % of the inputs late: the run then says it is
    # degraded by lateness, and by nothing else.
    assert code == 0 or (code == codes.EXIT_DEGRADED and all(
        r.startswith('lateness') for r in summary['degraded_reasons'])), summary
    assert summary['lateness']['agent_ticks'] > 0
    assert summary['max_delay_ticks'] == params.REALTIME_MAX_DELAY_TICKS
    assert summary['mode'] == 'distributed-realtime'
    tr = read_trace(out / 'trace.csv')
    res = simulated('counterexample_3', 1, ['horizon=4'])
    n = min(len(tr['t']), len(res.t))
    assert n >= 0.8 * len(res.t)
    reported = ~np.isnan(tr['error_norm'][:n, 1:])
    assert reported.mean() > 0.9
    # Measured on a quiet machine: at most 0.02 apart on errors up to 2 (a lockstep run:
    # 1e-15).  A loaded machine delays agents by a few ticks, so the bound here is loose; it
    # still fails for a run that does not track (errors would grow far apart).
    gap = np.abs(tr['error_norm'][:n, 1:] - res.error_norm[:n])[reported]
    assert np.median(gap) < 0.1 * res.error_norm.max()
    assert gap.max() < 0.5 * res.error_norm.max()


def test_a_node_that_fails_to_start_ends_the_run_with_its_message(prefix, tmp_path, capsys):
    out = tmp_path / 'run'
    started = time.monotonic()
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, _domain(6),
                                        duration=120, parameters=(('agent_id', '99'),)))
    assert code == 1
    assert time.monotonic() - started < 60  # not the clock's 300 s start-up timeout
    err = capsys.readouterr().err
    assert 'exited with status 2' in err and 'agent_id: 99 is outside 1..3' in err


def test_an_unknown_executor_is_a_clear_error(prefix, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv('MAS_SYNC_EXECUTOR', 'multi')
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, tmp_path / 'run',
                                        _domain(9), duration=60))
    assert code == 1
    err = capsys.readouterr().err
    assert 'exited with status 2' in err
    assert "MAS_SYNC_EXECUTOR: 'multi' is not one of ('events', 'single')" in err


def _running_with(marker):
    """Return the PIDs of the processes whose environment contains ``marker``."""
    pids = []
    for entry in Path('/proc').iterdir():
        try:
            if entry.name.isdigit() and marker.encode() in (entry / 'environ').read_bytes():
                pids.append(int(entry.name))
        except OSError:  # gone meanwhile, or not ours
            continue
    return pids


def test_spawn_runs_on_fast_dds_whatever_rmw_the_caller_has(prefix, tmp_path):
    # A user whose shell chooses Cyclone DDS (not installed here: rcl would end every node at
    # import, status 102): the spawner pins rmw_fastrtps_cpp for its children.
    out = tmp_path / 'run'
    env = dict(os.environ, RMW_IMPLEMENTATION='rmw_cyclonedds_cpp')
    proc = subprocess.run(_spawn_argv(prefix, out, _domain(10), 2.0), env=env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'Traceback' not in proc.stdout + proc.stderr
    assert_matches_simulator(out, simulated('counterexample_3', 1, ['horizon=2']))
    assert not _running_with(str(out / 'dds')), 'a child of the run is still running'
    for log in (out / 'logs').glob('*.log'):
        assert 'rmw_cyclonedds_cpp' not in log.read_text(), log


def test_grouped_lockstep_equals_sampled_simulation(prefix, tmp_path):
    """Three agents in one follower_group process (one vectorized core, samples in memory)."""
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, _domain(21), seed=4,
                                        duration=120, per_process=3, horizon=3.0))
    assert code == 0
    res = simulated('counterexample_3', 4, ['horizon=3'])
    assert_matches_simulator(out, res)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=1e-9)
    for i in (1, 2, 3):  # every hosted agent's statistics, as a one-agent follower writes them
        stats = json.loads((out / 'agents' / f'agent_{i:02d}.json').read_text())
        assert stats['agent_id'] == i and stats['tick'] == 300 and stats['late_ticks'] == 0
        assert stats['controlled_ticks'] == 300 and not stats['diverged']
    log = (out / 'logs' / 'agents_001_003.log').read_text()
    assert 'agents 1..3 of counterexample_3 in one core' in log


def test_spawn_set_runs_the_overridden_scenario(prefix, tmp_path, capsys):
    """``--set`` reaches every node: the run equals the simulation of the overridden scenario."""
    out = tmp_path / 'run'
    sets = ['links.dwell=0.5', 'gain=fixed', 'kappa=2.5']
    code = spawn.main(['--prefix', str(prefix), '--scenario', 'counterexample_3', '--seed', '2',
                       '--horizon', '3', '--domain-id', str(_domain(24)), '--out', str(out),
                       *[a for s in sets for a in ('--set', s)]])
    assert code == codes.EXIT_OK, capsys.readouterr().out[-2000:]
    res = simulated(str(out / plan.SCENARIO_FILE), 2, ['horizon=3'])
    assert_matches_simulator(out, res)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=1e-9)
    # ... and not the packaged scenario (other link switching, adaptive gains).
    plain = simulated('counterexample_3', 2, ['horizon=3'])
    assert np.abs(plain.error_norm - tr['error_norm'][:, 1:]).max() > 1e-3
    saved = json.loads((out / 'links.json').read_text())
    assert saved == load_scenario('counterexample_3', sets + ['horizon=3']).link_schedule(
        2).to_dict()
    assert json.loads((out / 'summary.json').read_text())['scenario'] == 'counterexample_3'


def test_lockstep_hybrid_protocol_equals_sampled_simulation(prefix, tmp_path):
    """
    The hybrid protocol as distributed nodes: four motors, two per follower_group process.

    Within 4 s the motors' graphs 3 (2 -> 1 while neither is reachable: coupled) and 4
    (4 -> 1 into the reachable pin 1: dropped) both occur, and agents 1-2 hear 3-4 over
    messages, so the run differs from the mapping's and from plain's; it equals the
    simulator's hybrid run to 1e-9.
    """
    out = tmp_path / 'run'
    # gain has no spawner option: it reaches the nodes in the run's scenario file.
    scenario = plan.write_scenario(load_scenario('paper_motors_4', ['gain=fixed']), out)
    code = supervise.run(plan.RunConfig(prefix, str(scenario), 4, out, _domain(23), seed=2,
                                        duration=120, per_process=2, horizon=4.0,
                                        protocol='hybrid'))
    assert code == 0
    res = simulated('paper_motors_4', 2, ['horizon=4', 'protocol=hybrid', 'gain=fixed'])
    assert_matches_simulator(out, res)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=1e-9)
    assert json.loads((out / 'summary.json').read_text())['protocol'] == 'hybrid'
    for other in ('ntm', 'plain'):
        alt = simulated('paper_motors_4', 2, ['horizon=4', f'protocol={other}', 'gain=fixed'])
        assert np.abs(alt.error_norm - tr['error_norm'][:, 1:]).max() > 1e-6, other


def test_nodes_started_by_hand_end_by_themselves(prefix, tmp_path):
    """As `ros2 run` starts them, one process per node, no spawner: all exit 0 at the end."""
    out = tmp_path / 'run'
    with supervise.ProcessGroup(out / 'logs') as group:
        _start_nodes(group, prefix, out, _domain(11), 3.0)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and any(p.poll() is None
                                                  for p in group.procs.values()):
            time.sleep(0.2)
        codes = {name: p.poll() for name, p in group.procs.items()}
    assert codes == dict.fromkeys(codes, 0), codes
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['bag_complete'] is True and summary['missing_records'] == [0, 0, 0]
    assert_matches_simulator(out, simulated('counterexample_3', 1, ['horizon=3']))


#: Writes every DiagnosticArray heard on /diagnostics to argv[1], one JSON line each.
DIAGNOSTICS_LISTENER = """
from diagnostic_msgs.msg import DiagnosticArray
import json, sys, rclpy
from mas_sync_ros.ros.topics import DIAGNOSTICS_QOS, TOPIC_DIAGNOSTICS
rclpy.init()
node = rclpy.create_node('diagnostics_listener')
out = open(sys.argv[1], 'w')
def heard(msg):
    out.write(json.dumps({
        'stamp': msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
        'status': [{'level': s.level[0], 'name': s.name, 'message': s.message,
                    'hardware_id': s.hardware_id,
                    'values': {kv.key: kv.value for kv in s.values}} for s in msg.status]}))
    out.write('\\n')
    out.flush()
node.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, heard, DIAGNOSTICS_QOS)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


def _shown(value):
    """Return ``value`` as /diagnostics shows it (DIAGNOSTIC_DIGITS significant digits)."""
    return float(f'{value:.{diagnostics.DIAGNOSTIC_DIGITS}g}')


def test_diagnostics_are_heard_during_a_run_and_end_with_the_summary_figures(prefix, tmp_path):
    """A /diagnostics subscriber, as rqt_runtime_monitor or Foxglove: the run and each agent."""
    out = tmp_path / 'run'
    domain = _domain(41)
    heard_file = tmp_path / 'diagnostics.jsonl'
    started = time.time()
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start('listener', [sys.executable, '-c', DIAGNOSTICS_LISTENER, str(heard_file)],
                    env)
        # 60 s of sim time: several seconds of wall time at up to ~1000 ticks/s, so that
        # the once-a-second diagnostics are heard during the run.
        run = group.start('run', _spawn_argv(prefix, out, domain, 60.0), dict(os.environ))
        code = run.wait(timeout=180)
        group.stop('listener')
    assert code == codes.EXIT_OK
    heard = [json.loads(line) for line in heard_file.read_text().splitlines()]
    summary = json.loads((out / 'summary.json').read_text())
    runs = [msg['status'][0] for msg in heard]
    assert all(r['name'] == 'mas_sync_ros: run' for r in runs)
    assert {r['hardware_id'] for r in runs} == {'counterexample_3 seed 1'}
    # Heard while the run went on (about once a second), not only at its end.
    during = [r for r in runs if 'sim_time_s' in r['values']
              and float(r['values']['sim_time_s']) < summary['horizon_s']]
    assert during and all(r['level'] == 0 and r['message'] == 'running, clean' for r in during)
    # Stamped with the monitor's clock (wall time: the nodes do not use /clock time).
    assert all(started - 1 < msg['stamp'] < time.time() + 1 for msg in heard)
    # The last one is the monitor's final status: the figures of the final summary.json.
    final = heard[-1]['status']
    run_values = final[0]['values']
    assert (final[0]['level'], final[0]['message']) == (0, 'finished, clean')
    assert float(run_values['sim_time_s']) == summary['simulated_s'] == 60.0
    assert float(run_values['wall_time_s']) == _shown(summary['wall_time_s'])
    assert int(run_values['records']) == summary['records'] == 1201
    assert int(run_values['missing_records']) == sum(summary['missing_records']) == 0
    assert int(run_values['rejected_messages']) == summary['rejected_messages'] == 0
    assert int(run_values['foreign_writers']) == len(summary['foreign_writers']) == 0
    assert float(run_values['late_percent']) == 100 * summary['lateness']['fraction'] == 0
    assert int(run_values['agent_ticks']) == summary['lateness']['agent_ticks'] > 0
    assert float(run_values['max_error']) == _shown(summary['final_max_error'])
    assert int(run_values['unreachable_agents']) == summary['final_unreachable_agents']
    assert float(run_values['real_time_factor']) > 0
    # One status per agent, with the last record's error norm and reachability (trace.csv)
    # and the summary's applied gain.
    tr = read_trace(out / 'trace.csv')
    assert [s['name'] for s in final[1:]] == [f'mas_sync_ros: agent_0{i}' for i in (1, 2, 3)]
    for i, agent in enumerate(final[1:], start=1):
        v = agent['values']
        assert agent['level'] == 0 and int(v['missing_records']) == 0, agent
        assert float(v['error_norm']) == _shown(tr['error_norm'][-1, i])
        assert int(v['reachable']) == tr['reachable'][-1, i]
        assert int(v['reachable_true']) == tr['reachable_true'][-1, i]
        assert float(v['gain']) == _shown(summary['final_applied_gains'][i - 1])
