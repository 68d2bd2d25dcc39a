"""
Nodes that die during a run (kill -9), through the spawner: what goes on, what ends it.

A 3-agent lockstep run of counterexample_3; a thread waits for the first records, finds the
victim's PID by its command line (this test's run directory is in it) and SIGKILLs it.
"""

import json
import os
from pathlib import Path
import signal
import threading
import time

from mas_sync_ros.core import codes
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.spawner import build, plan, supervise
import numpy as np
import pytest
from support import runs

pytestmark = pytest.mark.system

REPO = Path(__file__).resolve().parents[2]
#: Short timeouts, so that the clock and the neighbours give up on a dead agent quickly.
FAST_TIMEOUTS = (('tick_timeout', '1.0'), ('sample_timeout', '0.3'))


def pid_of(*needles):
    """PID of the process whose arguments include every one of ``needles`` (or None)."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        words = [a.decode(errors='replace') for a in args]
        if all(n in words for n in needles):
            return int(entry.name)
    return None


def kill_after_records(out, needles, records, killed):
    """Thread body: SIGKILL the process matching ``needles`` once ``records`` are written."""
    trace = out / 'trace.csv'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if trace.exists() and len(trace.read_text().splitlines()) > 4 * records:
            pid = pid_of(*needles)
            if pid is not None:
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
            return
        time.sleep(0.1)


def run_with_kill(prefix, out, domain, needles, horizon, restart=False):
    killed = []
    thread = threading.Thread(target=kill_after_records,
                              args=(out, needles, 20, killed), daemon=True)
    thread.start()
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, domain, duration=240,
                                        restart_followers=restart, horizon=horizon,
                                        parameters=FAST_TIMEOUTS))
    thread.join(timeout=5)
    assert killed, 'the victim was not found'
    return code


#: Sim seconds of the restart case: a 3-agent lockstep run goes at 400-1000 ticks/s here, so
#: 12 s were over (2.8 s wall) before the restarted process had discovered its peers.
RESTART_HORIZON_S = 100.0


@pytest.mark.parametrize('restart', [False, True])
def test_a_killed_follower_degrades_the_run_and_the_others_go_on(
        prefix, tmp_path, capsys, restart):
    out = tmp_path / 'run'
    code = run_with_kill(prefix, out, runs.domain(21 + restart),
                         ['agent_id:=2', f'run_dir:={out}'],
                         horizon=RESTART_HORIZON_S if restart else 5.0, restart=restart)
    printed = capsys.readouterr()
    assert code == codes.EXIT_DEGRADED, printed.out + printed.err
    last = printed.out.strip().splitlines()[-1]
    assert last.startswith('[spawn] DEGRADED: '), last
    assert 'follower process agent_02 died' in last
    assert 'agent_02 exited with status -9' in printed.err
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['degraded']
    assert any('agent_02 died' in r for r in summary['degraded_reasons'])
    assert summary['simulated_s'] == summary['horizon_s']  # the run reached its horizon
    failures = json.loads((out / 'spawn.json').read_text())['node_failures']
    assert [(f['node'], f['status']) for f in failures] == [('agent_02', -signal.SIGKILL)]
    tr = read_trace(out / 'trace.csv')
    records = len(tr['t'])
    reported = ~np.isnan(tr['error_norm'][:, 2])
    if not restart:
        # Agents 1 and 3 reported every record; agent 2 never came back.
        assert summary['missing_records'][1] > 0
        assert summary['missing_records'][0] == summary['missing_records'][2] == 0
        assert not np.isnan(tr['error_norm'][:, [1, 3]]).any()
        assert not reported[-1]
        assert failures[0]['restarted_as'] is None
        return
    # A restart quicker than tick_timeout may lose no record at all (the clock waited), but
    # the agent rejoined with its initial state: the spawner's reason says so.  Around the
    # rejoin a neighbour's record was seen missing in some runs (the rejoining agent's first
    # ticks race its neighbours', test_system.py); allow 1 %.
    for i in (0, 2):
        assert summary['missing_records'][i] <= 0.01 * records
    assert failures[0]['restarted_as'] == 'agent_02.restart1'
    assert reported[-1], 'the restarted follower did not report again'
    assert 'joining a run under way' in (out / 'logs' / 'agent_02.restart1.log').read_text()


def test_a_killed_fault_injector_freezes_the_links_and_degrades_the_run(prefix, tmp_path,
                                                                        capsys):
    out = tmp_path / 'run'
    code = run_with_kill(prefix, out, runs.domain(23),
                         [str(build.executable(prefix, 'fault_injector')), f'run_dir:={out}'],
                         horizon=4.0)
    printed = capsys.readouterr()
    assert code == codes.EXIT_DEGRADED, printed.out + printed.err
    assert 'fault_injector exited with status -9' in printed.err
    assert 'links stay frozen' in printed.err
    assert 'fault injector died' in printed.out.strip().splitlines()[-1]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['degraded'] and summary['missing_records'] == [0, 0, 0]
    assert any('fault injector died' in r for r in summary['degraded_reasons'])


def test_a_killed_leader_ends_the_run(prefix, tmp_path, capsys):
    out = tmp_path / 'run'
    started = time.monotonic()
    # This module's own install: no other test's leader has this executable path.
    code = run_with_kill(prefix, out, runs.domain(24), [str(build.executable(prefix, 'leader'))],
                         horizon=30.0)
    assert code == codes.EXIT_FAILED
    assert time.monotonic() - started < 120
    err = capsys.readouterr().err
    assert 'leader exited with status -9 (died: the run cannot go on without it)' in err
