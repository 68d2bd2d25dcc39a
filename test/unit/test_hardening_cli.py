"""Command-line and parameter mistakes: one clear line and exit 2, never a traceback."""

import json
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core import codes
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import cli as spawn, plan
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.unit
@pytest.mark.parametrize('option, value', [
    ('--domain-id', '0'), ('--domain-id', '101'), ('--domain-id', '-3'),
    ('--agents-per-process', '0'), ('--agents-per-process', '-2'),
    ('--horizon', '0'), ('--horizon', '-1'), ('--horizon', 'nan'),
    ('--seed', '-5'), ('--real-time-factor', '-1'), ('--real-time-factor', '0'),
    ('--max-delay-ticks', '-1'), ('--agents', '0'), ('--duration', '0'),
])
def test_spawn_refuses_an_out_of_range_option_before_starting(
        option, value, tmp_path, monkeypatch, capsys):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    argv = ['--scenario', 'clustered_manipulators', '--out', str(tmp_path / 'run'),
            option, value]
    if option == '--real-time-factor':
        argv += ['--mode', 'realtime']
    assert spawn.main(argv) == codes.EXIT_USAGE
    assert not started and not (tmp_path / 'run').exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'spawn: error: {option}: ')
    assert 'out of range' in err[0]


@pytest.mark.unit
def test_spawn_accepts_the_edges_of_the_ranges(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    assert spawn.main(['--scenario', 'counterexample_3', '--out', str(tmp_path / 'run'),
                       '--domain-id', '100', '--seed', '0', '--horizon', '0.5',
                       '--max-delay-ticks', '0', '--agents-per-process', '1']) == 0
    assert len(started) == 1


@pytest.mark.unit
def test_a_scenario_file_that_is_not_utf8_is_a_clear_error(tmp_path):
    path = tmp_path / 'latin1.yaml'
    path.write_bytes('name: café\nplant: manipulator\n'.encode('latin-1'))
    with pytest.raises(ScenarioError, match='is not UTF-8 text'):
        load_scenario(str(path))
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'simulate', str(path),
                           '--out', str(tmp_path / 'run')], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'is not UTF-8 text' in proc.stderr and 'Traceback' not in proc.stderr
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.spawner', '--scenario', str(path),
                           '--out', str(tmp_path / 'run')], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'is not UTF-8 text' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.unit
def test_the_child_environment_pins_fast_dds(tmp_path):
    from mas_sync_ros.ros.dds import middleware_error
    env = loopback_environment(7, tmp_path / 'dds',
                               base={'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'})
    assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
    assert middleware_error(env) is None
    assert middleware_error({}) is None and middleware_error({'RMW_IMPLEMENTATION': ''}) is None
    assert 'rmw_zenoh_cpp' in middleware_error({'RMW_IMPLEMENTATION': 'rmw_zenoh_cpp'})


@pytest.mark.unit
@pytest.mark.parametrize('override, says', [
    ('gain', "--set 'gain': expected key=value"),
    ('links.bogus=1', '--set links.bogus: no such scenario key'),
    ('gain=sometimes', 'control.gain'),
])
def test_spawn_refuses_a_bad_set_before_starting(override, says, tmp_path, monkeypatch,
                                                 capsys):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    argv = ['--scenario', 'counterexample_3', '--out', str(tmp_path / 'run'), '--set', override]
    assert spawn.main(argv) == codes.EXIT_USAGE
    assert not started and not (tmp_path / 'run').exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('spawn: error: ') and says in err[0], err


@pytest.mark.unit
def test_spawn_set_hands_every_node_the_scenario_with_the_overrides(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(spawn, 'supervise', lambda config: started.append(config) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda config: None)
    out = tmp_path / 'run'
    assert spawn.main(['--scenario', 'counterexample_3', '--out', str(out),
                       '--set', 'links.dwell=0.5', '--set', 'gain=fixed']) == 0
    scenario = started[0].scenario
    assert Path(scenario) == (out / plan.SCENARIO_FILE).resolve()
    written = load_scenario(scenario)
    expected = load_scenario('counterexample_3', ['links.dwell=0.5', 'gain=fixed'])
    assert written.name == 'counterexample_3'
    assert written.raw == {**expected.raw, 'name': 'counterexample_3'}
    assert written.links.dwell == 0.5 and written.control.gain == 'fixed'
    # The link process is the overridden one: its schedule differs from the packaged one's.
    assert (written.link_schedule(1).to_dict()
            != load_scenario('counterexample_3').link_schedule(1).to_dict())
    assert written.link_schedule(1).to_dict() == expected.link_schedule(1).to_dict()


@pytest.mark.unit
def test_a_written_scenario_keeps_a_relative_link_file(tmp_path):
    src = tmp_path / 'mine'
    src.mkdir()
    schedule = load_scenario('counterexample_3', ['horizon=2']).link_schedule(3)
    (src / 'links.json').write_text(json.dumps(schedule.to_dict()))
    text = (REPO / 'mas_sync_ros' / 'scenarios' / 'counterexample_3.yaml').read_text()
    data = yaml.safe_load(text)
    data['arcs'] = [[int(i), int(j)] for i, j in load_scenario('counterexample_3').topology.arcs]
    data['links'] = {'model': 'scripted', 'file': 'links.json'}
    (src / 'run.yaml').write_text(yaml.safe_dump(data))
    sc = load_scenario(str(src / 'run.yaml'), ['gain=fixed', 'horizon=2'])
    path = plan.write_scenario(sc, tmp_path / 'out')
    again = load_scenario(str(path))
    assert again.link_schedule(3).to_dict() == sc.link_schedule(3).to_dict()
