"""
Every bad input is one line and exit 2, and a degenerate run still ends with its summary.

The corpus of issue 33: each case was a traceback, a hang or a silent acceptance at fb246e6.
``refused`` runs ``mas-sync`` in-process and checks the promise of the README: exit 2, one
line on stderr naming what is wrong, no traceback.
"""

import json

from mas_sync_ros import cli
from mas_sync_ros.core.codes import EXIT_USAGE
import pytest


def run(argv, capsys):
    """Run ``mas-sync ARGV`` in-process: (exit status, stdout, stderr lines)."""
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, [line for line in err.splitlines() if line.strip()]


def refused(argv, capsys, *words):
    """Assert ``mas-sync ARGV`` is refused with one line holding ``words``; return it."""
    status, _out, err = run(argv, capsys)
    assert status == EXIT_USAGE, (status, err)
    errors = [line for line in err if 'error' in line]
    assert len(errors) == 1 and errors[0] == err[-1], err
    assert 'Traceback' not in '\n'.join(err)
    for word in words:
        assert word in errors[0], (word, errors[0])
    return errors[0]


# --- item 4: a diverged or degenerate run still ends with its summary ----------------------

@pytest.mark.unit
@pytest.mark.parametrize('sets', [
    ['gain=fixed', 'kappa=1000.0', 'record_period=1.0'],
    ['gain=fixed', 'kappa=1000.0', 'record_period=1.0', 'loss=0.1', 'max_delay_ticks=1'],
])
def test_a_run_that_diverges_before_its_second_record_writes_its_summary(
        sets, tmp_path, capsys):
    out = tmp_path / 'run'
    argv = ['simulate', 'counterexample_3', '--out', out, '--quiet']
    for item in sets:
        argv += ['--set', item]
    status, stdout, err = run(argv, capsys)
    assert 'Traceback' not in '\n'.join(err)
    summary = json.loads((out / 'summary.json').read_text())
    assert (out / 'trace.csv').is_file() and (out / 'links.json').is_file()
    assert summary['diverged'] is True and summary['degraded'] is True
    assert 0 < summary['diverged_at_s'] <= 1.0
    assert summary['records'] == 1 and summary['final_max_error'] is None
    assert any(r.startswith('diverged') for r in summary['degraded_reasons'])
    assert json.loads(stdout)['diverged'] is True


# --- --out ----------------------------------------------------------------------------------

@pytest.mark.unit
def test_out_that_is_empty_a_file_or_unmakeable_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = ['simulate', 'counterexample_3', '--quiet', '--set', 'horizon=0.1', '--out']
    refused(base + [''], capsys, '--out: empty')
    assert not list(tmp_path.iterdir())
    (tmp_path / 'a_file').write_text('x')
    refused(base + ['a_file'], capsys, '--out: a_file exists and is not a directory')
    assert (tmp_path / 'a_file').read_text() == 'x'
    refused(base + ['a_file/run'], capsys, '--out: cannot make a_file/run')
    refused(base + ['/proc/no_such_place/run'], capsys, '--out: cannot make')
