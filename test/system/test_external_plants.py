"""
Followers that drive plants they do not own (``plant:=external``), over ros2_control's topics.

The project's plant nodes (``--plant nodes``) in lockstep equal the sampled simulation; a
stand-in that behaves as ros2_control does (test/support/stand_in.py: system default QoS,
joints in another order, its own initial states, integrator and rate) is driven to
convergence in real time; a silent or malformed one is held at zero, counted and reported.
"""

import json
import os
from pathlib import Path
import subprocess
import sys
import time

from mas_sync_ros.core import codes
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, plan, supervise
import numpy as np
import pytest
from support.runs import assert_matches_simulator, domain as _domain, simulated

pytestmark = pytest.mark.system

STAND_IN = Path(__file__).resolve().parents[1] / 'support' / 'stand_in.py'
#: Sim seconds of the 30-agent lockstep runs (kept short: 60 or 64 processes start).
LOCKSTEP_HORIZON_S = 0.5


@pytest.mark.parametrize('offset, per_process', [
    pytest.param(31, 1, id='one_per_process'), pytest.param(32, 10, id='ten_per_process')])
def test_lockstep_with_plant_nodes_equals_the_sampled_simulation(
        prefix, tmp_path, offset, per_process):
    out = tmp_path / 'run'
    code = supervise.run(plan.RunConfig(prefix, 'paper_manipulators_30', 30, out,
                                        _domain(offset), seed=2, horizon=LOCKSTEP_HORIZON_S,
                                        duration=400, per_process=per_process,
                                        plant='nodes'))
    assert code == 0
    res = simulated('paper_manipulators_30', 2, [f'horizon={LOCKSTEP_HORIZON_S}'])
    assert_matches_simulator(out, res)
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0, atol=1e-9)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['reference_check']['equal'] and summary['missing_records'] == [0] * 30
    ticks = int(round(LOCKSTEP_HORIZON_S / 0.01))
    for a in range(1, 31):  # every state came from the agent's plant node, every u went there
        p = summary['plants'][str(a)]
        assert p['topic'] == f'/agent_{a:02d}/joint_states'
        assert p['states_used'] == ticks + 1 and p['commands_sent'] == ticks, (a, p)
        assert p['silent_intervals'] == 0 and not p['refused'] and p['late'] == 0
    # The bag holds the plant topics: every command, and the states they answer.
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for a in range(1, 31):
        assert counts[f'/agent_{a:02d}/effort_controller/commands'] == ticks, a
        assert counts[f'/agent_{a:02d}/joint_states'] >= ticks + 1, a
    name = 'plant_01' if per_process == 1 else 'plants_001_010'
    assert 'every plant reached the horizon' in (out / 'logs' / f'{name}.log').read_text()


def _stand_in(prefix, tmp_path, domain, *args):
    env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
    log = open(tmp_path / 'stand_in.log', 'w')
    return subprocess.Popen([sys.executable, str(STAND_IN), '--scenario', 'paper_motors_4',
                             '--agents', '1-4', '--out', str(tmp_path / 'stand_in'), *args],
                            env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, 2)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        proc.wait()


def _commands(tmp_path):
    lines = (tmp_path / 'stand_in' / 'commands.jsonl').read_text().splitlines()
    return [json.loads(line) for line in lines]


def test_followers_drive_a_ros2_control_stand_in_to_convergence(prefix, tmp_path):
    domain = _domain(33)
    stand_in = _stand_in(prefix, tmp_path, domain, '--rate', '200')
    try:
        out = tmp_path / 'run'
        code = supervise.run(plan.RunConfig(prefix, 'paper_motors_4', 4, out, domain,
                                            mode='realtime', horizon=6.0, duration=200,
                                            plant='external'))
    finally:
        _stop(stand_in)
    summary = json.loads((out / 'summary.json').read_text())
    assert code == 0 or (code == codes.EXIT_DEGRADED and all(
        r.startswith('lateness') for r in summary['degraded_reasons'])), summary
    tr = read_trace(out / 'trace.csv')
    res = simulated('paper_motors_4', 1, ['horizon=6'])
    first, last = tr['error_norm'][0, 1:], tr['error_norm'][-1, 1:]
    # Tick 0 holds the stand-in's own initial states (it holds still until commanded),
    # not the scenario's for the seed.
    initial = json.loads((tmp_path / 'stand_in' / 'initial.json').read_text())
    for a in range(1, 5):
        np.testing.assert_allclose(tr['x'][0, a], initial[str(a)], rtol=0, atol=1e-12)
    assert np.abs(tr['x'][0, 1:] - (res.x0[0] + res.e[0])).max() > 0.05
    converging = res.error_norm[-1] < 0.1 * res.error_norm[0]
    assert converging.all()  # every agent converges in the simulation ...
    # ... and on the stand-in (measured: 0.5-1.2 -> under 0.0015 at 6 s; simulation 0.0027).
    assert (last < 0.1 * first).all() and (last < 0.05).all(), (first, last)
    for a in range(1, 5):
        p = summary['plants'][str(a)]
        assert p['silent_intervals'] == 0 and not p['refused'], p
        assert p['commands_sent'] == 600 and p['states_used'] == 601, p
    sent = _commands(tmp_path)
    assert {c['agent'] for c in sent} == {1, 2, 3, 4}
    assert all(len(c['data']) == 1 and np.isfinite(c['data']).all() for c in sent)


def test_a_silent_and_a_malformed_stand_in_are_held_at_zero_counted_and_reported(
        prefix, tmp_path):
    # Agent 2's robot goes silent 1.5 s into the run and comes back at 3.5 s; every 10th
    # joint state of agent 1's carries a NaN, every 20th lacks a joint.
    domain = _domain(34)
    stand_in = _stand_in(prefix, tmp_path, domain, '--silent', '2:1.5:3.5',
                         '--malformed', '1:10')
    timeout = 0.5
    try:
        out = tmp_path / 'run'
        code = supervise.run(plan.RunConfig(
            prefix, 'paper_motors_4', 4, out, domain, mode='realtime', horizon=5.0,
            duration=200, plant='external', parameters=(('plant_timeout', str(timeout)),)))
    finally:
        _stop(stand_in)
    summary = json.loads((out / 'summary.json').read_text())
    assert code == codes.EXIT_DEGRADED
    reasons = summary['degraded_reasons']
    silent = [r for r in reasons if r.startswith('plant_silent')]
    assert len(silent) == 1 and "agent 2's plant (/agent_02/joint_states) 1 time(s)" in \
        silent[0], reasons
    refused = [r for r in reasons if r.startswith('plant_refused')]
    assert len(refused) == 1 and 'agent 1: missing_joint' in refused[0] and 'non_finite' in \
        refused[0], reasons
    p1, p2 = summary['plants']['1'], summary['plants']['2']
    assert p1['refused']['non_finite'] > 0 and p1['refused']['missing_joint'] > 0
    assert p1['silent_intervals'] == 0 and p2['silent_intervals'] == 1 and p2['held_ticks'] > 0
    sent = [c for c in _commands(tmp_path) if c['agent'] == 2]
    before = [c for c in sent if c['t'] < 1.5]
    held = [c for c in sent if 1.5 + timeout + 0.25 < c['t'] < 3.5]
    after = [c for c in sent if c['t'] > 3.5 + 0.25]
    assert before and held and after
    assert any(c['data'] != [0.0] for c in before)
    assert all(c['data'] == [0.0] for c in held)  # the safe hold, within the timeout
    assert any(c['data'] != [0.0] for c in after)  # it speaks again: the control goes on
    log = (out / 'logs' / 'agent_02.log').read_text()
    assert log.count('its plant has sent no joint state') == 1 and 'speaks again' in log


def test_an_observer_with_an_external_plant_is_one_fatal_line(prefix, tmp_path):
    env = build.package_environment(prefix, loopback_environment(_domain(35), tmp_path / 'd'))
    proc = subprocess.run([str(build.executable(prefix, 'follower')), '--ros-args', '-p',
                           'scenario:=observer_counterexample_3', '-p', 'plant:=external'],
                          env=env, capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and 'Traceback' not in out, out
    fatal = [line for line in out.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and 'an observer estimates, it drives nothing' in fatal[0], out


def test_lockstep_with_the_leaders_plant_node_equals_the_sampled_simulation(prefix, tmp_path):
    # The reference from a plant node in /leader (--leader-plant nodes), the followers' plants
    # from plant nodes too: equal to the simulation, each of the leader's states used once.
    out, horizon = tmp_path / 'run', 2.0
    code = supervise.run(plan.RunConfig(prefix, 'paper_motors_4', 4, out, _domain(36),
                                        seed=3, horizon=horizon, duration=300, plant='nodes',
                                        leader_plant='nodes'))
    assert code == 0
    res = simulated('paper_motors_4', 3, [f'horizon={horizon}'])
    assert_matches_simulator(out, res)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['reference_check']['equal']
    ticks = int(round(horizon / 0.01))
    leader = summary['plants']['0']
    assert leader['topic'] == '/leader/joint_states'
    assert leader['states_used'] == ticks + 1 and leader['commands_sent'] == ticks, leader
    assert leader['silent_intervals'] == 0 and not leader['refused']
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts['/leader/effort_controller/commands'] == ticks
    assert counts['/leader/joint_states'] >= ticks + 1
    assert 'every plant reached the horizon' in (out / 'logs' / 'leader_plant.log').read_text()
    # The offline report reads such a run as any other: its six figures for agent 1.
    from mas_sync_ros.tool.report import report
    assert len(report(out, tmp_path / 'figures', agent=1)) == 6


def test_followers_track_a_leader_robot_stand_in(prefix, tmp_path):
    # The leader's robot (agent 0 of the stand-in: its own start, integrator and rate) gives
    # the reference; the followers' robots are the stand-in's too.
    domain = _domain(37)
    stand_in = _stand_in(prefix, tmp_path, domain, '--agents', '0-4', '--rate', '200')
    try:
        out = tmp_path / 'run'
        code = supervise.run(plan.RunConfig(prefix, 'paper_motors_4', 4, out, domain,
                                            mode='realtime', horizon=6.0, duration=200,
                                            plant='external', leader_plant='external'))
    finally:
        _stop(stand_in)
    summary = json.loads((out / 'summary.json').read_text())
    assert code == 0 or (code == codes.EXIT_DEGRADED and all(
        r.startswith('lateness') for r in summary['degraded_reasons'])), summary
    tr = read_trace(out / 'trace.csv')
    initial = json.loads((tmp_path / 'stand_in' / 'initial.json').read_text())
    np.testing.assert_allclose(tr['x'][0, 0], initial['0'], rtol=0, atol=1e-12)
    first, last = tr['error_norm'][0, 1:], tr['error_norm'][-1, 1:]
    assert (last < 0.1 * first).all() and (last < 0.05).all(), (first, last)
    leader = summary['plants']['0']
    assert leader['silent_intervals'] == 0 and not leader['refused'] and \
        leader['states_used'] == 601, leader


def test_a_silent_leader_robot_is_held_at_its_newest_state_and_reported(prefix, tmp_path):
    domain = _domain(38)
    stand_in = _stand_in(prefix, tmp_path, domain, '--agents', '0-4', '--silent', '0:1.0:2.5')
    try:
        out = tmp_path / 'run'
        code = supervise.run(plan.RunConfig(
            prefix, 'paper_motors_4', 4, out, domain, mode='realtime', horizon=4.0,
            duration=200, plant='external', leader_plant='external',
            parameters=(('plant_timeout', '0.5'),)))
    finally:
        _stop(stand_in)
    summary = json.loads((out / 'summary.json').read_text())
    assert code == codes.EXIT_DEGRADED
    silent = [r for r in summary['degraded_reasons'] if r.startswith('plant_silent')]
    assert len(silent) == 1 and "the leader's plant (/leader/joint_states) 1 time(s)" in \
        silent[0], summary['degraded_reasons']
    assert summary['plants']['0']['silent_intervals'] == 1
    # While silent the reference stands still: some run of ticks repeats one leader state.
    x0 = read_trace(out / 'trace.csv')['x'][:, 0]
    still = np.all(np.diff(x0, axis=0) == 0, axis=1)
    assert still.sum() >= 20, still.sum()
    log = (out / 'logs' / 'leader.log').read_text()
    assert log.count("the leader's plant has been silent") == 1 and 'speaks again' in log


def _pid_of(executable, out):
    """Return the pid of the run's process of ``executable`` (its command line names ``out``)."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        # A node's executable is a Python script: python, then its path.
        if any(a.endswith(executable.encode()) for a in argv[:2]) and \
                any(str(out).encode() in a for a in argv):
            return int(entry.name)
    return None


def test_a_dead_leader_ends_a_run_whose_robots_go_on_publishing(prefix, tmp_path):
    # The robots keep their joint states coming (the monitor's bag grows with them), so the
    # spawner must not wait for the monitor to finish a run that has lost its leader.
    domain = _domain(39)
    stand_in = _stand_in(prefix, tmp_path, domain, '--agents', '0-4')
    out = tmp_path / 'run'
    env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
    argv = [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(prefix), '--scenario',
            'paper_motors_4', '--mode', 'realtime', '--horizon', '60', '--domain-id',
            str(domain), '--out', str(out), '--plant', 'external', '--leader-plant', 'external']
    log = open(tmp_path / 'spawn.log', 'w')
    spawner = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                               start_new_session=True)
    try:
        leader = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and spawner.poll() is None:
            trace = out / 'trace.csv'
            if trace.exists() and trace.stat().st_size > 20000:  # under way
                leader = _pid_of('lib/mas_sync_ros/leader', out)
                break
            time.sleep(0.2)
        assert leader is not None, (tmp_path / 'spawn.log').read_text()[-2000:]
        os.kill(leader, 9)
        killed = time.monotonic()
        code = spawner.wait(timeout=300)
        ended_s = time.monotonic() - killed
    finally:
        _stop(spawner)
        _stop(stand_in)
    text = (tmp_path / 'spawn.log').read_text()
    assert code == codes.EXIT_FAILED, text[-2000:]
    assert 'leader exited with status' in text
    # Within the SIGINT grace of the stop, not the monitor's 600 s wait.
    assert ended_s < 60, (ended_s, text[-2000:])
    assert json.loads((out / 'summary.json').read_text())['records'] > 0  # saved at the stop
