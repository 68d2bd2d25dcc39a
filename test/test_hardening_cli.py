"""Command-line and parameter mistakes: one clear line and exit 2, never a traceback."""

import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros import spawn
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.dds import loopback_environment
import pytest

REPO = Path(__file__).resolve().parents[1]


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
    monkeypatch.setattr(spawn, 'run', lambda *a, **k: started.append(a) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda *a, **k: None)
    argv = ['--scenario', 'clustered_manipulators', '--out', str(tmp_path / 'run'),
            option, value]
    if option == '--real-time-factor':
        argv += ['--mode', 'realtime']
    assert spawn.main(argv) == spawn.EXIT_USAGE
    assert not started and not (tmp_path / 'run').exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'spawn: error: {option}: ')
    assert 'out of range' in err[0]


@pytest.mark.unit
def test_spawn_accepts_the_edges_of_the_ranges(tmp_path, monkeypatch):
    started = []
    monkeypatch.setattr(spawn, 'run', lambda *a, **k: started.append(a) or 0)
    monkeypatch.setattr(spawn, 'warm_design_cache', lambda *a, **k: None)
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
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.cli', 'simulate', str(path),
                           '--out', str(tmp_path / 'run')], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'is not UTF-8 text' in proc.stderr and 'Traceback' not in proc.stderr
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.spawn', '--scenario', str(path),
                           '--out', str(tmp_path / 'run')], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert 'is not UTF-8 text' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    pytest.importorskip('rclpy')
    if not (Path(sys.executable).parent / 'colcon').exists():
        pytest.skip('colcon is not installed in this environment')
    install = tmp_path_factory.mktemp('colcon') / 'install'
    spawn.ensure_built(REPO, install)
    return install


@pytest.mark.system
@pytest.mark.parametrize('node, parameter, words', [
    ('follower', 'agent_id:=0', 'agent_id out of range'),
    ('follower', 'seed:=-5', 'seed out of range'),
    ('follower', 'sample_timeout:=0.0', 'sample_timeout out of range'),
    ('follower', 'agent_id:=abc', "expecting type 'INTEGER'"),
    ('follower_group', 'first_agent:=0', 'first_agent out of range'),
    ('clock', 'tick_timeout:=0.0', 'tick_timeout out of range'),
])
def test_a_node_parameter_out_of_range_is_one_fatal_line(prefix, tmp_path, node, parameter,
                                                         words):
    env = spawn.package_environment(prefix, loopback_environment(
        (os.getpid() % 90) + 5, tmp_path / 'dds'))
    proc = subprocess.run([str(spawn.executable(prefix, node)), '--ros-args', '-p', parameter,
                           '-p', 'scenario:=counterexample_3'], env=env, capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert 'Traceback' not in out
    fatal = [line for line in out.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and words in fatal[0], out
