"""
Run keys against real runs (issue 30): a peer that copies the wire is refused, not taken.

The intruder (``test/support/copier.py``) reads the run's messages, copies the run id, the
frames (MACs included) and the clock's tag, then forges samples, "all up" link states and a
far-future tick and replays genuine samples.  With the key the spawner makes, none of it
reaches the control: the run equals the sampled simulation of its links, every topic it
wrote on is reported, exit 3.  Without a key (``--no-run-key``) the run id check alone is
today's: the intruder is reported and its forgeries are taken.  Bad key files and nodes
with different keys end with one line.
"""

import json
import os
from pathlib import Path
import re
import sys

from mas_sync_ros.core import codes
from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.runkey import RunKey
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.nodes.configcheck import SEEN_BAD_MAC
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, supervise
import numpy as np
import pytest
from support import runs
import test_by_hand as by_hand

pytestmark = [pytest.mark.system, pytest.mark.slow]

COPIER = Path(__file__).resolve().parents[1] / 'support' / 'copier.py'
#: Sim seconds of each run (1200 ticks) and the tick from which the copier writes.
HORIZON_S = 12.0
COPIER_FROM_TICK = 100
#: A keyed run against the sampled simulation of its links.
TOLERANCE = 1e-9
#: The topics the copier writes on.
WRITTEN = ('/agent_02/state', '/links', '/clock', '/clock/auth')


def _copied_run(prefix, tmp_path, offset, *spawn_args):
    """Run counterexample_3 with the copier beside it; return (exit status, summary, out)."""
    out = tmp_path / 'run'
    domain = runs.domain(offset)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', runs.spawn_argv(prefix, out, domain, HORIZON_S)
                          + list(spawn_args), dict(os.environ))
        env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start('copier', [sys.executable, str(COPIER), '--after-tick',
                               str(COPIER_FROM_TICK)], env)
        code = run.wait(timeout=240)
    log = (tmp_path / 'logs' / 'copier.log').read_text()
    first = re.search(r'rogue: heard tick (\d+), writing', log)
    assert first and int(first.group(1)) <= 600, f'the copier did not write: {log[-800:]!r}'
    wrote = re.search(r'rogue: wrote (\d+) forged and (\d+) replayed', log)
    assert wrote and int(wrote.group(1)) > 1000 and int(wrote.group(2)) > 100, log[-800:]
    summary = json.loads((out / 'summary.json').read_text())
    print(f'exit {code}; {wrote.group(0)}; {log.strip().splitlines()[0]}; '
          f'{summary["foreign_messages"]}; reasons {summary["degraded_reasons"]}; '
          f'reference {summary["reference_check"]}')
    return code, summary, out


def _max_difference(out: Path) -> float:
    """Largest difference of the run's error norms to the sampled simulation of its links."""
    sc = load_scenario('counterexample_3', [f'horizon={HORIZON_S}', 'mode=sampled'])
    res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    return float(np.max(np.abs(tr['error_norm'][:, 1:] - res.error_norm)))


def test_a_peer_that_copies_the_wire_is_refused_with_a_key(prefix, tmp_path):
    code, summary, out = _copied_run(prefix, tmp_path, 71)
    key = RunKey((out / 'run.key').read_bytes())
    assert summary['run_key'] == key.fingerprint and summary['run_id_check'] is True
    # Nothing it wrote was taken: the run is the simulation of its own links.
    assert summary['missing_records'] == [0, 0, 0] and summary['simulated_s'] == HORIZON_S
    assert _max_difference(out) <= TOLERANCE
    assert summary['reference_check']['equal'], summary['reference_check']
    # Every topic it wrote on is reported; what came on the read ones failed the MAC.
    assert set(WRITTEN) <= set(summary['foreign_writers']), summary['foreign_writers']
    for topic in ('/agent_02/state', '/links', '/clock/auth'):
        assert summary['foreign_messages'][topic].get(SEEN_BAD_MAC, 0) > 0, topic
    assert code == codes.EXIT_DEGRADED
    assert any(r.startswith('foreign_writers') for r in summary['degraded_reasons'])
    # Agent 1, which hears agent 2, refused the forgeries by their MAC and the unchanged
    # replays as stale.
    stats = json.loads((out / 'agents' / 'agent_01.json').read_text())
    assert stats['rejected'].get('mac', 0) > 0 and stats['rejected'].get('stale', 0) > 0, stats
    # The key is in no file of the run but its own.
    secret = (out / 'run.key').read_bytes()
    for path in out.rglob('*'):
        if path.is_file() and path.name != 'run.key':
            data = path.read_bytes()
            assert secret not in data and secret.hex().encode() not in data, path


def test_a_peer_that_copies_the_wire_is_reported_and_taken_without_a_key(prefix, tmp_path):
    code, summary, out = _copied_run(prefix, tmp_path, 72, '--no-run-key')
    assert summary['run_key'] is None and summary['run_id_check'] is True
    assert not (out / 'run.key').exists()
    assert set(WRITTEN) - {'/clock/auth'} <= set(summary['foreign_writers'])
    assert code == codes.EXIT_DEGRADED
    # The run id check alone: its forgeries carried the run id and reached the control.
    assert _max_difference(out) > TOLERANCE
    assert not summary['reference_check']['equal']


# --- bad keys -------------------------------------------------------------------------------


@pytest.mark.parametrize('case', ['missing', 'short', 'group_readable', 'world_readable'])
def test_a_node_given_a_bad_key_file_says_so_in_one_fatal_line(prefix, tmp_path, case):
    import subprocess
    path = tmp_path / 'run.key'
    if case != 'missing':
        path.write_bytes(os.urandom(31 if case == 'short' else 32))
        path.chmod({'short': 0o600, 'group_readable': 0o640, 'world_readable': 0o604}[case])
    env = build.package_environment(prefix, loopback_environment(runs.domain(73),
                                                                 tmp_path / 'dds'))
    exe = Path(prefix) / 'mas_sync_ros' / 'lib' / 'mas_sync_ros' / 'clock'
    proc = subprocess.run([str(exe), '--ros-args', '-p', 'scenario:=counterexample_3',
                           '-p', f'run_key_file:={path}'], env=env, capture_output=True,
                          text=True, timeout=60)
    lines = [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]
    fatal = [line for line in lines if 'FATAL' in line]
    assert proc.returncode == 2, lines
    assert len(fatal) == 1 and f'run_key_file: {path}' in fatal[0], lines
    assert 'Traceback' not in proc.stderr


def test_nodes_with_different_keys_refuse_each_other_by_hand(prefix, tmp_path):
    """The README's run by hand, follower 2 given another key: one line with both prints."""
    keys = {}
    for name in ('a', 'b'):
        keys[name] = tmp_path / f'{name}.key'
        keys[name].write_bytes(os.urandom(32))
        keys[name].chmod(0o600)

    def keyed(line):
        return f'{line} -p run_key_file:={keys["b" if line.endswith("agent_id:=2") else "a"]}'

    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        _, names = by_hand.start_terminals(group, prefix, tmp_path, runs.domain(74), keyed)
        status, ending = by_hand.wait_all(group, 90)
    logs = {n: (tmp_path / 'logs' / f'{n}.log').read_text() for n in names}
    fa, fb = (RunKey(keys[k].read_bytes()).fingerprint for k in 'ab')
    odd = next(n for n, v in logs.items() if '[agent_02.follower]' in v)
    fatal = [line for line in logs[odd].splitlines() if 'FATAL' in line]
    assert status[odd] == 2 and len(fatal) == 1, logs[odd]
    assert f'run_key: clock {fa}, /agent_02/follower {fb}' in fatal[0], fatal
    clock = next(n for n in names if n.endswith('clock'))
    assert status[clock] == 2 and 'refusing to start: /agent_02/follower' in logs[clock]
    assert all(status[n] == 1 for n in names if n not in (odd, clock)), status
    assert ending is not None and ending <= by_hand.REFUSAL_END_S, ending
    for text in logs.values():  # fingerprints only, never a key
        for k in keys.values():
            assert k.read_bytes().hex() not in text


def test_the_readme_run_by_hand_with_a_key_ends_complete_and_equal(prefix, tmp_path):
    """
    The key command for runs by hand, and its ``-p run_key_file:=`` on every node.

    The README's by-hand section links docs/distributed.md "Runs started by hand" for them.
    """
    readme = by_hand.README.read_text()
    assert 'docs/distributed.md#runs-started-by-hand' in readme
    docs = (by_hand.README.parent / 'docs' / 'distributed.md').read_text()
    section = docs[docs.index('## Runs started by hand'):]
    section = section[:section.index('\n## ', 1)]
    # As rendered: a line break inside a code span is a space.
    make = ' '.join(re.search(r'`(\(umask 077[^`]*)`', section).group(1).split())
    param = ' '.join(re.search(r'`(-p run_key_file:=[^`]*)`', section).group(1).split())
    work = tmp_path / 'work'
    work.mkdir()
    import subprocess
    subprocess.run(['bash', '-c', make], cwd=work, check=True)
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        by_hand.start_terminals(group, prefix, tmp_path, runs.domain(75),
                                lambda line: f'{line} {param}')
        status, _ = by_hand.wait_all(group, 120)
    assert status == dict.fromkeys(status, 0), status
    out = work / 'runs' / 'by_hand'
    summary = json.loads((out / 'summary.json').read_text())
    key = next(p for p in work.iterdir() if p.is_file())
    assert summary['run_key'] == RunKey(key.read_bytes()).fingerprint
    assert summary['missing_records'] == [0, 0, 0] and summary['bag_complete'] is True
    assert not summary['foreign_writers'] and summary['rejected_messages'] == 0
    sc = load_scenario('counterexample_3', ['horizon=10', 'mode=sampled'])
    res = simulate(sc, seed=1, schedule=LinkSchedule.load(out / 'links.json', sc.topology))
    tr = read_trace(out / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                               atol=TOLERANCE)
