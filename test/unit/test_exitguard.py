"""ExitGuard ends the process with its status while the main thread holds the GIL in C."""

from pathlib import Path
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]

#: argv: limit [s], status, how long the guarded block holds the GIL in C [s].
CHILD = """
import ctypes, sys
sys.path.insert(0, sys.argv[4])
from mas_sync_ros.nodes.exitguard import ExitGuard

limit, status, hold = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
with ExitGuard(limit, status, 'the guarded call did not return') as guard:
    assert guard.armed
    # ctypes.PyDLL keeps the GIL during the call: no Python thread or handler can run.
    ctypes.PyDLL(None).sleep(hold)
print('left the block', flush=True)
# Disarmed: still alive after the limit.
ctypes.PyDLL(None).sleep(int(limit) + 1)
print('alive', flush=True)
"""


def _run(limit, status, hold):
    started = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', CHILD, str(limit), str(status), str(hold),
                           str(REPO)], capture_output=True, text=True, timeout=60)
    return proc, time.monotonic() - started


@pytest.mark.parametrize('status', [0, 3])
def test_a_block_that_does_not_return_ends_the_process_with_the_status(status):
    proc, took = _run(0.5, status, 30)
    assert proc.returncode == status, (proc.returncode, proc.stderr)
    assert took < 10.0, took
    assert 'left the block' not in proc.stdout
    assert proc.stderr.startswith('the guarded call did not return'), proc.stderr


def test_a_block_that_returns_disarms_the_guard():
    proc, _took = _run(1.0, 3, 0)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ['left', 'the', 'block', 'alive']
    assert proc.stderr == ''


def test_a_status_out_of_range_is_refused():
    from mas_sync_ros.nodes.exitguard import ExitGuard
    with pytest.raises(ValueError, match='256 is not in 0..255'):
        ExitGuard(1.0, 256, 'x')
