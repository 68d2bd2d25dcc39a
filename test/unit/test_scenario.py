import subprocess
import sys

from conftest import small_scenario_dict
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.scenario import (apply_overrides, load_scenario, packaged_scenarios,
                                        scenario_from_dict)
import pytest
import yaml


pytestmark = pytest.mark.unit


def test_packaged_scenarios_load():
    names = packaged_scenarios()
    for name in ('paper_manipulators_30', 'paper_motors_4', 'counterexample_3'):
        assert name in names
        sc = load_scenario(name)
        assert sc.name == name


def test_overrides_short_and_dotted():
    sc = load_scenario('paper_manipulators_30', ['mode=continuous', 'protocol=plain',
                                                 'gain=fixed', 'control_period=0.005',
                                                 'horizon=12', 'links.failure_rate=2'])
    assert sc.simulation.mode == 'continuous'
    assert sc.control.protocol == 'plain' and sc.control.gain == 'fixed'
    assert sc.simulation.control_period == 0.005 and sc.simulation.horizon == 12.0
    assert sc.links.failure_rate == 2.0


@pytest.mark.parametrize('change, match', [
    ({'plant': 'rocket'}, 'plant.name: must be one of manipulator, motor'),
    ({'plant': {'name': 'u', 'A': [[0, 1], [0, 0]], 'B': [[0], [1], [2]], 'f': ['0', '0']}},
     'plant.B'),
    ({'pins': [7]}, r'pins\[0\]: agent id 7 is outside 1..3'),
    ({'arcs': [[1, 2], [2, 9]]}, r'arcs\[1\]'),
    ({'arcs': [[2, 3]]}, 'no spanning tree'),
    ({'links': {'failure_rate': -1.0}},
     r'links.failure_rate: must be a finite number > 0, got -1.0'),
    ({'links': {'model': 'teleport'}}, 'links.model'),
    ({'links': {'colour': 'red'}}, 'unknown key'),
    ({'control': {'protocol': 'gossip'}}, 'control.protocol'),
    ({'control': {'gain_cap': 'huge'}}, 'control.gain_cap'),
    ({'simulation': {'horizon': 'long'}},
     "simulation.horizon: must be a finite number > 0 and <= 1e\\+06, got 'long'"),
    ({'simulation': {'record_period': 0.015}}, 'whole multiple'),
    ({'initial': {'leader': [1, 2]}}, 'initial.leader'),
    ({'agents': 0}, 'agents: must be an integer >= 1 and <= 10000, got 0'),
    ({'colour': 'red'}, 'scenario: unknown key'),
])
def test_validation_names_the_key(change, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(small_scenario_dict(**change))


def test_malformed_file_and_unknown_name(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('agents: [1, 2\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(str(bad))
    with pytest.raises(ScenarioError, match='neither a file nor a packaged scenario'):
        load_scenario('no_such_scenario')
    with pytest.raises(ScenarioError, match='expected key=value'):
        apply_overrides({}, ['mode'])


def test_cli_exits_2_with_message_and_no_traceback(tmp_path):
    bad = tmp_path / 'bad.yaml'
    data = small_scenario_dict(pins=[42])
    bad.write_text(yaml.safe_dump(data))
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'simulate', str(bad),
                           '--out', str(tmp_path / 'run')], capture_output=True, text=True)
    assert proc.returncode == 2
    assert 'pins[0]: agent id 42 is outside 1..3' in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_scripted_links_inline_and_from_file(tmp_path):
    data = small_scenario_dict(links={'model': 'scripted', 'events': [[1.0, 1, 2, False]]})
    data['links'].pop('failure_rate')
    data['links'].pop('repair_rate')
    data['links'].pop('initially_broken')
    sc = scenario_from_dict(data)
    sched = sc.link_schedule(0)
    assert sched.state_at(0.5).all() and not sched.state_at(1.5)[1]
