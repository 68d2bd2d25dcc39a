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

#: A node that ends at once and then hangs where ``sys.argv[1]`` says: ``exit`` (in
#: ``on_exit``, for 3 s) or ``teardown`` (in ``destroy_node`` for good, after ``on_exit`` saved
#: what it recorded to ``sys.argv[2]``).
CHILD = """
import sys, time
from mas_sync_ros.nodes import common
from rclpy.node import Node

where, saved = sys.argv[1], sys.argv[2]
if where == 'exit':
    common.END_STACK_DUMP_S = 0.5
else:
    common.TEARDOWN_LIMIT_S = 1.0


class Stuck(Node):
    def __init__(self):
        super().__init__('stuck')
        self.run_end = common.RunEnd(self, grace_s=0.1)
        self.finished = self.run_end.finished
        self.create_timer(0.05, lambda: self.run_end.begin('the test says so'))

    def on_exit(self):
        if where == 'exit':
            hang_in_the_exit_path()
        open(saved, 'w').write('saved')

    def destroy_node(self):
        if where == 'teardown':
            hang_in_the_teardown()
        super().destroy_node()


def hang_in_the_exit_path():
    time.sleep(3.0)


def hang_in_the_teardown():
    time.sleep(60.0)


common.run_node(Stuck, 'stuck')
"""


def _child_environment(tmp_path, offset):
    env = loopback_environment(runs.domain(offset), tmp_path / 'dds', dict(os.environ))
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                         env.get('PYTHONPATH', '')])
    return env


def test_a_node_stuck_in_its_exit_dumps_its_stacks(tmp_path):
    proc = subprocess.run([sys.executable, '-c', CHILD, 'exit', str(tmp_path / 'statistics')],
                          env=_child_environment(tmp_path, 58), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'ending once 0.1 s pass without progress' in proc.stderr
    # faulthandler's dump names the stuck frame, while it is stuck.
    assert 'Timeout (0:00:00.5' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_exit_path' in proc.stderr, proc.stderr[-2000:]


def test_a_node_whose_teardown_hangs_after_saving_is_ended(tmp_path):
    saved = tmp_path / 'statistics'
    started = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', CHILD, 'teardown', str(saved)],
                          env=_child_environment(tmp_path, 59), capture_output=True,
                          text=True, timeout=120)
    took = time.monotonic() - started
    # Ended about TEARDOWN_LIMIT_S into the hang, not after it (60 s), with its data saved.
    assert proc.returncode == 1 and took < 30.0, (proc.returncode, took, proc.stderr[-2000:])
    assert saved.read_text() == 'saved'
    assert 'Timeout (0:00:01)' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_teardown' in proc.stderr, proc.stderr[-2000:]
