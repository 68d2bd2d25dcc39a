"""
Every numeric argument of ``mas-sync`` and of the spawner: a bad value is one line, exit 2.

The table below names each numeric option and the values it must refuse; a completeness test
reads the options from the parsers themselves, so a numeric option added without a row here
fails.  ``--set`` keys with a number get the same treatment from the scenario's own list.
"""

import argparse
import contextlib
import io
import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core.codes import EXIT_USAGE
from mas_sync_ros.core.scenario import OVERRIDE_ALIASES
from mas_sync_ros.spawner import cli as spawn
from mas_sync_ros.tool import cli
from mas_sync_ros.tool.usage import finite_float
import pytest

REPO = Path(__file__).resolve().parents[2]

#: Values no numeric option takes.
NOT_A_NUMBER = ('x', '', '0x10', '1,5')
#: ... nor an integer option, nor a finite float one.
NOT_AN_INTEGER = ('1.5', 'nan', 'inf', '1e400', '1e3')
NOT_FINITE = ('nan', 'inf', '1e400', '-1e400')
HUGE = '18446744073709551616'  # 2**64: no int64, no float32

#: (command, option) -> values beyond its range (besides the generic ones above).
OUT_OF_RANGE = {
    ('simulate', '--seed'): ('-5', '-1', '2147483648', HUGE),
    ('simulate', '--allow-cost'): ('-5', '0'),
    ('simulate', '--horizon'): ('-5', '0', '1000001', HUGE),
    ('report', '--agent'): ('-5', '0', '4', HUGE),  # the run of `run_dir` has 3 agents
    ('report', '--frames'): ('-5', '0'),
    ('compare', '--tol'): ('-5', '-1e-300'),
    ('spawn', '--agents'): ('-5', '0', '10001', HUGE),
    ('spawn', '--seed'): ('-5', '2147483648', HUGE),
    ('spawn', '--duration'): ('-5', '0'),
    ('spawn', '--horizon'): ('-5', '0', '1000001', HUGE),
    ('spawn', '--real-time-factor'): ('-5', '0', '1e-4', '1001'),
    ('spawn', '--max-delay-ticks'): ('-5', '21', HUGE),
    ('spawn', '--domain-id'): ('-5', '0', '101', HUGE),
    ('spawn', '--peer-participants'): ('-5', '0', '401', HUGE),
    ('spawn', '--live'): ('-5', '0', '65536', HUGE),
    ('spawn', '--agents-per-process'): ('-5', '0'),
    ('spawn', '--allow-cost'): ('-5', '0'),
}


def numeric_options(parser: argparse.ArgumentParser) -> set:
    """Return the long options of ``parser`` whose type is a number."""
    return {action.option_strings[-1] for action in parser._actions
            if action.type in (int, float, finite_float)}


def subcommands(parser: argparse.ArgumentParser) -> dict:
    """Return the subcommand parsers of ``parser`` by name."""
    return next(a for a in parser._actions
                if isinstance(a, argparse._SubParsersAction)).choices


def _kind(command, option):
    parser = (spawn.build_parser() if command == 'spawn'
              else subcommands(cli.build_parser())[command])
    action = next(a for a in parser._actions if option in a.option_strings)
    return int if action.type is int else float


def _cases():
    for (command, option), values in OUT_OF_RANGE.items():
        kind = _kind(command, option)
        generic = NOT_A_NUMBER + (NOT_AN_INTEGER if kind is int else NOT_FINITE)
        for value in generic + values:
            yield pytest.param(command, option, value, id=f'{command}{option}={value}')


@pytest.fixture(scope='module')
def run_dir(tmp_path_factory):
    """Return a small simulated run (3 agents) for report and compare."""
    out = tmp_path_factory.mktemp('run') / 'r'
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(['simulate', 'counterexample_3', '--set', 'horizon=0.2', '--quiet',
                         '--out', str(out)]) == 0
    return out


def _call(main, argv):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def _argv(command, option, value, run_dir, tmp_path):
    # `--opt=value`: a value such as -5 or -inf is not taken for an option.
    given = f'{option}={value}'
    if command == 'spawn':
        argv = ['--scenario', 'clustered_manipulators', '--out', str(tmp_path / 'sp'), given]
        if option == '--real-time-factor':
            argv += ['--mode', 'realtime']
        if option == '--peer-participants':
            argv += ['--interface', '127.0.0.1', '--peers', '127.0.0.2']
        return argv
    if command == 'simulate':
        return ['simulate', 'counterexample_3', '--set', 'horizon=0.2', '--quiet',
                '--out', str(tmp_path / 'sim'), given]
    if command == 'report':
        return ['report', str(run_dir), '--animate', '--out', str(tmp_path / 'rep'), given]
    return ['compare', str(run_dir), str(run_dir), given]


@pytest.mark.unit
def test_the_table_names_every_numeric_option():
    found = {(name, option) for name, sub in subcommands(cli.build_parser()).items()
             for option in numeric_options(sub)}
    found |= {('spawn', option) for option in numeric_options(spawn.build_parser())}
    assert found == set(OUT_OF_RANGE)


@pytest.mark.unit
@pytest.mark.parametrize('command, option, value', list(_cases()))
def test_a_bad_numeric_argument_is_one_line_and_exit_2(command, option, value, run_dir,
                                                       tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    main = spawn.main if command == 'spawn' else cli.main
    code, err = _call(main, _argv(command, option, value, run_dir, tmp_path))
    lines = err.strip().splitlines()
    assert code == EXIT_USAGE, err
    assert len(lines) == 1 and 'error' in lines[0] and option in lines[0], err
    assert not started
    assert not (tmp_path / 'sim').exists() and not (tmp_path / 'rep').exists()


#: Numeric scenario keys ``--set`` takes.
NOT_NUMBERS = {'mode', 'protocol', 'gain', 'initially_broken'}
NUMERIC_SET_KEYS = sorted(set(OVERRIDE_ALIASES) - NOT_NUMBERS
                          | {'agents', 'simulation.rtol', 'simulation.atol', 'initial.spread'})
#: Values no numeric scenario key takes (YAML spellings).
BAD_SET_VALUES = ('x', '-5', '.nan', '.inf', '-.inf', '1e400', HUGE, '-' + HUGE)


@pytest.mark.unit
@pytest.mark.parametrize('key', NUMERIC_SET_KEYS)
@pytest.mark.parametrize('value', BAD_SET_VALUES)
def test_a_bad_number_given_with_set_is_one_line_and_exit_2(key, value, tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    for main, argv in (
            (cli.main, ['simulate', 'clustered_manipulators', '--quiet', '--out',
                        str(tmp_path / 'sim'), '--set', f'{key}={value}']),
            (spawn.main, ['--scenario', 'clustered_manipulators', '--out',
                          str(tmp_path / 'sp'), '--set', f'{key}={value}'])):
        code, err = _call(main, argv)
        lines = err.strip().splitlines()
        assert code == EXIT_USAGE, err
        assert len(lines) == 1 and 'error' in lines[0], err
    assert not started and not (tmp_path / 'sim').exists()


@pytest.mark.unit
@pytest.mark.parametrize('key, value', [('horizon', '1000001'), ('substeps', '1001')])
def test_set_refuses_a_run_too_long_to_do(key, value, tmp_path):
    code, err = _call(cli.main, ['simulate', 'counterexample_3', '--quiet', '--out',
                                 str(tmp_path / 'sim'), '--set', f'{key}={value}'])
    assert code == EXIT_USAGE and 'and <= ' in err and len(err.strip().splitlines()) == 1


@pytest.mark.unit
def test_report_keeps_its_default_agent_for_a_small_run(run_dir, tmp_path):
    code, err = _call(cli.main, ['report', str(run_dir), '--out', str(tmp_path / 'rep')])
    assert code == 0, err
    assert (tmp_path / 'rep' / 'agent_1.png').exists()


@pytest.mark.unit
@pytest.mark.parametrize('argv', [
    ['-m', 'mas_sync_ros.tool', 'simulate', 'counterexample_3', '--seed', 'x', '--out', 'o'],
    ['-m', 'mas_sync_ros.spawner', '--agents', '1.5'],
])
def test_a_parse_error_of_the_real_commands_is_one_line(argv, tmp_path):
    proc = subprocess.run([sys.executable] + argv, capture_output=True, text=True,
                          cwd=tmp_path, timeout=120,
                          env={**os.environ, 'PYTHONPATH': str(REPO)})
    assert proc.returncode == EXIT_USAGE
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in proc.stderr, proc.stderr
    assert 'invalid' in lines[0] and '--help' in lines[0]
