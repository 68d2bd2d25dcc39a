"""
Every bad input is one line and exit 2, and a degenerate run still ends with its summary.

The corpus of issue 33: each case was a traceback, a hang or a silent acceptance at fb246e6.
``refused`` runs ``mas-sync`` in-process and checks the promise of the README: exit 2, one
line on stderr naming what is wrong, no traceback.
"""

import json
from pathlib import Path
import shutil

from mas_sync_ros.core.codes import EXIT_USAGE
from mas_sync_ros.core.cost import check_cost, estimate
from mas_sync_ros.core.links import ExponentialLinks
from mas_sync_ros.core.scenario import load_scenario, PACKAGED_DIR
from mas_sync_ros.tool import cli
import pytest
import yaml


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


# --- item 5: readers of a run directory ----------------------------------------------------

@pytest.fixture(scope='module')
def good_run(tmp_path_factory):
    """Simulate a small run directory (counterexample_3, 1 s) to damage copies of."""
    out = tmp_path_factory.mktemp('good') / 'run'
    assert cli.main(['simulate', 'counterexample_3', '--set', 'horizon=1', '--quiet',
                     '--out', str(out)]) == 0
    return out


def damaged(good_run, tmp_path, name, text):
    """Copy ``good_run`` and put ``text`` into its file ``name`` (None: remove it)."""
    run_dir = tmp_path / 'damaged'
    shutil.copytree(good_run, run_dir)
    if text is None:
        (run_dir / name).unlink()
    else:
        (run_dir / name).write_text(text)
    return run_dir


HEADER = ('t,agent,x1,x2,x3,x4,e1,e2,e3,e4,error_norm,relative_error,gain,reachable,'
          'reachable_true\n')
ROW = '0.0,{agent},1,1,1,1,0.5,0.5,0.5,0.5,1,1,2,1,1\n'
LEADER = '0.0,0,1,1,1,1,0,0,0,0,0,0,,1,1\n'
DAMAGED_RUNS = {
    'empty trace': ('trace.csv', '', 'trace.csv: empty'),
    'header-only trace': ('trace.csv', HEADER, 'no agent row'),
    'leader-only trace': ('trace.csv', HEADER + LEADER, 'no agent row'),
    'agent id nan': ('trace.csv', HEADER + LEADER + ROW.format(agent='nan'),
                     'agent id nan is not one of 0..3'),
    'agent id -5': ('trace.csv', HEADER + LEADER + ROW.format(agent=-5),
                    'agent id -5 is not one of 0..3'),
    'agent id 3e8': ('trace.csv', HEADER + LEADER + ROW.format(agent='3e8'),
                     'agent id 3e+08 is not one of 0..3'),
    'agent id 2.5': ('trace.csv', HEADER + LEADER + ROW.format(agent=2.5), 'agent id 2.5'),
    'a cell that is text': ('trace.csv', HEADER + LEADER + ROW.format(agent='x'),
                            'line 3: a cell is not a number'),
    'a short row': ('trace.csv', HEADER + LEADER + '0.0,1,2\n', 'line 3: 3 cells'),
    'other columns': ('trace.csv', 'a,b,c\n1,2,3\n', 'its columns are not a trace'),
    'time inf': ('trace.csv', HEADER + LEADER + ROW.format(agent=1).replace('0.0', 'inf', 1),
                 'time is not a finite number'),
    'summary a list': ('summary.json', '[1, 2]', 'summary.json: must be a JSON object'),
    'summary not JSON': ('summary.json', '{"n_agents": ', 'summary.json: not valid JSON'),
    'summary n_agents text': ('summary.json', '{"n_agents": "3"}', 'n_agents: must be int'),
    'summary n_agents 0': ('summary.json', '{"n_agents": 0}', 'n_agents: 0 is not one of'),
    'summary labels a string': ('summary.json', '{"state_labels": "ab"}',
                                'state_labels: must be list'),
}


@pytest.mark.unit
@pytest.mark.parametrize('case', sorted(DAMAGED_RUNS))
@pytest.mark.parametrize('command', ['report', 'compare'])
def test_report_and_compare_refuse_a_damaged_run_naming_the_file(
        case, command, good_run, tmp_path, capsys):
    name, text, words = DAMAGED_RUNS[case]
    run_dir = damaged(good_run, tmp_path, name, text)
    argv = ([command, run_dir, '--out', tmp_path / 'figures'] if command == 'report'
            else [command, good_run, run_dir])
    line = refused(argv, capsys, words)
    assert str(run_dir / name) in line


@pytest.mark.unit
def test_an_agent_id_beyond_the_runs_count_allocates_nothing(good_run, tmp_path, capsys):
    # 3e8 was 8.94 GiB of arrays; without a summary the bound is the scenario's MAX_AGENTS.
    run_dir = damaged(good_run, tmp_path, 'summary.json', None)
    (run_dir / 'trace.csv').write_text(HEADER + LEADER + ROW.format(agent='3e8'))
    refused(['report', run_dir], capsys, 'agent id 3e+08 is not one of 0..10000')


@pytest.mark.unit
@pytest.mark.parametrize('text, words', [
    ('[]', 'a schedule needs an "events" list'),
    ('{"arcs": 3, "events": []}', 'links.arcs: must be a list'),
    ('{"arcs": [[0, 1]], "events": [[0.5, 0, 1, "no"]]}', 'links.events[0]: must be'),
    ('{"arcs": [[0, 1]], "events": [], "known_until": null}', 'links.known_until'),
])
def test_animate_refuses_a_damaged_links_json_naming_it(text, words, good_run, tmp_path,
                                                        capsys):
    run_dir = damaged(good_run, tmp_path, 'links.json', text)
    line = refused(['report', run_dir, '--animate', '--frames', 2], capsys, words)
    assert str(run_dir / 'links.json') in line


@pytest.mark.unit
def test_the_spawners_judge_names_a_damaged_summary(good_run, tmp_path):
    from mas_sync_ros.spawner import verdict
    run_dir = damaged(good_run, tmp_path, 'summary.json', '[1]')
    reasons = verdict.summary_reasons(run_dir)
    assert len(reasons) == 1 and 'summary.json: must be a JSON object' in reasons[0]
    assert verdict.run_verdict(run_dir).status != 0


@pytest.mark.unit
def test_bag_recover_refuses_what_holds_nothing_to_recover(tmp_path, capsys):
    pytest.importorskip('mcap')
    pytest.importorskip('rosbags')
    (tmp_path / 'dir_bag' / 'x.mcap').mkdir(parents=True)
    refused(['bag-recover', tmp_path / 'dir_bag'], capsys, 'no .mcap file')
    garbage = tmp_path / 'garbage_bag'
    garbage.mkdir()
    (garbage / 'x.mcap').write_bytes(b'\x89MCAP0\r\n' + bytes(range(256)) * 4)
    refused(['bag-recover', garbage], capsys, 'nothing could be recovered')
    assert not (tmp_path / 'garbage_bag_recovered').exists()
    refused(['bag-recover', tmp_path / 'no_such_bag'], capsys, 'not a bag directory')


# --- the scenario loader: each a traceback or a silent acceptance at fb246e6 ----------------

def scenario_file(tmp_path, change, base='counterexample_3'):
    """Write the packaged ``base`` with ``change`` (dotted key -> value, None: remove)."""
    data = yaml.safe_load((PACKAGED_DIR / f'{base}.yaml').read_text())
    for key, value in change.items():
        node = data
        *parents, last = key.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(last, None)
        else:
            node[last] = value
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


USER = {'plant': {'name': 'user', 'A': [[0.0, 1.0], [0.0, 0.0]], 'B': [[0.0], [1.0]],
                  'f': ['0', '-0.5 * sin(x[0])']},
        'initial.leader': [0.5, 0.0]}
MOTOR = {'plant': {'name': 'motor'}, 'initial.leader': [0.5, 0.0, 0.0]}
LOADER_CASES = {
    'plant name a list': ({'plant': {'name': [1, 2]}}, 'plant.name: must be one of'),
    'user plant name a list': ({**USER, 'plant': {**USER['plant'], 'name': [1]}},
                               'plant.name: must be a string'),
    'motor M text': ({**MOTOR, 'plant': {'name': 'motor', 'params': {'M': 'abc'}}},
                     "plant.params.M: must be a finite number > 0, got 'abc'"),
    'motor M inf': ({**MOTOR, 'plant': {'name': 'motor', 'params': {'M': float('inf')}}},
                    'plant.params.M: must be a finite number > 0, got inf'),
    'motor eta1 1e300': ({**MOTOR, 'plant': {'name': 'motor', 'params': {'eta1': 1e300}}},
                         'plant.params.eta1: 1e+300 is out of range'),
    'B without columns': ({**USER, 'plant': {**USER['plant'], 'B': [[], []]}},
                          'plant.B: must be a matrix'),
    'state labels an integer': ({**USER, 'plant': {**USER['plant'], 'state_labels': 3}},
                                'plant.state_labels: must be a list of strings'),
    'state labels a 2-character string': (
        {**USER, 'plant': {**USER['plant'], 'state_labels': 'ab'}},
        'plant.state_labels: must be a list of strings'),
    'lipschitz negative': ({**USER, 'plant': {**USER['plant'], 'lipschitz': -1.0}},
                           'plant.lipschitz: must be a finite number >= 0, got -1.0'),
    'lipschitz nan': ({**USER, 'plant': {**USER['plant'], 'lipschitz': float('nan')}},
                      'plant.lipschitz: must be a finite number >= 0, got nan'),
    'leader state text': ({'initial.leader': 'abc'}, 'initial.leader: must be a list'),
    'leader state ragged': ({'initial.leader': [0.5, [0.5], 0, 0]},
                            'initial.leader: must be a list of finite numbers'),
    'leader state 1e308': ({'initial.leader': [1e308, 0, 0, 0]},
                           'initial.leader: must be a list of finite numbers'),
    'cyclic graphs an integer': ({'links.graphs': 3}, 'links.graphs: must be a list of graphs'),
    'cyclic graph an integer': ({'links.graphs': [3]}, 'links.graphs: must be a list of graphs'),
    'cyclic ids floats': ({'links.graphs': [[[0, 1.0], [2, 1]], [[0, 2], [3, 2]]]},
                          'links.graphs: must be a list of graphs'),
    'cyclic ids strings': ({'links.graphs': [[['0', 1], [2, 1]]]},
                           'links.graphs: must be a list of graphs'),
    'cyclic graphs without an arc': ({'links.graphs': [[], []], 'arcs': [[0, 1], [1, 2],
                                                                         [2, 3]]},
                                     'links.graphs: no graph has an arc'),
    'scripted events an integer': ({'links': {'model': 'scripted', 'events': 5},
                                    'arcs': [[0, 1], [1, 2], [2, 3]]},
                                   'links.events: must be a list of [time, src, dst, up]'),
    'scripted event flag "no"': ({'links': {'model': 'scripted',
                                            'events': [[0.5, 0, 1, 'no']]},
                                  'arcs': [[0, 1], [1, 2], [2, 3]]},
                                 'links.events: must be a list of [time, src, dst, up]'),
    'known_until null': ({'links': {'model': 'scripted', 'events': [], 'known_until': None},
                          'arcs': [[0, 1], [1, 2], [2, 3]]},
                         'links.known_until: must be a number (or .inf) >= 0, got None'),
    'known_until nan': ({'links': {'model': 'scripted', 'events': [],
                                   'known_until': float('nan')},
                         'arcs': [[0, 1], [1, 2], [2, 3]]},
                        'links.known_until: must be a number (or .inf) >= 0, got nan'),
    'require_no_spanning_tree "false"': (
        {'links': {'model': 'exponential', 'failure_rate': 1.0, 'repair_rate': 1.0,
                   'require_no_spanning_tree': 'false'}, 'arcs': [[0, 1], [1, 2], [2, 3]]},
        "links.require_no_spanning_tree: must be true or false, got 'false'"),
    'k_star 1e-200': ({'control.k_star': 1e-200}, 'control.k_star: must be a finite number >= '),
    'observer C nan': ({'observer': {'C': [[float('nan'), 0, 0, 0]]}},
                       'observer.C: must be a matrix'),
    'rtol tiny': ({'simulation.rtol': 1e-300, 'simulation.mode': 'continuous'},
                  'simulation.rtol: must be a finite number >= 1e-12'),
    'record period beyond the horizon': ({'simulation.record_period': 2.0,
                                          'simulation.horizon': 1.0},
                                         'simulation.record_period: 2 s is longer than the '
                                         'horizon'),
    'f writes through a ufunc out argument': (
        {**USER, 'plant': {**USER['plant'], 'f': ['sin(x[0], x[1])', '0']}},
        'plant.f[0]: sin takes 1 argument, 2 given'),
    'f returns a scalar': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:scalar'}},
                           'plant.f: user_f:scalar: returns shape ()'),
    'f returns None': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:nothing'}},
                       'plant.f: user_f:nothing: returns shape ()'),
    'f writes into x': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:writes'}},
                        'plant.f: user_f:writes: writes into its argument x'),
    'f not finite': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:not_finite'}},
                     'plant.f: user_f:not_finite: returns a value that is not finite'),
    'f raises': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:fails'}},
                 'plant.f: user_f:fails: failed on a probe state of shape (1, 2): '
                 'RuntimeError: the user code failed'),
    'f returns text': ({**USER, 'plant': {**USER['plant'], 'f': 'user_f:strings'}},
                       'plant.f: user_f:strings: returns <U1 values'),
}


@pytest.mark.unit
@pytest.mark.parametrize('case', sorted(LOADER_CASES))
def test_a_bad_scenario_is_one_line_naming_the_key(case, tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / 'support'))
    change, words = LOADER_CASES[case]
    path = scenario_file(tmp_path, change)
    refused(['simulate', path, '--quiet', '--out', tmp_path / 'run'], capsys, words)
    assert not (tmp_path / 'run' / 'trace.csv').exists()


@pytest.mark.unit
def test_a_good_user_function_passes_the_probe(tmp_path, capsys, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / 'support'))
    path = scenario_file(tmp_path, {**USER, 'plant': {**USER['plant'], 'f': 'user_f:zeros'},
                                    'simulation.horizon': 0.2})
    status, _out, err = run(['simulate', path, '--quiet', '--out', tmp_path / 'run'], capsys)
    assert status == 0, err


@pytest.mark.unit
def test_a_duplicate_yaml_key_is_refused(tmp_path, capsys):
    path = tmp_path / 'dup.yaml'
    path.write_text((PACKAGED_DIR / 'counterexample_3.yaml').read_text() + 'agents: 4\n')
    refused(['simulate', path, '--quiet', '--out', tmp_path / 'run'], capsys,
            "key 'agents' is given twice (line")


@pytest.mark.unit
def test_numbers_spelled_1e_minus_12_are_numbers(tmp_path, capsys):
    status, _out, err = run(['simulate', 'counterexample_3', '--quiet', '--set', 'horizon=1',
                             '--set', 'mode=continuous', '--set', 'simulation.rtol=1e-10',
                             '--out', tmp_path / 'run'], capsys)
    assert status == 0, err
    path = scenario_file(tmp_path, {'simulation.horizon': 1})
    path.write_text(path.read_text().replace('record_period: 0.05', 'record_period: 5e-2'))
    assert load_scenario(str(path)).simulation.record_period == 0.05


# --- item 3: cost guards --------------------------------------------------------------------

@pytest.mark.unit
@pytest.mark.parametrize('sets, words', [
    (['control_period=1e-6', 'horizon=1e6'], 'cost: the run needs 1e+12 ticks (limit 1e+07)'),
    (['horizon=1e6'], 'cost: the run needs 1e+08 ticks (limit 1e+07)'),
    (['dwell=1e-12'], 'link events (limit 1e+07)'),
    (['failure_rate=1e15', 'repair_rate=1e15'], 'link events (limit 1e+07)'),
])
def test_a_run_too_large_is_refused_with_its_estimate(sets, words, tmp_path, capsys):
    name = 'paper_manipulators_30' if 'repair_rate=1e15' in sets else 'counterexample_3'
    argv = ['simulate', name, '--out', tmp_path / 'run']
    for item in sets:
        argv += ['--set', item]
    line = refused(argv, capsys, words, 'allows it', 'ticks', 'link events', 'records', 'GiB')
    assert not (tmp_path / 'run').exists()
    factor = float(line.rsplit('--allow-cost ', 1)[1].split()[0])
    assert factor > 1.0


@pytest.mark.unit
def test_allow_cost_raises_the_limits_and_a_long_run_is_announced(
        tmp_path, capsys, monkeypatch):
    # 2e7 ticks: refused by default, allowed with the factor the error gives.
    sc = load_scenario('counterexample_3', ['horizon=2e5'])
    with pytest.raises(Exception, match='--allow-cost 2 allows it'):
        check_cost(sc)
    assert check_cost(sc, allow=2.0).ticks == pytest.approx(2e7)
    refused(['simulate', 'counterexample_3', '--set', 'horizon=2e5', '--allow-cost', '0',
             '--out', tmp_path / 'r'], capsys, '--allow-cost: 0: give a factor > 0')
    (tmp_path / 'a_file').write_text('')
    status, _out, err = run(['simulate', 'counterexample_3', '--set', 'horizon=3000',
                             '--out', tmp_path / 'a_file'], capsys)
    assert status == EXIT_USAGE and len(err) == 1, err  # a refusal is one line
    # A run that goes is announced with its estimate before it starts (not run here).

    def not_run(*args, **kwargs):
        raise cli.ScenarioError('not run')
    monkeypatch.setattr(cli, 'simulate', not_run)
    status, _out, err = run(['simulate', 'counterexample_3', '--set', 'horizon=3000',
                             '--out', tmp_path / 'r'], capsys)
    assert status == EXIT_USAGE and err[-1] == 'mas-sync: error: not run', err
    assert any(line.startswith('  estimate: 3e+05 ticks') for line in err), err


@pytest.mark.unit
@pytest.mark.parametrize('name, sets', [
    ('counterexample_3', []), ('paper_manipulators_30', []), ('paper_motors_4', []),
    ('paper_manipulators_30', ['mode=continuous', 'horizon=5']),
])
def test_the_estimate_counts_what_the_run_does(name, sets):
    sc = load_scenario(name, sets)
    cost = estimate(sc)
    schedule = sc.link_schedule(1)
    events = len(schedule.times)
    if isinstance(sc.links, ExponentialLinks):  # expected events: within 4 sigma or so
        assert abs(cost.link_events - events) < 4 * cost.link_events ** 0.5 + 10
    else:
        assert cost.link_events == pytest.approx(events, rel=0.05, abs=3)
    sim = sc.simulation
    ticks = round(sim.horizon / sim.control_period) if sim.mode == 'sampled' else 0
    assert cost.ticks == pytest.approx(ticks)
    assert cost.records == round(sim.horizon / sim.record_period) + 1


@pytest.mark.unit
def test_spawn_refuses_a_run_too_large_before_starting(tmp_path, monkeypatch, capsys):
    from mas_sync_ros.spawner import cli as spawn
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    code = spawn.main(['--scenario', 'counterexample_3', '--out', str(tmp_path / 'run'),
                       '--set', 'dwell=1e-12'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_USAGE and not started and not (tmp_path / 'run').exists()
    assert len(err) == 1 and err[0].startswith('spawn: error: cost: the run needs'), err


@pytest.mark.unit
def test_a_stiff_continuous_run_stops_at_the_step_limit(tmp_path, capsys):
    # The continuous solver's steps are not known in advance: they count against the tick
    # limit as they are taken (kappa 1e5 needed ~1e5 steps per simulated second).
    refused(['simulate', 'counterexample_3', '--set', 'mode=continuous', '--set', 'gain=fixed',
             '--set', 'kappa=1e5', '--set', 'horizon=1', '--allow-cost', '1e-4', '--quiet',
             '--out', tmp_path / 'run'], capsys,
            'cost: the continuous solver took more than 1e+03 steps by t = ')
    assert not (tmp_path / 'run' / 'trace.csv').exists()


@pytest.mark.unit
def test_the_status_line_skips_a_damaged_summary(good_run, tmp_path):
    from mas_sync_ros.spawner.statusline import RunStatus
    run_dir = damaged(good_run, tmp_path, 'summary.json', '[1, 2]')
    status = RunStatus(run_dir)
    status._started_epoch = 0.0  # the copy's summary is older than this process
    assert isinstance(status.poll(), str) and status.summary is None
    (run_dir / 'summary.json').write_text(json.dumps({'simulated_s': 'soon'}))
    assert isinstance(status.poll(), str) and status.summary is None
