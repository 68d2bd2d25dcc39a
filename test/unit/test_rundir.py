"""A run never destroys another: refusals before anything is written, fresh directories."""

import datetime
import hashlib
import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core.errors import RunDirectoryError
from mas_sync_ros.core.rundir import (agent_file, LATEST_LINK, MONITOR_FILES, new_run_dir,
                                      point_latest, refuse_existing, RUN_FILES)
from mas_sync_ros.spawner import cli as spawn
from mas_sync_ros.tool import cli
import pytest

pytestmark = pytest.mark.unit


def digests(root: Path) -> dict:
    """Every file under ``root`` (relative path -> sha256 of its bytes), links as targets."""
    out = {}
    for path in sorted(root.rglob('*')):
        key = str(path.relative_to(root))
        if path.is_symlink():
            out[key] = 'link:' + os.readlink(path)
        elif path.is_file():
            out[key] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            out[key] = 'dir'
    return out


def test_a_writer_refuses_its_own_files_and_names_them_and_what_to_do(tmp_path):
    (tmp_path / 'trace.csv').write_text('t\n')
    (tmp_path / 'bag').mkdir()
    with pytest.raises(RunDirectoryError) as info:
        refuse_existing(tmp_path, MONITOR_FILES)
    line = str(info.value)
    assert line.startswith(f'run_dir: {tmp_path} holds a run already (trace.csv, bag)')
    assert '-p run_dir:=' in line and '\n' not in line
    refuse_existing(tmp_path, ['links.json', agent_file(3)])  # not there: no refusal
    refuse_existing(tmp_path / 'new', RUN_FILES)  # no directory yet: nothing to refuse


def test_new_run_dirs_are_distinct_within_one_second_and_latest_follows(tmp_path):
    now = datetime.datetime(2026, 12, 24, 1, 2, 3)
    first = new_run_dir(tmp_path, 'counterexample_3', now)
    second = new_run_dir(tmp_path, 'counterexample_3', now)
    assert first.name == 'counterexample_3-20261224-010203'
    assert second.name == 'counterexample_3-20261224-010203-2'
    assert new_run_dir(tmp_path, '../x y', now).parent == tmp_path  # no path out of parent
    link = point_latest(first)
    assert link == tmp_path / LATEST_LINK and link.resolve() == first.resolve()
    point_latest(second)
    assert link.resolve() == second.resolve() and os.readlink(link) == second.name


def test_a_latest_that_is_not_a_link_is_left_alone(tmp_path):
    (tmp_path / LATEST_LINK).mkdir()
    (tmp_path / LATEST_LINK / 'mine').write_text('x')
    point_latest(new_run_dir(tmp_path, 'a'))
    assert (tmp_path / LATEST_LINK / 'mine').read_text() == 'x'


def test_simulate_into_a_run_is_refused_and_the_run_stays_byte_identical(tmp_path, capsys):
    out = tmp_path / 'a'
    argv = ['simulate', 'counterexample_3', '--set', 'horizon=1', '--out', str(out), '--quiet']
    assert cli.main(argv) == 0
    before = digests(out)
    assert {'trace.csv', 'summary.json', 'links.json'} <= set(before)
    capsys.readouterr()
    # Without --quiet too (as the README's block gives it): the refusal is the only line.
    assert cli.main(argv[:-1] + ['--seed', '2']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'mas-sync: error: --out: {out} holds a run')
    assert digests(out) == before


def test_spawn_into_a_run_is_refused_before_anything_is_built_written_or_started(
        tmp_path, monkeypatch, capsys):
    out = tmp_path / 'run'
    out.mkdir()
    (out / 'trace.csv').write_bytes(b'first run\n')
    (out / 'spawn.json').write_bytes(b'{}')
    before = digests(out)
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'ensure_built', lambda *a: started.append(a))
    code = spawn.main(['--scenario', 'counterexample_3', '--out', str(out), '--set',
                       'horizon=2', '--build-from', str(tmp_path)])
    assert code == 2 and started == []
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f'spawn: error: --out: {out} holds a run already (trace.csv, spawn.json); '
                   'nothing was written: give another --out, or none for a new '
                   'runs/<scenario>-<time>']
    assert digests(out) == before


def test_spawn_without_out_makes_a_new_directory_each_time(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    for _ in range(2):
        assert spawn.main(['--scenario', 'counterexample_3', '--set', 'horizon=2']) == 0
    first, second = (c.out for c in started)
    assert first != second and first.parent == second.parent == Path('runs')
    assert first.name.startswith('counterexample_3-')
    # Each has its own scenario file (the --set), and latest is the second.
    assert (first / 'scenario.yaml').is_file() and (second / 'scenario.yaml').is_file()
    assert (tmp_path / 'runs' / LATEST_LINK).resolve() == (tmp_path / second).resolve()


def test_a_spawn_with_a_bad_set_makes_no_run_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert spawn.main(['--scenario', 'counterexample_3', '--set', 'gain=nonsense']) == 2
    assert not (tmp_path / 'runs').exists() or not any(
        p.name != LATEST_LINK for p in (tmp_path / 'runs').iterdir())


def test_the_demo_refuses_an_out_that_holds_a_run(tmp_path):
    out = tmp_path / 'demo'
    out.mkdir()
    (out / 'distributed').mkdir()
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.run(['bash', str(repo / 'scripts' / 'run_demo.sh'), '--out', str(out)],
                          capture_output=True, text=True, timeout=60,
                          env={**os.environ, 'VENV': str(Path(sys.executable).parents[1])})
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f'run_demo.sh: --out {out} holds a run already; nothing was written: give another '
        '--out, or none for a new runs/demo/<scenario>-<time>']
    assert [p.name for p in out.iterdir()] == ['distributed']


def test_what_a_run_that_never_started_made_is_removed_and_nothing_else(tmp_path):
    from mas_sync_ros.core.rundir import forget_unstarted
    run = tmp_path / 'by_hand'
    (run / 'bag').mkdir(parents=True)
    (run / 'bag' / 'bag_0.mcap').write_bytes(b'x')
    (run / 'trace.csv').write_text('t\n')
    (run / 'notes.txt').write_text('mine')
    forget_unstarted(run, ['trace.csv', 'bag', 'links.json'])
    assert sorted(p.name for p in run.iterdir()) == ['notes.txt']
    (run / 'notes.txt').unlink()
    (run / 'links.json').write_text('{}')
    forget_unstarted(run, ['links.json'])
    assert not run.exists()  # emptied: gone, as if never made
