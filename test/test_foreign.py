"""Peers a run did not start: a second run on the same domain, a forged clock (issue 12)."""

import json
import os
from pathlib import Path
import sys
import time

import pytest

from test_system import (_domain, _spawn_argv, _wait_under_way,  # noqa: F401
                         assert_matches_simulator, prefix, simulated)

from mas_sync_ros import spawn  # noqa: I100
from mas_sync_ros.dds import loopback_environment

pytestmark = [pytest.mark.system, pytest.mark.slow]

FORGED_CLOCK = """
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from mas_sync_ros.ros.interfaces import CLOCK_QOS, to_time
rclpy.init()
node = Node('forger')
pub = node.create_publisher(Clock, '/clock', CLOCK_QOS)
while rclpy.ok():
    msg = Clock()
    msg.clock = to_time(1e6)  # far beyond any horizon
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.2)
"""


def test_a_forged_clock_changes_nothing_and_the_run_says_degraded(prefix, tmp_path):  # noqa: F811
    out = tmp_path / 'run'
    domain = _domain(21)
    group = spawn.ProcessGroup(tmp_path / 'logs')
    with group:
        # Long enough that the graph shows the forger (discovery, then a 2 s watch period).
        run = group.start('run', _spawn_argv(prefix, out, domain, 30.0), dict(os.environ))
        _wait_under_way(out)
        # Mid-run, a stray node publishes a clock far beyond the horizon.
        env = spawn.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start('forger', [sys.executable, '-c', FORGED_CLOCK], env)
        code = run.wait(timeout=180)
    summary = json.loads((out / 'summary.json').read_text())
    # Neither the leader nor a follower followed the jump: the run equals the simulation.
    assert_matches_simulator(out, simulated('counterexample_3', 1, ['horizon=30']))
    # And it says that something else wrote on its clock.
    assert code == spawn.EXIT_DEGRADED
    assert '/clock' in summary['foreign_writers']
    assert any(r.startswith('foreign_writers') for r in summary['degraded_reasons'])


def test_a_clock_refuses_to_start_beside_a_foreign_clock(prefix, tmp_path):  # noqa: F811
    out = tmp_path / 'run'
    domain = _domain(23)
    env = spawn.package_environment(prefix, loopback_environment(domain, out / 'dds'))
    group = spawn.ProcessGroup(tmp_path / 'forger_logs')
    with group:
        group.start('forger', [sys.executable, '-c', FORGED_CLOCK], env)
        code = spawn.run(prefix, 'counterexample_3', 3, 1, 'lockstep', out, duration=120,
                         domain_id=domain, extra=['-p', 'horizon:=3.0'])
    assert code == 1
    log = (out / 'logs' / 'clock.log').read_text()
    assert 'refusing to start' in log and '/forger' in log


def test_a_second_run_on_the_same_domain_is_refused(prefix, tmp_path):  # noqa: F811
    domain = _domain(22)
    first, second = tmp_path / 'first', tmp_path / 'second'
    group = spawn.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('first', _spawn_argv(prefix, first, domain, 40.0), dict(os.environ))
        _wait_under_way(first)
        code = spawn.run(prefix, 'counterexample_3', 3, 1, 'lockstep', second, duration=60,
                         domain_id=domain, extra=['-p', 'horizon:=3.0'])
        first_code = run.wait(timeout=180)
    clock_log = (second / 'logs' / 'clock.log').read_text()
    assert code == 1
    assert 'refusing to start' in clock_log and 'ROS_DOMAIN_ID' in clock_log
    # The first run was disturbed (it heard the second one's writers) and says so.
    summary = json.loads((first / 'summary.json').read_text())
    assert first_code == spawn.EXIT_DEGRADED
    assert summary['foreign_writers']


def test_a_stopped_follower_rejoins_at_the_clocks_tick(prefix, tmp_path):  # noqa: F811
    """SIGSTOP one follower for 4 s, then SIGCONT: it skips ahead and the run reaches its end."""
    import signal
    out = tmp_path / 'run'
    domain = _domain(24)
    group = spawn.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', _spawn_argv(prefix, out, domain, 30.0), dict(os.environ))
        _wait_under_way(out)
        pid = _follower_pid(out / 'logs', 2)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(4.0)
        os.kill(pid, signal.SIGCONT)
        code = run.wait(timeout=240)
    stats = json.loads((out / 'agents' / 'agent_02.json').read_text())
    assert stats['tick'] == 3000  # it reached the horizon: it caught up
    assert stats['skipped_ticks'] > 0  # by skipping the ticks it missed, not replaying them
    summary = json.loads((out / 'summary.json').read_text())
    assert code == spawn.EXIT_DEGRADED and summary['missing_records'][1] > 0
    assert summary['missing_records'][0] == summary['missing_records'][2] == 0
    # Agent 2 reported again after its stop, until the end.
    assert summary['simulated_s'] == 30.0


def _follower_pid(log_dir, agent):
    """PID of a follower process of a run whose spawner logs to ``log_dir`` (from /proc)."""
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if any(a.endswith(b'/follower') for a in argv) and \
                f'agent_id:={agent}'.encode() in argv and \
                f'run_dir:={log_dir.parent / "agents"}'.encode() in argv:
            return int(proc.name)
    raise AssertionError(f'no follower {agent} of {log_dir.parent}')
