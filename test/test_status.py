"""The spawner's live status line, from fake run directories."""

import io
import json
import os

from mas_sync_ros import status
from mas_sync_ros.status import RunStatus, StatusLine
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
    status.show(tmp_path)
    status.done(tmp_path)
    status.done(tmp_path)  # a second end does nothing
    printed = capsys.readouterr().out  # not a terminal: one plain line
    assert printed.startswith('[status] discovery: 0/4 ready, waiting for 4 (')
    assert printed.count('\n') == 1 and printed.endswith('s)\n')
