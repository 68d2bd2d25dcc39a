"""
A fuzzer of ``mas-sync``'s input: bad scenarios, ``--set`` values, schedules, damaged runs.

Each property builds a hostile input with Hypothesis, runs the command line in-process and
asserts the README's promise: exit 0 with a summary (the input was good after all) or exit 2
with one line on stderr, no exception escaping ``main`` (a traceback), in bounded time and
memory.  The runs are seeded (``derandomize``) and small: ``FUZZ_EXAMPLES`` examples per
property (default :data:`CI_EXAMPLES`, a few seconds each); ``scripts/fuzz.sh`` runs a
larger budget.  ``--allow-cost`` keeps every accepted run to about a thousand ticks.
"""

import json
import math
import os
from pathlib import Path
import resource
import shutil
import tempfile
import time

from hypothesis import event, given, HealthCheck, settings, strategies as st
from mas_sync_ros.core import schema
from mas_sync_ros.core.codes import EXIT_USAGE
from mas_sync_ros.core.scenario import OVERRIDE_ALIASES
from mas_sync_ros.tool import cli
import pytest
import yaml

pytestmark = pytest.mark.unit

#: Examples per property in CI (the suite's budget: a few tens of seconds in all).
CI_EXAMPLES = 25
EXAMPLES = int(os.environ.get('FUZZ_EXAMPLES', CI_EXAMPLES))
FUZZ = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
#: The cost guard's limits for the fuzzed runs: 1e4 ticks and link events, 4 MiB.
ALLOW_COST = '1e-3'
#: Longest any one fuzzed command may take, [s].
MAX_SECONDS = 20.0
#: Largest resident size the test process may reach, [bytes].
MAX_RSS_BYTES = 2 << 30

#: Values a hostile user writes where a scenario expects something else.
ODD = st.sampled_from([
    None, True, False, 0, -1, 1, 2, 3, 7, 0.5, -0.5, 1e-300, 1e-12, 1e15, 1e16, 1e300, 3e8,
    2**63, float('nan'), float('inf'), float('-inf'), '', 'abc', 'false', 'no', '1e-12',
    'numpy:zeros', 'os:system', 'x[0]', [], {}, [[]], [[], []], [1, 'a'], [0.5, [0.5]],
    [[0, 1]], [[0, 1.0]], [['0', 1]], [[0, 1], [1, 2], [2, 3]], [[1e308, 0], [0, 1]],
    {'a': 1}, [0.5, 0.5, 0, 0], [[1, 0, 0, 0]], ['0', '0'], ['sin(x[0], x[1])', '0'],
    [[0.5, 0, 1, 'no']], [[0.5, 0, 1, True]], 'manipulator', 'motor', 'cyclic', 'scripted',
    'exponential', 'auto', 'none', 'fixed', 'plain', 'continuous'])
VALUES = st.one_of(
    ODD, st.integers(min_value=-2**70, max_value=2**70), st.floats(),
    st.text(max_size=6), st.lists(st.integers(min_value=-2, max_value=5), max_size=4),
    st.lists(st.lists(st.integers(min_value=-1, max_value=4), max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(['M', 'name', 'x', 'C', 'model']), ODD, max_size=2))
#: Every key path of the schema, and a few it does not have.
PATHS = st.sampled_from(sorted({k.path for k in schema.KEYS} | {
    'plant.motor', 'links.colour', 'simulation.x', 'control', 'initial', 'nonsense'}))

#: Small runs to mutate: cyclic, exponential, scripted links; built-in and user plants.
BASES = {
    'cyclic': {'name': 'fuzz', 'plant': 'manipulator', 'agents': 3,
               'links': {'model': 'cyclic', 'dwell': 0.1,
                         'graphs': [[[0, 1], [2, 1]], [[0, 2], [3, 2]], [[0, 3], [1, 3]]]},
               'simulation': {'horizon': 0.2, 'record_period': 0.05, 'substeps': 1},
               'initial': {'leader': [0.5, 0.5, 0.0, 0.0]}},
    'exponential': {'plant': {'name': 'motor', 'params': {'M': 0.02}}, 'agents': 3,
                    'pins': [1], 'arcs': [[1, 2], [2, 3], [3, 1]],
                    'links': {'model': 'exponential', 'failure_rate': 1.0, 'repair_rate': 1.5,
                              'initially_broken': 1},
                    'control': {'kappa': 0.02, 'gamma0': 0.005, 'gain': 'fixed'},
                    'simulation': {'horizon': 0.2, 'mode': 'sampled'}},
    'scripted': {'plant': {'name': 'pend', 'A': [[0, 1], [0, 0.2]], 'B': [[0], [1]],
                           'f': ['0', '-0.5 * sin(x[0])'], 'lipschitz': 0.5},
                 'agents': 2, 'pins': [1], 'arcs': [[1, 2]],
                 'links': {'model': 'scripted', 'events': [[0.1, 0, 1, False]]},
                 'simulation': {'horizon': 0.2}, 'faults': {'loss': 0.1},
                 'observer': {'C': [[1, 0]]}},
}


def _set(data, path, value):
    node = data
    *parents, last = path.split('.')
    for part in parents:
        if not isinstance(node.get(part), dict):
            node[part] = {}
        node = node[part]
    node[last] = value


def _scratch():
    return Path(tempfile.mkdtemp(prefix='mas_fuzz_'))


def run_cli(argv, capsys, allowed=(0, EXIT_USAGE)):
    """Run ``mas-sync ARGV`` in-process; assert the promise; return (status, stderr lines)."""
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    started = time.monotonic()
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as exc:  # argparse's own one-line errors
        status = exc.code
    elapsed = time.monotonic() - started
    _out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert elapsed < MAX_SECONDS, (argv, elapsed)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 < max(
        MAX_RSS_BYTES, rss_before), argv
    assert status in allowed, (status, lines)
    if status == EXIT_USAGE:
        errors = [line for line in lines if 'error' in line]
        assert len(errors) == 1 and errors[0] == lines[-1], lines
    assert 'Traceback' not in err
    # What the statistics (--hypothesis-show-statistics) count: runs, and refusals by key.
    event(f'exit {status}' + (f' {lines[-1].split(": ")[2].split(":")[0]}'
                              if status == EXIT_USAGE and lines[-1].count(': ') > 1 else ''))
    return status, lines


def simulate(path_or_name, capsys, *extra):
    out = _scratch()
    try:
        status, lines = run_cli(['simulate', path_or_name, '--quiet', '--allow-cost',
                                 ALLOW_COST, *extra, '--out', out / 'run'], capsys)
        if status == 0:  # a clean run: its summary is there and says what happened
            summary = json.loads((out / 'run' / 'summary.json').read_text())
            assert summary['records'] >= 1 and isinstance(summary['diverged'], bool)
        return status, lines
    finally:
        shutil.rmtree(out, ignore_errors=True)


@FUZZ
@given(base=st.sampled_from(sorted(BASES)),
       changes=st.lists(st.tuples(PATHS, VALUES), min_size=1, max_size=3))
def test_a_fuzzed_scenario_file_runs_or_is_one_line(base, changes, capsys):
    data = json.loads(json.dumps(BASES[base]))
    for path, value in changes:
        _set(data, path, value)
    folder = _scratch()
    try:
        scenario = folder / 'fuzz.yaml'
        scenario.write_text(yaml.safe_dump(data, allow_unicode=True))
        simulate(scenario, capsys)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def typed_value(key):
    """Return a strategy of values of ``key``'s type, in its range or anywhere."""
    if key.kind == 'number':
        return st.one_of(st.floats(-1e3, 1e3), st.sampled_from(
            [0.0, 1e-9, 1e-6, 1e-3, 0.01, 0.3, 1.0, 50.0, 1e6, 1e15, -1e-9]))
    if key.kind == 'integer':
        return st.integers(-2, 40) | st.sampled_from([100, 10_000, 10_001])
    if key.kind == 'choice':
        return st.sampled_from(key.choices)
    if key.kind == 'cap':
        return st.sampled_from(['auto', 'none', 1e-6, 0.01, 1.0, 1e6])
    return st.booleans()


TYPED = [k for k in schema.KEYS if k.kind in ('number', 'integer', 'choice', 'cap', 'flag')]


@FUZZ
@given(base=st.sampled_from(sorted(BASES)), changes=st.lists(
    st.sampled_from(TYPED).flatmap(lambda k: st.tuples(st.just(k.path), typed_value(k))),
    min_size=1, max_size=4))
def test_a_scenario_with_values_of_the_right_type_runs_or_is_one_line(base, changes, capsys):
    test_a_fuzzed_scenario_file_runs_or_is_one_line.hypothesis.inner_test(
        base=base, changes=changes, capsys=capsys)


SET_VALUES = st.one_of(
    st.sampled_from(['', 'abc', 'nan', '.nan', 'inf', '-.inf', '1e-12', '1e300', '-1', '0',
                     '1e15', '2.5', 'true', '"false"', '[1, 2]', '{a: 1}', '[[0, 1]]', 'null',
                     '&a [*a]', '!!python/object:os.system', '{', '0x10', '1_000', '1e400']),
    st.integers(min_value=-10**20, max_value=10**20).map(str),
    st.floats().map(repr), st.text(max_size=8))


@FUZZ
@given(sets=st.lists(st.tuples(st.sampled_from(sorted(set(OVERRIDE_ALIASES) | {
    k.path for k in schema.KEYS} | {'nonsense', 'links', 'plant.name'})), SET_VALUES),
    min_size=1, max_size=3))
def test_fuzzed_set_values_run_or_are_one_line(sets, capsys):
    argv = ['--set', 'horizon=0.2']
    for key, value in sets:
        argv += ['--set', f'{key}={value}']
    simulate('counterexample_3', capsys, *argv)


@FUZZ
@given(sets=st.lists(st.tuples(st.sampled_from(sorted(set(OVERRIDE_ALIASES) | {
    k.path for k in schema.KEYS} | {'nonsense', 'plant.name'})), SET_VALUES),
    min_size=1, max_size=3))
def test_fuzzed_set_values_to_the_spawner_start_or_are_one_line(sets, capsys, monkeypatch):
    from mas_sync_ros.spawner import cli as spawn
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    folder = _scratch()
    try:
        argv = ['--scenario', 'counterexample_3', '--out', str(folder / 'run'), '--horizon',
                '0.5', '--allow-cost', ALLOW_COST]
        for key, value in sets:
            argv += ['--set', f'{key}={value}']
        try:
            status = spawn.main(argv)
        except SystemExit as exc:
            status = exc.code
        lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
        assert status in (0, EXIT_USAGE), (status, lines)
        if status == EXIT_USAGE:
            assert not started and len(lines) == 1 and 'error' in lines[0], lines
        else:
            assert len(started) == 1
        event(f'spawn exit {status}')
    finally:
        shutil.rmtree(folder, ignore_errors=True)


EVENT = st.one_of(st.lists(st.one_of(VALUES, st.floats(0, 1)), min_size=4, max_size=4),
                  VALUES)


@FUZZ
@given(content=st.one_of(
    st.fixed_dictionaries({'events': st.lists(EVENT, max_size=4)},
                          optional={'arcs': VALUES, 'initial_up': VALUES,
                                    'known_until': VALUES}),
    VALUES, st.text(max_size=20)))
def test_a_fuzzed_schedule_replays_or_is_one_line(content, capsys):
    folder = _scratch()
    try:
        schedule = folder / 'links.json'
        schedule.write_text(content if isinstance(content, str) else
                            json.dumps(content, allow_nan=True))
        simulate('counterexample_3', capsys, '--set', 'horizon=0.2', '--schedule', schedule)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope='module')
def good_run(tmp_path_factory):
    """Simulate a small run (counterexample_3, 0.5 s) to damage copies of."""
    out = tmp_path_factory.mktemp('fuzz_good') / 'run'
    assert cli.main(['simulate', 'counterexample_3', '--set', 'horizon=0.5', '--quiet',
                     '--out', str(out)]) == 0
    return out


DAMAGE = {
    'name': st.sampled_from(['trace.csv', 'summary.json', 'links.json']),
    'cut': st.floats(0.0, 1.0), 'junk': st.binary(max_size=40),
    'rows': st.lists(st.lists(st.one_of(
        st.sampled_from(['', 'nan', 'inf', '-5', '3e8', '2.5', 'x', '1']),
        st.floats().map(repr)), min_size=1, max_size=16), max_size=3)}


def damage(good_run, folder, name, cut, junk, rows):
    """Copy ``good_run`` into ``folder``: ``name`` cut at ``cut``, ``junk`` and ``rows`` added."""
    run_dir = folder / 'run'
    shutil.copytree(good_run, run_dir)
    data = (run_dir / name).read_bytes()
    data = data[:math.floor(len(data) * cut)] + junk
    if name == 'trace.csv':
        data += ''.join(','.join(r) + '\n' for r in rows).encode()
    (run_dir / name).write_bytes(data)
    return run_dir


@settings(FUZZ, max_examples=2 * EXAMPLES)
@given(**DAMAGE)
def test_compare_of_a_damaged_run_is_a_result_or_one_line(name, cut, junk, rows, good_run,
                                                          capsys):
    folder = _scratch()
    try:
        run_dir = damage(good_run, folder, name, cut, junk, rows)
        # 1: the runs differ, 3: one misses records; 2: refused in one line.
        run_cli(['compare', good_run, run_dir], capsys, allowed=(0, 1, EXIT_USAGE, 3))
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@settings(FUZZ, max_examples=max(2, EXAMPLES // 10))  # report draws PNGs: ~1 s each
@given(**DAMAGE)
def test_report_of_a_damaged_run_is_figures_or_one_line(name, cut, junk, rows, good_run,
                                                        capsys):
    folder = _scratch()
    try:
        run_dir = damage(good_run, folder, name, cut, junk, rows)
        run_cli(['report', run_dir, '--out', folder / 'figures'], capsys)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_the_real_command_line_refuses_in_one_line_without_a_traceback(good_run, tmp_path):
    # A few cases through a real process: its exit status and its whole stderr.
    import subprocess
    import sys
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({**BASES['cyclic'], 'plant': {'name': [1, 2]}}))
    damaged = tmp_path / 'damaged'
    shutil.copytree(good_run, damaged)
    (damaged / 'trace.csv').write_text('t,agent\n')
    for argv in (['simulate', str(bad), '--out', str(tmp_path / 'a')],
                 ['simulate', 'counterexample_3', '--set', 'k_star=1e-200', '--out',
                  str(tmp_path / 'b')],
                 ['report', str(damaged)]):
        proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', *argv],
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == EXIT_USAGE, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert proc.stderr.startswith('mas-sync: error: ') and 'Traceback' not in proc.stderr
