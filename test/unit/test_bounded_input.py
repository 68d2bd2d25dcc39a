"""
Scenario input built to exhaust the machine is refused within a second (issue 12, item 8).

Every case runs ``mas-sync simulate`` in a child process with a timeout, so a case that would
run for ever (as each did before the limits) fails the test instead of hanging the suite.
The child measures the command itself; the refusal must come within a second, as exit 2 and
one line on stderr.
"""

import json
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.safe_input import load_yaml, MAX_SCENARIO_BYTES
from mas_sync_ros.core.scenario import apply_overrides
from mas_sync_ros.core.userplants import plant_from_spec
import pytest
import yaml

pytestmark = pytest.mark.unit

#: Runs the command line in the child; prints its wall and CPU time, [s], as the last line.
CHILD = """
from mas_sync_ros.tool import cli
import sys, time
t0, c0 = time.monotonic(), time.process_time()
status = cli.main(sys.argv[1:])
print(f'{time.monotonic() - t0:.3f} {time.process_time() - c0:.3f}')
sys.exit(status)
"""

#: A scenario around a user plant; ``{f1}`` is the second state's expression.
USER_PLANT = """
plant:
  name: user
  A: [[0, 1], [0, 0]]
  B: [[0], [1]]
  f: ['0', {f1}]
agents: 1
pins: [1]
arcs: []
links: {{model: exponential, failure_rate: 1.0, repair_rate: 1.0}}
simulation: {{horizon: 0.1}}
"""


def laughs(levels: int = 9, width: int = 10) -> str:
    """YAML flow text of ``levels`` nested lists, each ``width`` aliases of the one below."""
    text = '&l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol, lol]'
    for level in range(1, levels + 1):
        text = f'&l{level} [{text}, ' + ', '.join([f'*l{level - 1}'] * (width - 1)) + ']'
    return text


def refuse(tmp_path: Path, args, match: str) -> str:
    """Run ``mas-sync ARGS``; assert exit 2, one error line matching, within a second."""
    proc = subprocess.run([sys.executable, '-c', CHILD, *args], capture_output=True,
                          text=True, timeout=30)
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert len(err) == 1 and err[0].startswith('mas-sync: error: '), proc.stderr[-2000:]
    assert match in err[0], err[0]
    wall, cpu = (float(v) for v in proc.stdout.strip().splitlines()[-1].split())
    # CPU time, so that a loaded machine does not fail the test; wall time within reason.
    assert cpu < 1.0 and wall < 10.0, (cpu, wall)
    assert not (tmp_path / 'run').exists()
    return err[0]


def simulate(tmp_path: Path, text: str, *extra: str):
    path = tmp_path / 'scenario.yaml'
    path.write_text(text)
    return ['simulate', str(path), '--out', str(tmp_path / 'run'), '--quiet', *extra]


@pytest.mark.parametrize('expr, match', [
    ('9**9**9**9', 'overflows'),                        # unbounded integer power
    ('x[0] * 2**100000000', 'overflows'),               # a huge exponent (seconds as an int)
    ('x[1] ** (9**9**9)', 'overflows'),
    ('-' * 3000 + 'x[0]', 'nested too deeply'),         # deep unary nesting
    ('sin(' * 80 + 'x[0]' + ')' * 80, 'nested deeper than'),
    (' + '.join(['x[0]'] * 3000), 'longer than'),       # enormous expression
    ('1 << 10**10', 'LShift'),
    ('x[0] + 10.0 ** 400', 'overflows'),
])
def test_a_user_plant_expression_of_unbounded_cost_is_refused(tmp_path, expr, match):
    refuse(tmp_path, simulate(tmp_path, USER_PLANT.format(f1=json.dumps(expr))), match)


def test_a_billion_laughs_scenario_is_refused(tmp_path):
    # Before: loaded in 0.1 s, then str() of the description expanded 10**10 values.
    text = USER_PLANT.format(f1="'0'") + f'description: {laughs()}\n'
    refuse(tmp_path, simulate(tmp_path, text), 'expands to more than')


def test_billion_laughs_in_the_link_graphs_is_refused(tmp_path):
    text = ('plant: manipulator\nagents: 3\n'
            f'links: {{model: cyclic, dwell: 1.0, graphs: {laughs()}}}\n')
    refuse(tmp_path, simulate(tmp_path, text), 'expands to more than')


def test_a_billion_laughs_override_is_refused(tmp_path):
    args = simulate(tmp_path, USER_PLANT.format(f1="'0'"), '--set', f'description={laughs()}')
    refuse(tmp_path, args, '--set description: expands to more than')


@pytest.mark.parametrize('text, match', [
    ('x: ' + '[' * 100000 + ']' * 100000, 'nested'),       # flow nesting
    ('x:\n' + ''.join(' ' * k + '- \n' for k in range(0, 4000, 2)) + '    1\n', 'nested'),
    ('a: &a [1, *a]\n', 'recursive'),
])
def test_deeply_nested_or_recursive_yaml_is_refused(tmp_path, text, match):
    refuse(tmp_path, simulate(tmp_path, text), match)


def test_an_enormous_scenario_file_is_refused_unread(tmp_path):
    path = tmp_path / 'scenario.yaml'
    with open(path, 'wb') as stream:  # 2 GB, sparse: nothing is written
        stream.truncate(2 << 30)
    refuse(tmp_path, ['simulate', str(path), '--out', str(tmp_path / 'run')],
           f'larger than {MAX_SCENARIO_BYTES} bytes')


def test_an_enormous_links_file_is_refused_unread(tmp_path):
    (tmp_path / 'links.json').open('wb').truncate(2 << 30)
    text = ('plant: manipulator\nagents: 1\npins: [1]\narcs: []\n'
            'links: {model: scripted, file: links.json}\n')
    refuse(tmp_path, simulate(tmp_path, text), 'links.file:')


def test_a_plant_of_too_many_states_is_refused(tmp_path):
    n = 100
    eye = [[0] * n for _ in range(n)]
    text = yaml.safe_dump({'plant': {'A': eye, 'B': [[1]] * n, 'f': ['0'] * n}, 'agents': 1,
                           'pins': [1], 'links': {'model': 'exponential', 'failure_rate': 1.0,
                                                  'repair_rate': 1.0}},
                          default_flow_style=True)
    refuse(tmp_path, simulate(tmp_path, text), 'plant.A: at most')


def test_too_many_agents_are_refused(tmp_path):
    text = ('plant: manipulator\nagents: 1000000000\ngenerate: {kind: clustered}\n'
            'links: {model: exponential, failure_rate: 1.0, repair_rate: 1.0}\n')
    refuse(tmp_path, simulate(tmp_path, text), 'agents: must be an integer >= 1 and <= 10000')


def test_ordinary_yaml_and_expressions_still_load():
    assert load_yaml('a: &x [1, 2]\nb: *x\nc: {d: [1.5, "s", null]}\n', 'test') == {
        'a': [1, 2], 'b': [1, 2], 'c': {'d': [1.5, 's', None]}}
    with pytest.raises(ScenarioError, match='is not valid YAML'):
        load_yaml('a: [1, 2', 'test')
    # A value that is not YAML is still taken as text by --set.
    assert apply_overrides({}, ['description=a: b: c'])['description'] == 'a: b: c'
    p = plant_from_spec({'A': [[0, 1], [0, 0]], 'B': [[0], [1]],
                         'f': ['x[1] ** 2 / 3', '-sin(x[0]) + 2 ** -1 - 7 // 2 + 7 % 3']})
    out = p.nonlinearity([[0.5, 3.0]])
    assert out[0, 0] == pytest.approx(3.0)
    assert out[0, 1] == pytest.approx(-0.479425538604203 + 0.5 - 3.0 + 1.0)


@pytest.mark.parametrize('expr, match', [
    ('x[n]', 'literal integer'), ('y', 'unknown name'), ('x[1 + 0]', 'literal integer'),
    ('x[5]', 'beyond'),
    ('True', 'numeric constants'), ('sin(x=1)', 'positional'), ('pi(2)', 'only calls'),
])
def test_expressions_outside_the_grammar_name_the_key(expr, match):
    with pytest.raises(ScenarioError, match=match):
        plant_from_spec({'A': [[0, 1], [0, 0]], 'B': [[0], [1]], 'f': ['0', expr]})
