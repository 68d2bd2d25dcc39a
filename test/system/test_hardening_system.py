"""A node's parameter or middleware mistake in a real process: one FATAL line, status 2."""

import os
import subprocess

from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build
import pytest


@pytest.mark.system
@pytest.mark.parametrize('node, parameter, words', [
    ('follower', 'agent_id:=0', 'agent_id out of range'),
    ('follower', 'seed:=-5', 'seed out of range'),
    ('follower', 'sample_timeout:=0.0', 'sample_timeout out of range'),
    ('follower', 'agent_id:=abc', "expecting type 'INTEGER'"),
    ('follower_group', 'first_agent:=0', 'first_agent out of range'),
    ('clock', 'tick_timeout:=0.0', 'tick_timeout out of range'),
    ('follower', 'plant:=sometimes', "plant: 'sometimes' is not one of internal, external"),
    ('follower', 'plant_timeout:=0.0', 'plant_timeout out of range'),
    ('plant', 'agent_id:=-1', 'agent_id out of range'),  # 0 is the leader's plant
    ('leader', 'plant:=sometimes', "plant: 'sometimes' is not one of internal, external"),
])
def test_a_node_parameter_out_of_range_is_one_fatal_line(prefix, tmp_path, node, parameter,
                                                         words):
    env = build.package_environment(prefix, loopback_environment(
        (os.getpid() % 90) + 5, tmp_path / 'dds'))
    proc = subprocess.run([str(build.executable(prefix, node)), '--ros-args', '-p', parameter,
                           '-p', 'scenario:=counterexample_3'], env=env, capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    assert 'Traceback' not in out
    fatal = [line for line in out.splitlines() if 'FATAL' in line]
    assert len(fatal) == 1 and words in fatal[0], out


#: Every node executable of the package (setup.py's NODE_SCRIPTS).
NODES = ('clock', 'monitor', 'leader', 'follower', 'follower_group', 'fault_injector', 'plant')


@pytest.mark.system
@pytest.mark.parametrize('node', NODES)
def test_a_node_under_another_middleware_is_one_fatal_line(prefix, tmp_path, node):
    # Cyclone DDS is not installed here: without the check rcl ends the process while rclpy
    # is imported (status 102, an rcl error line); with one installed the node would run
    # without the loopback profile.
    env = build.package_environment(prefix, loopback_environment(
        (os.getpid() % 90) + 5, tmp_path / 'dds'))
    env['RMW_IMPLEMENTATION'] = 'rmw_cyclonedds_cpp'
    proc = subprocess.run([str(build.executable(prefix, node)), '--ros-args', '-p',
                           'scenario:=counterexample_3'], env=env, capture_output=True,
                          text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    lines = out.strip().splitlines()
    assert len(lines) == 1 and 'FATAL' in lines[0], out
    assert 'RMW_IMPLEMENTATION=rmw_cyclonedds_cpp' in lines[0] and 'Fast DDS' in lines[0]
    assert 'RMW_IMPLEMENTATION=rmw_fastrtps_cpp' in lines[0]  # what to do instead
