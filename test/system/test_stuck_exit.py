"""
A node process that does not end says where it is stuck (``nodes/lifecycle.run_node``).

A node with a :class:`RunEnd` that is still alive :data:`END_STACK_DUMP_S` after the
end began, or after its spin returned, writes every thread's Python stack to its log.  The
child here shortens the delay and hangs in ``on_exit`` (as a stuck exit path would).  A
node whose participant teardown (``destroy_node``) hangs once its data is saved ends with its
own status after :data:`PARTICIPANT_TEARDOWN_LIMIT_S`; one that hangs later (shutdown, the
interpreter's exit) is ended with status 1 after :data:`TEARDOWN_LIMIT_S`.
"""

import os
from pathlib import Path
import subprocess
import sys
import time

from mas_sync_ros.ros.dds import loopback_environment
import pytest
from support import runs

pytestmark = pytest.mark.system

#: A node that ends at once and then hangs where ``sys.argv[1]`` says: ``exit`` (in
#: ``on_exit``, for 3 s), ``participant`` (in ``destroy_node`` for good, in C with the GIL
#: held, as Fast DDS's ``delete_participant`` spins: eProsima/Fast-DDS#6513) or ``shutdown``
#: (in ``rclpy.try_shutdown`` for good), the last two after ``on_exit`` saved what it recorded
#: to ``sys.argv[2]``.  ``sys.argv[3]`` is the node's ``exit_code``.
CHILD = """
import ctypes, sys, time
from mas_sync_ros.nodes import lifecycle
import rclpy

where, saved, code = sys.argv[1], sys.argv[2], int(sys.argv[3])
if where == 'exit':
    lifecycle.END_STACK_DUMP_S = 0.5
elif where == 'shutdown':
    lifecycle.TEARDOWN_LIMIT_S = 1.0


class Stuck(lifecycle.RunNode):
    def __init__(self):
        super().__init__('stuck')
        self.run_end = lifecycle.RunEnd(self, grace_s=0.1)
        self.finished = self.run_end.finished
        self.exit_code = code
        self.create_timer(0.05, lambda: self.run_end.begin('the test says so'))

    def on_exit(self):
        if where == 'exit':
            hang_in_the_exit_path()
        open(saved, 'w').write('saved')

    def destroy_node(self):
        if where == 'participant':
            hang_in_c_holding_the_gil()
        super().destroy_node()


def hang_in_the_exit_path():
    time.sleep(3.0)


def hang_in_c_holding_the_gil():
    # ctypes.PyDLL keeps the GIL during the call, as rclpy's C++ teardown does.
    ctypes.PyDLL(None).sleep(60)


def hang_in_the_shutdown(*args, **kwargs):
    time.sleep(60.0)


if where == 'shutdown':
    rclpy.try_shutdown = hang_in_the_shutdown
lifecycle.run_node(Stuck, 'stuck')
"""


def _child_environment(tmp_path, offset):
    env = loopback_environment(runs.domain(offset), tmp_path / 'dds', dict(os.environ))
    env['PYTHONPATH'] = os.pathsep.join([str(Path(__file__).resolve().parents[2]),
                                         env.get('PYTHONPATH', '')])
    return env


def _run_child(tmp_path, where, code, offset, timeout=120):
    started = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', CHILD, where, str(tmp_path / 'statistics'),
                           str(code)],
                          env=_child_environment(tmp_path, offset), capture_output=True,
                          text=True, timeout=timeout)
    return proc, time.monotonic() - started


def test_a_node_stuck_in_its_exit_dumps_its_stacks(tmp_path):
    proc, _took = _run_child(tmp_path, 'exit', 0, 58, timeout=60)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'ending once 0.1 s pass without progress' in proc.stderr
    # faulthandler's dump names the stuck frame, while it is stuck.
    assert 'Timeout (0:00:00.5' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_exit_path' in proc.stderr, proc.stderr[-2000:]


@pytest.mark.parametrize('code', [0, 3])
def test_a_node_whose_participant_teardown_hangs_after_saving_exits_with_its_status(
        tmp_path, code):
    proc, took = _run_child(tmp_path, 'participant', code, 59 + code)
    # Its own status, soon after PARTICIPANT_TEARDOWN_LIMIT_S (2 s), not 1 after the 20 s
    # guard (nor the hang's 60 s), with its data saved and a line that says why.
    assert proc.returncode == code and took < 12.0, (
        proc.returncode, took, proc.stderr[-2000:])
    assert (tmp_path / 'statistics').read_text() == 'saved'
    assert "Fast DDS's participant teardown is still running after 2 s" in proc.stderr, \
        proc.stderr[-2000:]
    assert f'the process ends now with status {code}' in proc.stderr, proc.stderr[-2000:]
    assert 'Timeout (' not in proc.stderr, proc.stderr[-2000:]


def test_a_node_whose_shutdown_hangs_after_saving_is_ended(tmp_path):
    proc, took = _run_child(tmp_path, 'shutdown', 0, 63)
    # Ended about TEARDOWN_LIMIT_S into the hang, not after it (60 s), with its data saved.
    assert proc.returncode == 1 and took < 30.0, (proc.returncode, took, proc.stderr[-2000:])
    assert (tmp_path / 'statistics').read_text() == 'saved'
    assert 'Timeout (0:00:01)' in proc.stderr, proc.stderr[-2000:]
    assert 'hang_in_the_shutdown' in proc.stderr, proc.stderr[-2000:]
