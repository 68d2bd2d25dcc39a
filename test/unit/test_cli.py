import json
import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.unit


def run(*args):
    return subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', *args],
                          capture_output=True, text=True, timeout=120)


def test_simulate_writes_summary_trace_and_schedule(tmp_path):
    out = tmp_path / 'run'
    proc = run('simulate', 'counterexample_3', '--seed', '2', '--set', 'horizon=6',
               '--set', 'protocol=plain', '--set', 'gain=fixed', '--out', str(out))
    assert proc.returncode == 0, proc.stderr
    assert 't =' in proc.stderr  # progress
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['protocol'] == 'plain' and summary['gain'] == 'fixed'
    assert summary['seed'] == 2 and summary['horizon_s'] == 6.0
    assert set(summary['max_error_at']) == {'5'}
    header = (out / 'trace.csv').read_text().splitlines()[0]
    assert header.startswith('t,agent,x1,x2,x3,x4,e1,e2,e3,e4,error_norm')
    assert json.loads((out / 'links.json').read_text())['events']
    # Replaying the saved schedule reproduces the run exactly.
    again = tmp_path / 'again'
    proc = run('simulate', 'counterexample_3', '--seed', '2', '--set', 'horizon=6',
               '--set', 'protocol=plain', '--set', 'gain=fixed', '--schedule',
               str(out / 'links.json'), '--out', str(again), '--quiet')
    assert proc.returncode == 0, proc.stderr
    assert (again / 'trace.csv').read_text() == (out / 'trace.csv').read_text()


def test_design_prints_gains_and_theorem_quantities():
    proc = run('design', 'paper_manipulators_30')
    assert proc.returncode == 0, proc.stderr
    for word in ('K (A - k* B K Hurwitz)', 'P (sym', 'calK = K K^T B^T P', 'Theta',
                 'm_c', 'wp_star', 'wp_diamond', 'ZOH critical'):
        assert word in proc.stdout


def test_design_of_an_observer_scenario_prints_the_observer_gains():
    proc = run('design', 'observer_counterexample_3')
    assert proc.returncode == 0, proc.stderr
    for word in ('distributed observer', 'observability rank 4 of 4', 'K (A - k* K C Hurwitz)',
                 'calK = P^-1 C^T K^T P^2 K', 'break-even reachable fraction 10.1%'):
        assert word in proc.stdout
    assert 'wp_star' not in proc.stdout


def test_design_names_the_protocol_and_what_covers_it():
    proc = run('design', 'paper_motors_4', '--set', 'protocol=hybrid')
    assert proc.returncode == 0, proc.stderr
    assert 'protocol hybrid: beta_ij = alpha_ij if l_i = 0, alpha_ij l_j if l_i = 1' in \
        proc.stdout
    # The motors' graph 3 (2 -> 1 while neither is reachable) and 2 (no leader: 2 -> 3 -> 4
    # -> 1) leave directed chains; graphs 1, 4, 5 and 6 have no arc among unreachable agents.
    assert 'unreachable parts strongly connected in 4 of 6 graphs (not in graph 2, 3)' in \
        proc.stdout
    assert 'protocol ntm: beta_ij = alpha_ij (l_i AND l_j)' in run(
        'design', 'paper_motors_4').stdout
    assert 'directed chain' in run('design', 'paper_manipulators_30', '--set',
                                   'protocol=hybrid').stdout


def test_scenarios_lists_the_packaged_ones():
    proc = run('scenarios')
    assert proc.returncode == 0
    for name in ('paper_manipulators_30', 'paper_motors_4', 'counterexample_3'):
        assert name in proc.stdout


def test_bad_override_exits_2():
    proc = run('simulate', 'counterexample_3', '--set', 'protocol=gossip', '--out', '/tmp/x')
    assert proc.returncode == 2
    assert 'control.protocol' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.parametrize('seed', ['-5', str(2 ** 31)])
def test_a_seed_out_of_range_is_one_line_and_exit_2(seed, tmp_path):
    proc = run('simulate', 'counterexample_3', '--seed', seed, '--out', str(tmp_path / 'x'))
    assert proc.returncode == 2 and 'Traceback' not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f'mas-sync: error: --seed: {seed} is outside 0..2147483647']
    assert not (tmp_path / 'x').exists()


def test_spawn_passes_the_protocol_to_every_node(tmp_path, monkeypatch):
    from mas_sync_ros.spawner import cli as spawn, plan
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    assert spawn.main(['--scenario', 'counterexample_3', '--out', str(tmp_path / 'run'),
                       '--protocol', 'hybrid']) == 0
    for _name, argv in plan.node_commands(started[0]):
        assert argv[argv.index('protocol:=hybrid') - 1] == '-p'
    with pytest.raises(SystemExit):
        spawn.main(['--scenario', 'counterexample_3', '--protocol', 'gossip'])


def test_the_spawner_waits_for_the_monitor_to_end_by_itself_and_no_longer():
    from mas_sync_ros.spawner import supervise

    class Monitor:
        """A monitor process that ends by itself after a few looks."""

        def __init__(self, looks):
            self.looks, self.seen = looks, 0

        def poll(self):
            self.seen += 1
            return 0 if self.seen > self.looks else None
    # Longer than the old fixed 1 s wait: it is waited for until it has ended.
    late = Monitor(looks=int(1.5 / supervise.END_POLL_S))
    supervise.await_monitor(late, lambda: False)
    assert late.poll() == 0 and late.seen > late.looks
    # Interrupted (Ctrl-C): no more waiting.
    hung = Monitor(looks=10 ** 9)
    supervise.await_monitor(hung, lambda: True)
    assert hung.seen == 1


def test_the_spawner_waits_for_a_monitor_whose_recording_grows(tmp_path, monkeypatch):
    # At 1000 agents the monitor was still working off its readers' samples when the clock
    # was done (0.15 of 2 s recorded); it was stopped 10 s later, its recording cut off.
    from mas_sync_ros.spawner import supervise
    monkeypatch.setattr(supervise, 'MONITOR_IDLE_WAIT_S', 0.5)
    monkeypatch.setattr(supervise, 'END_POLL_S', 0.02)
    trace = tmp_path / supervise.TRACE_FILE

    class Monitor:
        """A monitor that appends to its trace at every look for ``busy_s``, then hangs."""

        def __init__(self, busy_s):
            self.until = time.monotonic() + busy_s

        def poll(self):
            if time.monotonic() < self.until:
                with open(trace, 'a') as fh:
                    fh.write('row\n')
            return None
    start = time.monotonic()
    supervise.await_monitor(Monitor(busy_s=1.5), lambda: False, tmp_path)
    waited = time.monotonic() - start
    # Past the idle wait while it grows; given up once it has not grown for the idle wait
    # (from its last growth, up to a look before the 1.5 s).
    assert 1.5 + 0.5 - 0.1 <= waited < 1.5 + 0.5 + 1.0
    assert supervise.recording_size(tmp_path) == trace.stat().st_size > 0
