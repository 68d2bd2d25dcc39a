"""
A node process that does not end says where it is stuck (``nodes/common.run_node``).

A node with a :class:`RunEnd` that is still alive :data:`END_STACK_DUMP_S` after the
end began, or after its spin returned, writes every thread's Python stack to its log.  The
child here shortens the delay and hangs in ``on_exit`` (as a stuck exit path would).  A
node whose teardown hangs once its data is saved is ended after :data:`TEARDOWN_LIMIT_S`.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

from mas_sync_ros.dds import loopback_environment
import pytest
from support import runs

pytestmark = pytest.mark.system

CHILD = """
import time
from mas_sync_ros.nodes import common
from rclpy.node import Node

common.END_STACK_DUMP_S = 0.5


class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.run_end = common.RunEnd(self, grace_s=0.1)
        self.finished = self.run_end.finished
        self.create_timer(0.05, lambda: self.run_end.begin('the test says so'))

    def on_exit(self):
        hang_in_the_exit_path()


def hang_in_the_exit_path():
    time.sleep(3.0)


common.run_node(Stuck, 'stuck')
"""


def test_a_node_stuck_in_its_exit_dumps_its_stacks(tmp_path):
    env = loopback_environment(runs.domain(58), tmp_path / 'dds', dict(os.environ))
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                         env.get('PYTHONPATH', '')])
    proc = subprocess.run([sys.executable, '-c', CHILD], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'ending once 0.1 s pass without progress' in proc.stderr
    # faulthandler's dump names the stuck frame, while it is stuck.
    assert 'Timeout (0:00:00.5' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_exit_path' in proc.stderr, proc.stderr[-2000:]


#: A node that saves what it recorded and then hangs in ``destroy_node`` for good.
STUCK_TEARDOWN = """
import sys, time
from mas_sync_ros.nodes import common
from rclpy.node import Node

common.TEARDOWN_LIMIT_S = 1.0


class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.run_end = common.RunEnd(self, grace_s=0.1)
        self.finished = self.run_end.finished
        self.create_timer(0.05, lambda: self.run_end.begin('the test says so'))

    def on_exit(self):
        open(sys.argv[1], 'w').write('saved')

    def destroy_node(self):
        hang_in_the_teardown()


def hang_in_the_teardown():
    time.sleep(60.0)


common.run_node(Stuck, 'stuck')
"""


def test_a_node_whose_teardown_hangs_after_saving_is_ended(tmp_path):
    env = loopback_environment(runs.domain(59), tmp_path / 'dds', dict(os.environ))
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                         env.get('PYTHONPATH', '')])
    saved = tmp_path / 'statistics'
    started = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', STUCK_TEARDOWN, str(saved)], env=env,
                          capture_output=True, text=True, timeout=120)
    took = time.monotonic() - started
    # Ended about TEARDOWN_LIMIT_S into the hang, not after it (60 s), with its data saved.
    assert proc.returncode == 1 and took < 30.0, (proc.returncode, took, proc.stderr[-2000:])
    assert saved.read_text() == 'saved'
    assert 'Timeout (0:00:01)' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_teardown' in proc.stderr, proc.stderr[-2000:]
