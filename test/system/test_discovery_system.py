"""The discovery server in real runs: equal to the simulation, stopped with its run, rejoins."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from mas_sync_ros.core import codes
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros import dds
from mas_sync_ros.spawner import plan, supervise
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SERVER_LOG = 'discovery server up'


def _udp_sockets(pid):
    """``(address, port)`` of every UDP socket of process ``pid`` (from ``ss``)."""
    out = subprocess.run(['ss', '-uanpH'], capture_output=True, text=True).stdout
    found = []
    for line in out.splitlines():
        if f'pid={pid},' in line:
            local = line.split()[3]
            address, _, port = local.rpartition(':')
            found.append((address, int(port)))
    return found


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is gone too (its parent has not reaped it yet).
    return Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0] != 'Z'


def _server_pid(out, timeout_s=60.0):
    """PID of the run's discovery server once it has logged that it is up."""
    deadline = time.monotonic() + timeout_s
    log = out / 'logs' / f'{plan.DISCOVERY_SERVER_NODE}.log'
    while time.monotonic() < deadline:
        if log.exists() and SERVER_LOG in log.read_text():
            for entry in Path('/proc').iterdir():
                if not entry.name.isdigit():
                    continue
                try:
                    args = (entry / 'cmdline').read_bytes().split(b'\0')
                    environ = (entry / 'environ').read_bytes()
                except OSError:
                    continue
                if args[1:2] and args[1].decode().endswith(
                        f'/{plan.DISCOVERY_SERVER_NODE}') and str(out).encode() in environ:
                    return int(entry.name)
        time.sleep(0.1)
    raise AssertionError(f'no discovery server came up in {out}')


@pytest.mark.system
def test_lockstep_run_with_a_discovery_server_equals_the_simulation(prefix, tmp_path, capsys):
    out = tmp_path / 'run'
    seen = {}

    def watch():
        pid = _server_pid(out)
        time.sleep(2.0)
        seen['pid'], seen['sockets'] = pid, _udp_sockets(pid)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    domain = os.getpid() % 90 + 5
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, domain, duration=240,
                                        network=plan.Network(discovery='server'), horizon=3.0))
    thread.join(timeout=10)
    printed = capsys.readouterr()
    assert code == codes.EXIT_OK, printed.out + printed.err
    assert f'discovery server at 127.0.0.1 port {dds.discovery_server_port(domain)}' \
        in printed.out
    check = json.loads((out / 'summary.json').read_text())['reference_check']
    assert check['equal'] and check['max_difference'] <= 1e-12, check
    # The server's sockets: 127.0.0.1 only, its discovery port among them.
    assert seen['sockets'], 'the server had no UDP socket'
    assert {a for a, _ in seen['sockets']} == {'127.0.0.1'}, seen['sockets']
    assert dds.discovery_server_port(domain) in {p for _, p in seen['sockets']}
    assert not _alive(seen['pid']), 'the discovery server outlived its run'
    assert json.loads((out / supervise.SPAWN_FILE).read_text())['host']['discovery'] == 'server'


@pytest.mark.system
def test_an_interrupted_spawner_stops_its_discovery_server(prefix, tmp_path):
    out = tmp_path / 'run'
    argv = [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(prefix),
            '--scenario', 'counterexample_3', '--horizon', '60', '--discovery', 'server',
            '--domain-id', str((os.getpid() + 1) % 90 + 5), '--out', str(out)]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    with open(tmp_path / 'spawn.log', 'w') as log:
        proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
    try:
        pid = _server_pid(out)
        os.killpg(proc.pid, signal.SIGINT)
        assert proc.wait(timeout=60) == codes.EXIT_INTERRUPTED
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    deadline = time.monotonic() + 5
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(pid), 'the discovery server outlived its interrupted spawner'


@pytest.mark.system
def test_a_restarted_follower_is_discovered_again_through_the_server(prefix, tmp_path,
                                                                     capsys):
    out = tmp_path / 'run'
    killed = []

    def kill_agent_2():
        trace = out / 'trace.csv'
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if trace.exists() and len(trace.read_text().splitlines()) > 80:
                for entry in Path('/proc').iterdir():
                    try:
                        words = (entry / 'cmdline').read_bytes().decode().split('\0')
                    except (OSError, ValueError):
                        continue
                    if 'agent_id:=2' in words and f'run_dir:={out}' in words:
                        os.kill(int(entry.name), signal.SIGKILL)
                        killed.append(int(entry.name))
                        return
            time.sleep(0.1)

    thread = threading.Thread(target=kill_agent_2, daemon=True)
    thread.start()
    code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out,
                                        (os.getpid() + 2) % 90 + 5, duration=240,
                                        restart_followers=True,
                                        network=plan.Network(discovery='server'), horizon=12.0,
                                        parameters=(('tick_timeout', '1.0'),
                                                    ('sample_timeout', '0.3'))))
    thread.join(timeout=5)
    printed = capsys.readouterr()
    assert killed, 'agent 2 was not found'
    assert code == codes.EXIT_DEGRADED, printed.out + printed.err
    summary = json.loads((out / 'summary.json').read_text())
    records = summary['records']
    # The restarted follower reported again (it was discovered through the server), and its
    # neighbours lost at most 1 % of their records around the rejoin (test_node_failures).
    log = (out / 'logs' / 'agent_02.restart1.log').read_text()
    assert 'joining a run under way' in log
    assert summary['missing_records'][0] <= 0.01 * records
    assert summary['missing_records'][2] <= 0.01 * records
    reported = ~np.isnan(read_trace(out / 'trace.csv')['error_norm'][:, 2])
    assert reported[-1], 'the restarted follower did not report again'
