"""
One run split over three hosts: network namespaces on a bridge (test/support/multihost_net.py).

Host A runs the infrastructure (clock, leader, fault injector, monitor), host B agent 1,
host C agents 2 and 3, each host through its own spawner (``python -m mas_sync_ros.spawner
--nodes ... --interface ADDR --peers ...``) inside its namespace, with its own run directory.
The namespaces' links exist only between them (test-only addresses, no route out), so eth0's
counters in the root namespace must not move because of these tests.  Needs root; skipped
with the reason otherwise, and failing instead under CI=true.
"""

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from mas_sync_ros.core.codes import EXIT_DEGRADED, EXIT_INTERRUPTED, EXIT_OK
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros import dds
from mas_sync_ros.ros.dds import dds_environment
from mas_sync_ros.spawner import plan, supervise
import numpy as np
import pytest
from support import multihost_net

pytestmark = [pytest.mark.system, pytest.mark.multihost]

REPO = Path(__file__).resolve().parents[2]
SCENARIO = 'counterexample_3'
#: Lockstep split run vs the centralized sampled simulation, on every error norm.
SPLIT_TOLERANCE = 1e-9
#: Which host starts what (``--nodes``).
LAYOUT = {'a': 'infra', 'b': 'agents:1', 'c': 'agents:2-3'}
#: The most ROS processes on one host (A: 4), with room: ``--peer-participants``.
PEER_PARTICIPANTS = 8
#: Wall seconds a split run may take at most (start-up included).
RUN_TIMEOUT_S = 240.0
#: eth0 packets during a test, as a fraction of the packets the namespaces sent between
#: themselves, above which the test fails: a leak would move eth0 by at least as much as the
#: traffic that leaked; other processes on this machine move it by tens of packets.
UPLINK_SHARE_LIMIT = 0.05
#: Partition test: wall seconds host C's link is down, and sim seconds run before the cut.
CUT_S = 2.5
CUT_AFTER_SIM_S = 1.5
#: Wall seconds after the link is back within which C's agents report again (measured:
#: within 0.1 s).
REJOIN_WALL_S = 0.4
#: Share of the records after that which each agent reports at least: realtime lateness on
#: a loaded machine may still make a follower skip a few ticks (agent 1, never cut, too).
REPORTED_SHARE = 0.97
#: Longest a follower's publishing of one tick may take, [s] (wall; it was 0.1-0.2 s for
#: agent 2 after the rejoin with blocking sends, ~1e-4 s otherwise).
LONGEST_SEND_S = 0.05
#: Figures of these tests, printed at the end of each (run pytest with -s to see them).
FIGURES = {}


def _require_namespaces():
    """Skip (fail under CI=true) unless network namespaces can be made here."""
    def unavailable(reason):
        if os.environ.get('CI', '').lower() == 'true':
            pytest.fail(f'CI=true, but the multi-host tests cannot run: {reason}')
        pytest.skip(f'multi-host tests need network namespaces: {reason}')

    if os.geteuid() != 0:
        unavailable('not root (ip netns needs CAP_SYS_ADMIN)')
    probe = f'mhprobe{os.getpid() % 100000}'
    try:
        multihost_net.ip('netns', 'add', probe)
    except (OSError, subprocess.SubprocessError) as exc:
        unavailable(f'`ip netns add` failed: {getattr(exc, "stderr", None) or exc}')
    finally:
        subprocess.run(['ip', 'netns', 'del', probe], capture_output=True)


@pytest.fixture
def prefix(prefix):
    """Return the session's build, once network namespaces are known to work here."""
    _require_namespaces()
    return prefix


@pytest.fixture
def hosts():
    """Hosts a, b, c on a bridge; removed afterwards, also on failure or SIGTERM / Ctrl-C."""
    _require_namespaces()
    net = multihost_net.Hosts(f'mh{os.getpid() % 100000}', ['a', 'b', 'c'])

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt(f'signal {signum}')

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    uplink = multihost_net.uplink_counters()
    try:
        net.create()
        yield net
        _assert_isolated(net, uplink)
    finally:
        net.remove()
        signal.signal(signal.SIGTERM, previous)
    assert not [ns for ns in net.ns.values() if ns in multihost_net.ip('netns', 'list')]


def _assert_isolated(net, uplink_before):
    """Only lo and eth1 in each host, no route off the test subnet, eth0 untouched by us."""
    sent = 0
    for h in net.names:
        assert sorted(net.links(h)) == sorted(['lo', multihost_net.HOST_DEV]), h
        routes = net.routes(h)
        assert 'default' not in routes and routes.count('\n') == 1, routes
        sent += net.counters(h)['tx_packets']
    after = multihost_net.uplink_counters()
    moved = {k: after[k] - uplink_before[k] for k in after}
    FIGURES.setdefault('uplink', []).append({'before': uplink_before, 'after': after,
                                             'namespaces_tx_packets': sent})
    print(f'\n[multihost] eth0 before {uplink_before} after {after} (moved {moved}); the '
          f'namespaces sent {sent} packets between themselves')
    assert sent > 0
    assert moved.get('tx_packets', 0) <= UPLINK_SHARE_LIMIT * sent, moved


def _domain():
    return os.getpid() % 90 + 5


def _spawner(net, host, prefix, out, seed, horizon, mode, extra=()):
    """Start host's spawner inside its namespace; return the Popen."""
    argv = [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(prefix),
            '--scenario', SCENARIO, '--nodes', LAYOUT[host], '--domain-id', str(_domain()),
            '--seed', str(seed), '--mode', mode, '--horizon', str(horizon),
            '--out', str(out / host), '--interface', net.address[host],
            '--peers', ','.join(net.peers_of(host)),
            '--peer-participants', str(PEER_PARTICIPANTS), *extra]
    return net.start(host, argv, dict(os.environ), out / f'spawn_{host}.log')


def _run_split(net, prefix, out, seed, horizon, mode, extra=(), during=None):
    """Run hosts A, B, C; wait for A (the clock's host), then stop B and C; exit codes."""
    procs = {h: _spawner(net, h, prefix, out, seed, horizon, mode, extra)
             for h in ('c', 'b', 'a')}
    if during is not None:
        during(procs)
    try:
        procs['a'].wait(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.fail('host A did not finish:\n' + _tail(out / 'spawn_a.log'))
    codes = {'a': procs['a'].returncode}
    # B and C run no clock: their nodes end by themselves after their final samples, or on
    # SIGINT, stopping their nodes (which save their statistics on the way out).
    for h in ('b', 'c'):
        ended = procs[h].poll()
        assert ended in (None, 0), f'host {h} ended with {ended}:\n' + _tail(
            out / f'spawn_{h}.log')
        codes[h] = 0 if ended == 0 else net.stop(procs[h], signal.SIGINT)
    return codes


def _tail(path, lines=30):
    try:
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])
    except OSError:
        return ''


def _real_time_factor(run_dir):
    """Return the clock's real-time factor from t = 0 to the horizon (its last log line)."""
    log = (run_dir / 'logs' / 'clock.log').read_text()
    return float(re.findall(r'real-time factor ([0-9.]+)', log)[-1])


def _assert_hosts_kept_their_own(out, agents_of):
    """Each host's run directory: its logs, its spawn record and its agents' statistics."""
    for h, agents in agents_of.items():
        record = json.loads((out / h / supervise.SPAWN_FILE).read_text())
        assert record['host']['nodes'] == (list(plan.INFRA_NODES) if h == 'a'
                                           else [LAYOUT[h]]), record
        for i in agents:
            stats = json.loads((out / h / 'agents' / f'agent_{i:02d}.json').read_text())
            assert stats['agent_id'] == i
    kept = {p.name for p in (out / 'a').iterdir()}
    assert kept >= {'trace.csv', 'summary.json', 'bag', 'links.json', 'logs'}
    for h in ('b', 'c'):
        assert not (out / h / 'trace.csv').exists()


def test_lockstep_split_over_three_hosts_equals_sampled_simulation(prefix, hosts, tmp_path):
    out, seed, horizon = tmp_path / 'split', 3, 3.0
    codes = _run_split(hosts, prefix, out, seed, horizon, 'lockstep')
    assert codes == {'a': EXIT_OK, 'b': EXIT_INTERRUPTED,
                     'c': EXIT_INTERRUPTED}, _tail(out / 'spawn_a.log')
    res = simulate(load_scenario(SCENARIO, [f'horizon={horizon}', 'mode=sampled']), seed=seed)
    tr = read_trace(out / 'a' / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    assert not np.isnan(tr['error_norm']).any(), 'an agent did not report'
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                               atol=SPLIT_TOLERANCE)
    np.testing.assert_array_equal(tr['reachable'][:, 1:].astype(bool), res.believed)
    summary = json.loads((out / 'a' / 'summary.json').read_text())
    assert summary['missing_records'] == [0, 0, 0] and not summary['degraded']
    _assert_hosts_kept_their_own(out, {'a': [], 'b': [1], 'c': [2, 3]})
    # Every process of B and C ran in its namespace on its own address only.
    for h in ('b', 'c'):
        log = (out / f'spawn_{h}.log').read_text()
        assert f'interface {hosts.address[h]} only, unicast discovery' in log
    rtf = _real_time_factor(out / 'a')
    FIGURES['split_lockstep_rtf'] = rtf
    print(f'\n[multihost] split lockstep {SCENARIO} {horizon} s: real-time factor {rtf:.3f}')


def test_lockstep_split_with_a_discovery_server_equals_sampled_simulation(
        prefix, hosts, tmp_path):
    # Host A (infra) runs the discovery server on its address; B's and C's processes are
    # its clients (they try the server at every host's address; only A's answers).
    out, seed, horizon = tmp_path / 'split', 4, 2.0
    codes = _run_split(hosts, prefix, out, seed, horizon, 'lockstep',
                       extra=('--discovery', 'server'))
    assert codes == {'a': EXIT_OK, 'b': EXIT_INTERRUPTED,
                     'c': EXIT_INTERRUPTED}, _tail(out / 'spawn_a.log')
    res = simulate(load_scenario(SCENARIO, [f'horizon={horizon}', 'mode=sampled']), seed=seed)
    tr = read_trace(out / 'a' / 'trace.csv')
    assert not np.isnan(tr['error_norm']).any(), 'an agent did not report'
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                               atol=SPLIT_TOLERANCE)
    port = dds.discovery_server_port(_domain())
    assert (out / 'a' / 'logs' / f'{plan.DISCOVERY_SERVER_NODE}.log').exists()
    for h in ('b', 'c'):
        assert not (out / h / 'logs' / f'{plan.DISCOVERY_SERVER_NODE}.log').exists()
    for h in ('a', 'b', 'c'):
        log = (out / f'spawn_{h}.log').read_text()
        assert f'interface {hosts.address[h]} only, discovery server at' in log, log
        assert f'port {port}' in log


@pytest.mark.parametrize('factor', [
    0.5,  # the cut is 1.25 s of sim time, within the nodes' one-step clock limit
    1.0,  # 2.5 s: beyond it, the cut followers rejoin once the clock's next tick confirms
])
def test_partition_of_host_c_mid_run(prefix, hosts, tmp_path, factor):
    """Realtime run; C's link is down for CUT_S wall seconds; A and B go on, C comes back."""
    out, seed, horizon = tmp_path / 'cut', 2, 8.0 * factor
    trace = out / 'a' / 'trace.csv'
    cut = {}

    def last_time():
        lines = trace.read_text().strip().splitlines() if trace.exists() else []
        return float(lines[-1].split(',')[0]) if len(lines) > 1 else -1.0

    def partition(procs):
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while last_time() < CUT_AFTER_SIM_S:
            assert time.monotonic() < deadline and procs['a'].poll() is None, _tail(
                out / 'spawn_a.log')
            time.sleep(0.05)
        # Sim time from here on follows the wall clock (realtime); the trace would not tell
        # it during the cut: the monitor holds a record back 1 s for missing agents.
        wall0, sim0 = time.monotonic(), last_time()
        hosts.set_link('c', up=False)
        cut['down_t'] = sim0 + (time.monotonic() - wall0) * factor
        time.sleep(CUT_S)
        cut['up_t'] = sim0 + (time.monotonic() - wall0) * factor
        hosts.set_link('c', up=True)

    codes = _run_split(hosts, prefix, out, seed, horizon, 'realtime',
                       ['--real-time-factor', str(factor)], during=partition)
    summary = json.loads((out / 'a' / 'summary.json').read_text())
    # The run is degraded by C's missing records (and possibly lateness around the cut).
    assert codes['a'] == EXIT_DEGRADED, _tail(out / 'spawn_a.log')
    assert all(r.startswith(('missing', 'lateness')) for r in summary['degraded_reasons']), \
        summary['degraded_reasons']
    tr = read_trace(trace)
    t, seen = tr['t'], ~np.isnan(tr['error_norm'])
    # Nothing the monitor received is lost: the trace holds every record it counted.
    assert len(t) == summary['records']
    assert list((~seen[:, 1:]).sum(axis=0)) == summary['missing_records']
    # A and B went on through the cut: the leader and agent 1 reported (almost) every record.
    assert seen[:, 0].all()
    assert seen[:, 1].mean() >= REPORTED_SHARE, summary['missing_records']
    # C's agents are missing while cut (the monitor on A cannot hear them) ...
    during = (t > cut['down_t'] + 0.5 * factor) & (t < cut['up_t'] - 0.2)
    rejoin = REJOIN_WALL_S * factor
    assert during.sum() >= 10, cut
    for i in (2, 3):
        assert (~seen[during, i]).mean() > 0.9, (i, cut, seen[during, i])
        # ... not before it, and report again after it, to the horizon.  Agent 2's sample
        # writer has a reader on B that missed the cut: with blocking UDP sends it stalled
        # 0.1-0.2 s about 0.45 s after the rejoin, skipped ~10 ticks and lost 2-5 records
        # (5 of 5 runs here, and in CI); ros/dds.py's profile sends without blocking.
        gone = t[~seen[:, i]]
        assert gone.min() >= cut['down_t'] - 0.25, (i, cut, gone)
        after = t > cut['up_t'] + rejoin
        assert seen[after, i].mean() >= REPORTED_SHARE and seen[-1, i], (i, cut, gone)
        stats = json.loads((out / 'c' / 'agents' / f'agent_{i:02d}.json').read_text())
        assert stats['longest_send_s'] < LONGEST_SEND_S, (i, stats)
    assert t[-1] == pytest.approx(horizon)
    _assert_hosts_kept_their_own(out, {'a': [], 'b': [1], 'c': [2, 3]})
    FIGURES[f'partition_{factor}'] = {'cut_sim_s': [cut['down_t'], cut['up_t']],
                                      'missing_records': summary['missing_records']}
    print(f'\n[multihost] partition: C cut from t = {cut["down_t"]:.2f} to '
          f'{cut["up_t"]:.2f} s (sim); missing records {summary["missing_records"]}')


#: DDS ping-pong between hosts: pings, and wall seconds between them.
PINGS = 200
PING_PERIOD_S = 0.02
#: A round trip between two namespaces on one machine above this is a broken link, [s].
RTT_SANITY_S = 0.1


def _pingpong(net, ping_host, pong_host, tmp_path):
    envs = {h: dds_environment(_domain(), tmp_path / f'dds_{h}', interface=net.address[h],
                               peers=net.peers_of(h), peer_participants=PEER_PARTICIPANTS)
            for h in {ping_host, pong_host}}
    pong = net.start(pong_host, [sys.executable, '-c', multihost_net.PINGPONG, 'pong', '0',
                                 '0'], envs[pong_host], tmp_path / 'pong.log')
    ping = net.start(ping_host, [sys.executable, '-c', multihost_net.PINGPONG, 'ping',
                                 str(PINGS), str(PING_PERIOD_S)], envs[ping_host],
                     tmp_path / 'ping.log')
    try:
        ping.wait(timeout=120)
    finally:
        net.stop(pong, signal.SIGINT)
    result = json.loads((tmp_path / 'ping.log').read_text().strip().splitlines()[-1])
    return np.array(result['rtt_s']), result['lost']


def test_dds_latency_between_hosts(prefix, hosts, tmp_path):
    rtt, lost = _pingpong(hosts, 'a', 'b', tmp_path)
    assert lost == 0 and len(rtt) == PINGS
    one_way_ms = 1e3 * np.percentile(rtt, [50, 90, 99]) / 2
    assert np.median(rtt) < RTT_SANITY_S
    FIGURES['one_way_latency_ms'] = one_way_ms.tolist()
    print(f'\n[multihost] DDS one-way latency A -> B (half the round trip of {PINGS} reliable '
          f'String messages): p50 {one_way_ms[0]:.3f} ms, p90 {one_way_ms[1]:.3f} ms, p99 '
          f'{one_way_ms[2]:.3f} ms')


#: A test run that made its hosts, put a process in one, and is then killed (SIGKILL: no
#: cleanup of its own runs).
KILLED_RUN = """
import sys, time
sys.path.insert(0, sys.argv[1])
import multihost_net
net = multihost_net.Hosts(sys.argv[2], ['a'], owners=multihost_net.Path(sys.argv[3]))
net.create()
net.start('a', ['sleep', '300'], {}, multihost_net.Path(sys.argv[3]) / 'sleep.log')
print('ready', flush=True)
time.sleep(300)
"""


def test_what_a_killed_run_left_is_removed_by_the_next(tmp_path):
    """Namespaces and processes of a SIGKILLed test run are swept when the next one starts."""
    _require_namespaces()
    tag = f'mhk{os.getpid() % 100000}'
    support = Path(__file__).resolve().parents[1] / 'support'  # multihost_net.py's folder
    killed = subprocess.Popen([sys.executable, '-c', KILLED_RUN, str(support), tag,
                               str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert killed.stdout.readline().strip() == 'ready'
        left = [f'{tag}br', f'{tag}a']
        sleeper = multihost_net.netns_pids(f'{tag}a')
        assert sleeper
    finally:
        killed.kill()
        killed.wait()
    listed = multihost_net.ip('netns', 'list')
    assert all(ns in listed for ns in left)
    # The next run, on its way in, removes them, and the process inside.
    net = multihost_net.Hosts(f'mhn{os.getpid() % 100000}', ['a'], owners=tmp_path)
    try:
        net.create()
        assert sorted(net.swept) == sorted(left)
        listed = multihost_net.ip('netns', 'list')
        assert not any(ns in listed for ns in left)
        assert not any(_running(pid) for pid in sleeper)
    finally:
        net.remove()
    assert not list(tmp_path.glob('*.json'))


def _running(pid):
    """Whether ``pid`` is a live process (an unreaped zombie is not: it was killed)."""
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'
