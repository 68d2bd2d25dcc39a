"""A run's configuration: what every node must agree on, its digest, the announcements."""

import json

from mas_sync_ros.core.configdigest import (Announcement, config_differences, config_digest,
                                            decode_announcement, describe_differences,
                                            encode_announcement, MAX_ANNOUNCEMENT_CHARS,
                                            run_configuration)
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.params import (follower_max_lag_ticks, leader_lead_ticks,
                                      mode_max_delay_ticks, REALTIME_MAX_DELAY_TICKS)
from mas_sync_ros.core.scenario import load_scenario
import pytest

pytestmark = pytest.mark.unit


def config(name='counterexample_3', sets=(), seed=1, mode='lockstep'):
    return run_configuration(load_scenario(name, list(sets) + ['mode=sampled']), seed, mode)


def test_equal_loads_have_equal_digests_and_a_default_given_explicitly_is_the_same():
    assert config_digest(config()) == config_digest(config())
    # counterexample_3's horizon is 30 s: giving it changes nothing the run computes.
    assert config_digest(config(sets=['horizon=30'])) == config_digest(config())
    assert config_digest(config(sets=['horizon=30.0'])) == config_digest(config())


@pytest.mark.parametrize('change, key, mine, theirs', [
    ({'sets': ['horizon=5.0']}, 'horizon', '5.0', '30.0'),
    ({'seed': 2}, 'seed', '2', '1'),
    ({'mode': 'realtime'}, 'mode', 'realtime', 'lockstep'),
    ({'sets': ['links.dwell=0.5']}, 'dwell', '0.5', '1.0'),
    ({'sets': ['gain=fixed']}, 'gain', 'fixed', 'adaptive'),
    ({'sets': ['control_period=0.025']}, 'control_period', '0.025', '0.01'),
])
def test_each_difference_is_named_with_both_values(change, key, mine, theirs):
    a, b = config(**change), config()
    assert config_digest(a) != config_digest(b)
    assert (key, mine, theirs) in config_differences(a, b)
    line = describe_differences(config_differences(a, b), 'clock', '/agent_01/follower')
    assert f'{key}: clock {mine}, /agent_01/follower {theirs}' in line


def test_long_values_are_digests_that_still_tell_two_graphs_apart():
    a = config('clustered_manipulators', ['agents=30'])
    b = config('clustered_manipulators', ['agents=40'])
    assert a['arcs'].startswith('sha256:') and a['arcs'] != b['arcs']
    assert ('agents', '30', '40') in config_differences(a, b)
    # A 10,000-agent configuration stays small enough to announce.
    big = config('clustered_manipulators', ['agents=10000'])
    ann = encode_announcement(Announcement('/clock', 'x', big))
    assert len(ann) < MAX_ANNOUNCEMENT_CHARS / 10


def test_the_run_mode_is_not_the_simulation_mode():
    c = config(mode='realtime')
    assert c['mode'] == 'realtime' and c['simulation.mode'] == 'sampled'


def test_mode_dependent_defaults():
    assert leader_lead_ticks('lockstep') == 1 and leader_lead_ticks('realtime') == 0
    assert follower_max_lag_ticks('lockstep') == 0 and follower_max_lag_ticks('realtime') == 1
    assert mode_max_delay_ticks('lockstep', -1) is None
    assert mode_max_delay_ticks('realtime', -1) == REALTIME_MAX_DELAY_TICKS
    assert mode_max_delay_ticks('realtime', 0) == 0 and mode_max_delay_ticks('lockstep', 2) == 2
    with pytest.raises(ScenarioError, match="mode: 'fast' is not one of"):
        leader_lead_ticks('fast')


def test_announcements_round_trip():
    ann = Announcement('/clock', 'abc', config(), 'refusing', ('/agent_01/follower',))
    back = decode_announcement(encode_announcement(ann))
    assert back == ann and back.digest == config_digest(config())


@pytest.mark.parametrize('text, says', [
    ('not json', 'not JSON'),
    ('[1, 2]', 'not a JSON object'),
    (json.dumps({'node': '/x', 'config': {'a': 1}}), 'mapping of text to text'),
    (json.dumps({'node': '', 'config': {}, 'digest': config_digest({})}), 'must be text'),
    (json.dumps({'node': '/x', 'config': {'seed': '1'}, 'digest': 'forged'}), 'its digest'),
    (json.dumps({'node': '/x', 'config': {}, 'digest': config_digest({}),
                 'refused_instances': 'all'}), 'refused_instances'),
    ('[' * 100000, 'characters'),
    ('[' * 5000 + ']' * 5000, 'not JSON'),
])
def test_malformed_announcements_are_one_line_errors(text, says):
    with pytest.raises(ValueError, match=says) as info:
        decode_announcement(text)
    assert '\n' not in str(info.value)


# --- the command line of a node before the node exists (core/rosargs.py) -----------------

@pytest.mark.parametrize('argv, value, namespaced', [
    (['follower', '--ros-args', '-p', 'agent_id:=3'], 3, False),
    (['follower', '--ros-args', '--param', 'follower:agent_id:=7', '-r', '__ns:=/x'], 7, True),
    (['follower', '--ros-args', '-r', 'follower:__ns:=/robots/arm'], None, True),
    (['follower', '-p', 'agent_id:=3'], None, False),  # outside --ros-args: not ROS's
    (['follower', '--ros-args', '-p', 'agent_id:=3', '--', '-p', 'agent_id:=4'], 3, False),
    (['follower', '--ros-args', '-r', 'clock:=/c', '--log-level', 'debug'], None, False),
])
def test_a_command_line_says_agent_id_and_namespace(argv, value, namespaced):
    from mas_sync_ros.core.rosargs import node_options
    assert node_options(argv, 'follower', 'agent_id') == (value, namespaced)


def test_a_params_file_gives_agent_id_and_a_flag_wins(tmp_path):
    from mas_sync_ros.core.rosargs import node_options
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    seed: 1\n/**/follower:\n  ros__parameters:\n'
                 '    agent_id: 5\n')
    assert node_options(['x', '--ros-args', '--params-file', str(f)], 'follower',
                        'agent_id') == (5, False)
    assert node_options(['x', '--ros-args', '-p', 'agent_id:=2', '--params-file', str(f)],
                        'follower', 'agent_id') == (2, False)
    assert node_options(['x', '--ros-args', '--params-file', str(tmp_path / 'none.yaml')],
                        'follower', 'agent_id') == (None, False)
