"""Degraded runs: the summary's verdict, the spawner's exit status, compare's refusal."""

import json
import subprocess
import sys

from mas_sync_ros.core import codes
from mas_sync_ros.core.metrics import (comparison_problems, degradation,
                                       REALTIME_LATE_FRACTION_LIMIT, run_coverage)
from mas_sync_ros.core.tracefile import TraceRecord, TraceWriter
from mas_sync_ros.spawner import verdict
import numpy as np
import pytest

pytestmark = pytest.mark.unit

N_AGENTS = 3
RECORD_PERIOD_S = 0.05


def clean_summary(**changes):
    """Return the summary of a complete 3-agent lockstep run of 4 s (81 records)."""
    summary = {
        'mode': 'distributed-lockstep', 'n_agents': N_AGENTS, 'horizon_s': 4.0,
        'simulated_s': 4.0, 'records': 81, 'missing_records': [0, 0, 0],
        'rejected_messages': 0, 'diverged': False,
        'lateness': {'agent_ticks': 1200, 'late_or_missing': 0, 'fraction': 0.0,
                     'late_ticks': [0, 0, 0]},
    }
    summary.update(changes)
    return summary


def test_a_complete_run_is_not_degraded():
    assert degradation(clean_summary()) == (False, [])
    # A simulator summary (no lateness, no missing_records) is judged on what it has.
    assert degradation({'horizon_s': 6.0, 'simulated_s': 6.0, 'diverged': False}) == \
        (False, [])


def test_missing_records_degrade_with_counts():
    degraded, reasons = degradation(clean_summary(missing_records=[0, 271, 3]))
    assert degraded
    assert reasons == ['missing_records: 274 agent-records missing (agent 2: 271, agent 3: 3)']


def test_any_lateness_degrades_a_lockstep_run():
    late = {'agent_ticks': 1200, 'late_or_missing': 1, 'fraction': 1 / 1200}
    degraded, reasons = degradation(clean_summary(lateness=late))
    assert degraded and reasons[0].startswith('lateness: 1 of 1200 agent-ticks')


def test_a_silent_injector_degrades_the_run():
    # The links may have been frozen while the fault injector was hung (SIGSTOP) or starved.
    assert degradation(clean_summary(links_silent_s=0.0)) == (False, [])
    degraded, reasons = degradation(clean_summary(links_silent_s=1.25))
    assert degraded and reasons[0].startswith('links_silent: for 1.25 s of the run')


def test_realtime_lateness_degrades_above_the_limit_only():
    ticks = 10000
    below = int(REALTIME_LATE_FRACTION_LIMIT * ticks)
    for n_late, expected in ((below, False), (below + 1, True)):
        late = {'agent_ticks': ticks, 'late_or_missing': n_late, 'fraction': n_late / ticks}
        degraded, reasons = degradation(clean_summary(mode='distributed-realtime',
                                                      lateness=late))
        assert degraded is expected, reasons
    assert '(1.0%)' in reasons[0] and 'limit 1%' in reasons[0]


def test_rejected_messages_and_divergence_degrade():
    _, reasons = degradation(clean_summary(rejected_messages=7, diverged=True))
    assert reasons == ['rejected_messages: 7 messages rejected',
                       'diverged: the error exceeded the divergence bound']


def test_a_run_that_stopped_early_is_degraded():
    # Stopped at 3 s of a 20 s horizon: 61 records.
    degraded, reasons = degradation(clean_summary(horizon_s=20.0, simulated_s=3.0,
                                                  records=61))
    assert degraded and reasons == ['stopped early: 3 of 20 s simulated (61 records)']
    # Within one record period of the horizon (a horizon off the record grid) is complete.
    assert not degradation(clean_summary(horizon_s=4.03))[0]


def write_run(run_dir, t_end, missing=(), summary=None):
    """Write a 3-agent trace.csv (records every 0.05 s up to ``t_end``), and a summary."""
    run_dir.mkdir(parents=True)
    with TraceWriter(run_dir / 'trace.csv', 2) as writer:
        for k in range(int(round(t_end / RECORD_PERIOD_S)) + 1):
            t = k * RECORD_PERIOD_S
            x0 = np.array([np.sin(t), np.cos(t)])
            agents = np.arange(1, N_AGENTS + 1)
            e = np.exp(-t) * np.stack([agents, -agents], axis=1).astype(float)
            present = np.array([(k, i) not in missing for i in agents])
            ones = np.ones(N_AGENTS)
            writer.write(TraceRecord(t=t, x0=x0, e=e, gain=ones, believed=ones > 0,
                                     true=ones > 0, present=present))
    if summary is not None:
        (run_dir / 'summary.json').write_text(json.dumps(summary))
    return run_dir


def compare(a, b, *extra):
    return subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'compare', str(a), str(b),
                           *extra], capture_output=True, text=True, timeout=120)


def test_compare_fails_when_a_run_misses_agent_records(tmp_path):
    full = write_run(tmp_path / 'full', 2.0)
    gaps = write_run(tmp_path / 'gaps', 2.0, missing={(k, 2) for k in range(10, 20)})
    proc = compare(full, gaps)
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert 'EQUAL' in proc.stdout  # on the records both have
    assert 'INCOMPLETE' in proc.stdout and 'misses 10 agent-records' in proc.stdout
    proc = compare(full, gaps, '--allow-missing')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'accepted with --allow-missing' in proc.stdout


def test_compare_fails_when_one_run_stopped_early(tmp_path):
    full = write_run(tmp_path / 'full', 20.0)
    short = write_run(tmp_path / 'short', 3.0)
    proc = compare(full, short, '--json')
    assert proc.returncode == 3, proc.stdout + proc.stderr
    assert 'different time spans' in proc.stdout and '0-3 s' in proc.stdout
    result = json.loads(proc.stdout.strip().splitlines()[-1])  # JSON stays the last line
    assert result['equal'] and len(result['incomplete']) == 1
    assert compare(full, short, '--allow-missing').returncode == 0


def test_compare_of_two_complete_runs_passes(tmp_path):
    proc = compare(write_run(tmp_path / 'a', 2.0), write_run(tmp_path / 'b', 2.0))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'INCOMPLETE' not in proc.stdout


def test_coverage_counts_an_agent_that_never_reported(tmp_path):
    # Agent 3 is absent from every record: the trace alone shows 2 agents, the summary 3.
    run = write_run(tmp_path / 'run', 1.0, missing={(k, 3) for k in range(21)},
                    summary={'n_agents': 3, 'horizon_s': 1.0, 'missing_records': [0, 0, 21]})
    cov = run_coverage(run)
    assert cov['missing'] == 21 and cov['span_s'] == [0.0, 1.0] and cov['records'] == 21
    other = dict(cov, missing=0)
    assert comparison_problems(other, other) == []
    assert comparison_problems(other, cov, names=('sim', 'ros')) == \
        ['run ros misses 21 agent-records']


def test_run_verdict_from_the_summary_and_the_spawner(tmp_path):
    assert verdict.run_verdict(tmp_path) == (codes.EXIT_DEGRADED,
                                             ['no summary.json: the monitor recorded nothing'])
    (tmp_path / 'summary.json').write_text(json.dumps(clean_summary()))
    assert verdict.run_verdict(tmp_path) == (codes.EXIT_OK, [])
    code, reasons = verdict.run_verdict(tmp_path, ['fault injector died at 3.0 s wall'])
    assert code == codes.EXIT_DEGRADED and reasons == ['fault injector died at 3.0 s wall']
    (tmp_path / 'summary.json').write_text(json.dumps(clean_summary(rejected_messages=2)))
    assert verdict.run_verdict(tmp_path) == (codes.EXIT_DEGRADED,
                                             ['rejected_messages: 2 messages rejected'])
