"""Peers a run did not start: a second run on the same domain, a forged clock (issue 12)."""

import json
import subprocess
import sys
import threading
import time

import pytest

from test_system import _domain, assert_matches_simulator, prefix, simulated  # noqa: F401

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
    env = spawn.package_environment(prefix, loopback_environment(domain, out / 'dds'))
    forger = subprocess.Popen([sys.executable, '-c', FORGED_CLOCK], env=env,
                              start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    group = spawn.ProcessGroup(tmp_path / 'forger_logs')
    group.procs['forger'] = forger
    with group:
        time.sleep(2.0)  # the forged tick is waiting (transient local) when the run starts
        code = spawn.run(prefix, 'counterexample_3', 3, 1, 'lockstep', out, duration=120,
                         domain_id=domain, extra=['-p', 'horizon:=3.0'])
    summary = json.loads((out / 'summary.json').read_text())
    # Neither the leader nor a follower followed the jump: the run equals the simulation.
    assert_matches_simulator(out, simulated('counterexample_3', 1, ['horizon=3']))
    # And it says that something else wrote on its clock.
    assert code == spawn.EXIT_DEGRADED
    assert '/clock' in summary['foreign_writers']
    assert any(r.startswith('foreign_writers') for r in summary['degraded_reasons'])


def test_a_second_run_on_the_same_domain_is_refused(prefix, tmp_path):  # noqa: F811
    domain = _domain(22)
    first, second = tmp_path / 'first', tmp_path / 'second'
    codes = {}

    def run_first():
        codes['first'] = spawn.run(prefix, 'counterexample_3', 3, 1, 'lockstep', first,
                                   duration=120, domain_id=domain,
                                   extra=['-p', 'horizon:=12.0'])

    thread = threading.Thread(target=run_first)
    thread.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (first / 'trace.csv').exists():
            time.sleep(0.2)
        codes['second'] = spawn.run(prefix, 'counterexample_3', 3, 1, 'lockstep', second,
                                    duration=60, domain_id=domain,
                                    extra=['-p', 'horizon:=3.0'])
    finally:
        thread.join(timeout=180)
    clock_log = (second / 'logs' / 'clock.log').read_text()
    assert codes['second'] == 1
    assert 'refusing to start' in clock_log and 'ROS_DOMAIN_ID' in clock_log
    # The first run was disturbed (it heard the second one's writers) and says so.
    summary = json.loads((first / 'summary.json').read_text())
    assert codes['first'] == spawn.EXIT_DEGRADED
    assert summary['foreign_writers']
