"""The spawner's live status line, from fake run directories."""

import io
import json
import os

from mas_sync_ros.core import diagnostics as diag
from mas_sync_ros.spawner import statusline
from mas_sync_ros.spawner.statusline import RunStatus, StatusLine
import pytest

pytestmark = pytest.mark.unit


class FakeClock:
    """A wall clock the test advances."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def clock_log(run_dir, *lines):
    """Append lines to the run's clock log, as the clock node writes them."""
    (run_dir / 'logs').mkdir(exist_ok=True)
    with open(run_dir / 'logs' / 'clock.log', 'a') as fh:
        for line in lines:
            fh.write(f'[INFO] [1797312907.679369546] [clock]: {line}\n')


def summary(run_dir, t, **more):
    """Write summary.json as the monitor does, with a fresh modification time."""
    data = {'simulated_s': t, 'horizon_s': 30.0, 'n_agents': 30, 'final_max_error': 0.0123,
            'final_unreachable_agents': 18, 'missing_records': [0] * 29 + [2],
            'lateness': {'fraction': 0.0}, **more}
    path = run_dir / 'summary.json'
    path.write_text(json.dumps(data))
    stamp = path.stat().st_mtime + t  # distinct modification times per rewrite
    os.utime(path, (stamp, stamp))


def test_discovery_then_progress_with_rate_and_eta(tmp_path):
    clock = FakeClock()
    run = RunStatus(tmp_path, clock=clock)
    assert run.poll().startswith('starting the nodes')
    clock_log(tmp_path, 'lockstep clock for x: 30 agents, h = 0.01 s, 3000 ticks',
              "start-up: waiting for 33: ['/links', '/leader/state']")
    assert run.poll().startswith('discovery: 0/33 ready, waiting for 33')
    clock_log(tmp_path, "start-up: waiting for 5: ['/agent_07/state']")
    assert run.poll().startswith('discovery: 28/33 ready, waiting for 5')
    clock_log(tmp_path, 'all nodes discovered after 4.40 s')
    assert run.poll().startswith('discovered after 4.4 s; waiting for the first samples')
    assert run.horizon_s == pytest.approx(30.0)
    summary(tmp_path, 1.0)
    clock.now += 3.0
    first = run.poll()
    assert first.startswith('t 1.00/30 s (3 %)') and 'rtf' not in first  # one sample: no rate
    clock.now += 10.0
    summary(tmp_path, 3.5)
    line = run.poll()
    # 2.5 sim seconds in 10 wall seconds: rtf 0.25; 26.5 s left: 106 s.
    assert line == ('t 3.50/30 s (12 %)  rtf 0.25  ETA 1m46s  max error 0.0123  '
                    'unreachable 18/30  missing 2  late 0.00 %')


def test_a_partly_written_log_line_waits_and_a_bad_summary_is_skipped(tmp_path):
    run = RunStatus(tmp_path, clock=FakeClock())
    (tmp_path / 'logs').mkdir()
    with open(tmp_path / 'logs' / 'clock.log', 'w') as fh:
        fh.write('[INFO] [1] [clock]: start-up: waiting for 3')  # no newline yet
    assert run.poll().startswith('starting the nodes')
    with open(tmp_path / 'logs' / 'clock.log', 'a') as fh:
        fh.write("3: ['/links']\n")
    assert run.poll().startswith('discovery: 0/33')
    (tmp_path / 'summary.json').write_text('{"simulated_s": 1')  # torn: ignored
    assert run.poll().startswith('discovery: 0/33')


def test_a_summary_older_than_the_run_is_ignored(tmp_path):
    summary(tmp_path, 7.0)
    os.utime(tmp_path / 'summary.json', (1.0, 1.0))
    assert RunStatus(tmp_path, clock=FakeClock()).poll().startswith('starting the nodes')


def test_a_terminal_line_is_rewritten_in_place_and_ended_at_close():
    out = io.StringIO()
    line = StatusLine(out, tty=True, prefix='> ')
    line.show('a')
    line.show('a')  # unchanged: nothing written
    line.show('b')
    line.close()
    assert out.getvalue() == '\r\x1b[K> a\r\r\x1b[K> b\r\n'


def test_plain_output_gets_one_line_per_period():
    out, clock = io.StringIO(), FakeClock()
    line = StatusLine(out, tty=False, period_s=5.0, prefix='', clock=clock)
    for k in range(11):  # 10 s in 1 s steps
        line.show(f'line {k}')
        clock.now += 1.0
    line.close()
    assert out.getvalue() == 'line 0\nline 5\nline 10\n'


def test_show_and_done_follow_a_run_directory(tmp_path, capsys):
    clock_log(tmp_path, "start-up: waiting for 4: ['/links']")
    statusline.show(tmp_path)
    statusline.done(tmp_path)
    statusline.done(tmp_path)  # a second end does nothing
    printed = capsys.readouterr().out  # not a terminal: one plain line
    assert printed.startswith('[status] discovery: 0/4 ready, waiting for 4 (')
    assert printed.count('\n') == 1 and printed.endswith('s)\n')


# --- /diagnostics ---------------------------------------------------------------------------

def run_summary(**more):
    """Return a monitor's summary of a 3-agent lockstep run, mid-way and clean."""
    data = {'mode': 'distributed-lockstep', 'simulated_s': 2.0, 'horizon_s': 4.0,
            'record_period_s': 0.05, 'records': 41, 'wall_time_s': 8.5, 'n_agents': 3,
            'final_max_error': 0.25, 'final_unreachable_agents': 1,
            'final_applied_gains': [1.5, 2.0, None], 'missing_records': [0, 0, 0],
            'rejected_messages': 0, 'foreign_writers': {}, 'links_silent_s': 0.0,
            'diverged': False,
            'lateness': {'agent_ticks': 600, 'late_or_missing': 0, 'fraction': 0.0,
                         'late_ticks': [0, 0, 0]}}
    data.update(more)
    return data


def values(diag):
    return dict(diag.values)


def test_a_clean_run_is_ok_while_short_of_its_horizon_and_error_once_it_stopped_early():
    assert diag.run_level(run_summary(), finished=False) == (diag.OK, 'running, clean')
    level, message = diag.run_level(run_summary(), finished=True)
    assert level == diag.ERROR and 'stopped early: 2 of 4 s' in message
    done = run_summary(simulated_s=4.0, records=81)
    assert diag.run_level(done, finished=True) == (diag.OK, 'finished, clean')
    assert diag.run_level(None, finished=False) == (diag.OK, 'waiting for the first record')


@pytest.mark.parametrize('more, reason', [
    ({'missing_records': [0, 2, 0]}, 'missing_records: 2 agent-records missing'),
    ({'rejected_messages': 3}, 'rejected_messages: 3 messages rejected'),
    ({'foreign_writers': {'/agent_02/state': 2}}, 'foreign_writers: 1 topics'),
    ({'links_silent_s': 0.5}, 'links_silent'),
    ({'diverged': True}, 'diverged'),
    # Lockstep allows no late input at all.
    ({'lateness': {'agent_ticks': 600, 'late_or_missing': 1, 'fraction': 1 / 600}},
     'lateness: 1 of 600 agent-ticks'),
    # Realtime: above 1 % of agent-ticks.
    ({'mode': 'distributed-realtime',
      'lateness': {'agent_ticks': 600, 'late_or_missing': 7, 'fraction': 7 / 600}},
     'lateness: 7 of 600 agent-ticks (1.2%)'),
])
def test_a_degraded_run_is_error_with_its_reason(more, reason):
    level, message = diag.run_level(run_summary(**more), finished=False)
    assert level == diag.ERROR
    assert message.startswith('running, degraded: ') and reason in message


def test_a_realtime_run_with_late_inputs_within_the_limit_is_warn():
    late = {'agent_ticks': 600, 'late_or_missing': 3, 'fraction': 3 / 600,
            'late_ticks': [0, 3, 0]}
    level, message = diag.run_level(
        run_summary(mode='distributed-realtime', lateness=late), finished=False)
    assert level == diag.WARN
    assert message == ('running, late: 3 of 600 agent-ticks (0.50 %) had a late or missing '
                       'input')


def test_diagnostics_carry_the_summary_figures_and_one_status_per_agent():
    s = run_summary(mode='distributed-realtime',
                    lateness={'agent_ticks': 600, 'late_or_missing': 3, 'fraction': 0.005,
                              'late_ticks': [0, 3, 0]})
    diags = diag.run_diagnostics(s, hardware_id='counterexample_3 seed 1', rtf=0.75,
                                 error_norm=[0.125, 0.25, float('nan')],
                                 believed=[True, False, False], true=[True, True, False])
    assert [d.name for d in diags] == ['mas_sync_ros: run', 'mas_sync_ros: agent_01',
                                       'mas_sync_ros: agent_02', 'mas_sync_ros: agent_03']
    assert {d.hardware_id for d in diags} == {'counterexample_3 seed 1'}
    run = values(diags[0])
    assert run['sim_time_s'] == '2.0' and run['horizon_s'] == '4.0'
    assert run['real_time_factor'] == '0.75' and run['wall_time_s'] == '8.5'
    assert run['late_percent'] == '0.5' and run['late_agent_ticks'] == '3'
    assert run['missing_records'] == '0' and run['rejected_messages'] == '0'
    assert run['foreign_writers'] == '0' and run['foreign_writer_topics'] == ''
    assert run['max_error'] == '0.25' and run['unreachable_agents'] == '1'
    assert diags[0].level == diag.WARN
    # Agent 1: clean and reachable; 2: late ticks; 3: no sample at the last record.
    assert (diags[1].level, diags[1].message) == (diag.OK, 'reachable')
    assert values(diags[1]) == {'error_norm': '0.125', 'reachable': '1', 'reachable_true': '1',
                                'gain': '1.5', 'missing_records': '0', 'late_ticks': '0'}
    assert diags[2].level == diag.WARN and diags[2].message.startswith('not reachable')
    assert values(diags[2])['late_ticks'] == '3' and values(diags[2])['reachable'] == '0'
    assert (diags[3].level, diags[3].message) == (diag.ERROR, 'no sample at the last record')
    assert values(diags[3])['error_norm'] == 'nan' and values(diags[3])['gain'] == 'nan'
    # Names, keys and the run id hold no '/', so tools do not split them into trees.
    assert not any('/' in d.name + d.hardware_id + ''.join(k for k, _ in d.values)
                   for d in diags)


def test_a_diverged_agent_is_error_and_before_the_first_record_only_the_run_is_shown():
    diags = diag.run_diagnostics(run_summary(), hardware_id='x', error_norm=[float('inf')],
                                 believed=[True], true=[True])
    assert (diags[1].level, diags[1].message) == (diag.ERROR, 'reachable, diverged')
    only = diag.run_diagnostics(None, hardware_id='x')
    assert len(only) == 1 and only[0].level == diag.OK
    assert values(only[0]) == {'real_time_factor': 'nan'}


def test_rate_window_measures_over_the_last_window():
    rate = diag.RateWindow(window_s=10.0)
    assert rate.rate() is None
    rate.add(0.0, 0.0)
    assert rate.rate() is None
    rate.add(5.0, 1.0)
    assert rate.rate() == pytest.approx(0.2)
    rate.add(20.0, 31.0)   # the first sample is older than the window: dropped
    rate.add(21.0, 33.0)
    assert rate.rate() == pytest.approx((33.0 - 1.0) / (21.0 - 5.0))


def test_the_statuses_of_many_agents_read_the_summarys_lists_once():
    # The monitor publishes them every second: read per agent, 1000 agents' statuses took
    # 0.2 s of its CPU (1000 x 1000 conversions) while it was behind the clock.
    class Counting(dict):
        reads = 0

        def get(self, key, default=None):
            if key in ('missing_records', 'lateness', 'final_applied_gains'):
                Counting.reads += 1
            return super().get(key, default)
    n = 1000
    s = Counting(run_summary(missing_records=[1] * n, final_applied_gains=[2.0] * n,
                             lateness={'agent_ticks': 10 * n, 'late_or_missing': n,
                                       'late_ticks': [1] * n}))
    base = Counting.reads
    diags = diag.run_diagnostics(s, hardware_id='x', error_norm=[0.5] * n,
                                 believed=[True] * n, true=[True] * n)
    assert len(diags) == n + 1 and Counting.reads - base <= 10
    assert values(diags[n]) == {'error_norm': '0.5', 'reachable': '1', 'reachable_true': '1',
                                'gain': '2.0', 'missing_records': '1', 'late_ticks': '1'}


def test_diagnostics_numbers_read_as_people_write_them():
    # 760 ticks of 0.01 s summed: 7.6000000000000005 (what `ros2 topic echo` showed).
    t = sum([0.01] * 760)
    assert repr(t) != '7.6'
    s = run_summary(simulated_s=t, final_max_error=1 / 3, wall_time_s=float('inf'))
    run = values(diag.run_diagnostics(s, hardware_id='x', rtf=None, error_norm=[],
                                      believed=[], true=[])[0])
    assert run['sim_time_s'] == '7.6' and float(run['sim_time_s']) == pytest.approx(t)
    assert run['max_error'] == '0.333333333333' and run['wall_time_s'] == 'inf'
    assert run['real_time_factor'] == 'nan'
