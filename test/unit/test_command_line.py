"""A command line that helps: suggestions, the same option names, help on every option."""

import argparse
import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core.scenario import load_scenario, scenario_from_dict
from mas_sync_ros.spawner import cli as spawn
from mas_sync_ros.tool import cli
import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize('given, near', [('gian', 'gain'), ('horizn', 'horizon'),
                                         ('links.failure_rat', 'links.failure_rate'),
                                         ('control.kapa', 'control.kappa')])
def test_a_misspelt_set_key_is_one_line_with_the_nearest_shorthand_or_key(
        given, near, tmp_path, capsys):
    assert cli.main(['simulate', 'counterexample_3', '--set', f'{given}=1', '--out',
                     str(tmp_path / 'x'), '--quiet']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f'mas-sync: error: --set {given}: no such scenario key; did you mean '
                   f'{near}? (the keys: docs/scenarios.md)']
    assert spawn.main(['--scenario', 'counterexample_3', '--set', f'{given}=1', '--out',
                       str(tmp_path / 'y')]) == 2
    assert f'did you mean {near}?' in capsys.readouterr().err


def test_a_set_key_nothing_is_near_lists_the_shorthands_and_known_keys_still_pass():
    with pytest.raises(ValueError, match='the shorthands are control_period, .*, protocol'):
        load_scenario('counterexample_3', ['zzzzzzz=1'])
    sc = load_scenario('counterexample_3', ['gain=fixed', 'links.dwell=2', 'horizon=3'])
    assert sc.control.gain == 'fixed' and sc.simulation.horizon == 3.0


def test_simulate_takes_the_spawners_horizon_and_protocol(tmp_path):
    assert cli.main(['simulate', 'counterexample_3', '--horizon', '0.5', '--protocol', 'plain',
                     '--out', str(tmp_path / 'a'), '--quiet']) == 0
    assert cli.main(['simulate', 'counterexample_3', '--set', 'horizon=0.5', '--set',
                     'protocol=plain', '--out', str(tmp_path / 'b'), '--quiet']) == 0
    assert (tmp_path / 'a' / 'trace.csv').read_bytes() == (tmp_path / 'b' / 'trace.csv'
                                                           ).read_bytes()


def _actions(parser, name):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, subparser in action.choices.items():
                yield from _actions(subparser, f'{name} {sub}')
        else:
            yield name, action


def test_every_option_and_argument_has_help_text():
    parsers = ((spawn.build_parser(), 'spawn'), (cli.build_parser(), 'mas-sync'))
    missing = [(name, a.option_strings or a.dest) for parser, prog in parsers
               for name, a in _actions(parser, prog) if not a.help]
    assert missing == []


def test_the_spawner_script_says_its_own_name():
    env = {**os.environ, 'VENV': str(Path(sys.executable).parents[1])}
    proc = subprocess.run(['bash', str(REPO / 'scripts' / 'spawn_agents.sh'), '--bogus'],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == (
        'spawn_agents.sh: error: unrecognized arguments: --bogus (see spawn_agents.sh --help)')


def test_design_says_what_a_condition_that_does_not_hold_means(capsys):
    assert cli.main(['design', 'paper_manipulators_30']) == 0
    out = capsys.readouterr().out
    assert 'does NOT hold' in out
    assert out.count('the theorem does not guarantee convergence for this scenario; a run '
                     'may still converge') == 1


@pytest.mark.parametrize('f, rho', [(['0', '0'], 0.0), (['1.5', '-2'], 0.0),
                                    (['0', 'x[0]'], None)])
def test_a_constant_f_is_lipschitz_with_constant_0(f, rho):
    sc = scenario_from_dict({
        'name': 'lin', 'plant': {'name': 'lin', 'A': [[0, 1], [-1, 0]], 'B': [[0], [1]],
                                 'f': f},
        'agents': 2, 'pins': [1], 'arcs': [[1, 2]],
        'links': {'model': 'exponential', 'failure_rate': 1.0, 'repair_rate': 1.0},
        'simulation': {'horizon': 1.0}, 'initial': {'leader': [1.0, 0.0]}})
    assert sc.plant.lipschitz == rho
