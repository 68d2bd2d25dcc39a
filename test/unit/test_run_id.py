"""A run's identity in its messages, and the data tells of a second writer (issue 21)."""

from mas_sync_ros.core.configdigest import check_run_id, config_differences, run_configuration
from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.tells import ConflictTell
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit

RUN = 'r3f9c01d2a4b6e8f0'


def test_frames_carry_the_run_id_and_others_are_not_the_runs():
    from mas_sync_ros.ros.headers import base_frame, run_frame
    assert run_frame('agent_3', RUN) == f'{RUN}/agent_3'
    assert base_frame(run_frame('agent_3', RUN), RUN) == 'agent_3'
    assert base_frame(run_frame('/agent_01/follower', RUN), RUN) == '/agent_01/follower'
    for foreign in ('agent_3', f'{RUN}agent_3', f'{RUN[:-1]}/agent_3', f'x{RUN}/agent_3',
                    f'{RUN}/', 'ffffffffffffffff/agent_3', ''):
        assert base_frame(foreign, RUN) is None, foreign
    # Without a run id nothing is checked: the frames are as before.
    assert run_frame('agent_3', '') == 'agent_3' and base_frame('anything', '') == 'anything'


@pytest.mark.parametrize('h', [0.01, 0.002, 0.05, 1 / 3])
def test_a_clock_tick_carries_the_run_tag_and_keeps_its_tick(h):
    from mas_sync_ros.ros.headers import (clock_tag, CLOCK_TAG_SPAN_NS, from_time, ns_tick,
                                          stamp_tick, tick_stamp, to_time)
    tag = clock_tag(RUN)
    assert 1 <= tag < CLOCK_TAG_SPAN_NS and clock_tag('') == 0
    assert clock_tag(RUN) == tag  # the same in every node
    for tick in (0, 1, 7, 999, 123456, 3 * 10 ** 6):
        stamp = tick_stamp(tick, h, tag)
        assert stamp_tick(stamp, h, tag) == tick
        # Every reader that rounds the time to a tick, as before run ids, gets the same tick.
        assert int(round(from_time(stamp) / h)) == tick
        # An untagged tick, another run's tag, a tick off the grid: not this run's.
        assert stamp_tick(to_time(tick * h), h, tag) is None
        assert stamp_tick(tick_stamp(tick, h, tag % 998 + 1), h, tag) is None
        assert stamp_tick(tick_stamp(tick, h, tag + 1), h, tag) is None
        # No run id: any stamp rounds to its tick, as before.
        assert stamp_tick(to_time(tick * h), h, 0) == tick
        assert stamp_tick(stamp, h, 0) == tick
        # A keyed reader takes the header's nanoseconds (ClockReader): the same ticks.
        ns = stamp.sec * 10 ** 9 + stamp.nanosec
        assert ns_tick(ns, h, tag) == tick and ns_tick(ns, h, 0) == tick
        assert ns_tick(ns + 1, h, tag) is None and ns_tick(ns - tag, h, tag) is None


def test_link_states_without_the_run_id_are_refused_with_it_taken():
    from mas_sync_ros.ros.codec import LinkStateCodec
    from mas_sync_ros.ros.messages import DecodeError
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    mine, bare, other = (LinkStateCodec(arcs, RUN), LinkStateCodec(arcs),
                         LinkStateCodec(arcs, 'another'))
    live = np.array([True, False, True])
    t, got = mine.decode(mine.encode(live, 2.5))
    assert t == 2.5 and got.tolist() == live.tolist()
    for raw in (bare.encode(live, 2.5), other.encode(live, 2.5)):
        with pytest.raises(DecodeError) as err:
            mine.decode(raw)
        assert err.value.reason == 'run_id'
    # Without a run id the frame is not checked (the by-hand run, as before).
    assert bare.decode(other.encode(live, 2.5))[0] == 2.5


def test_samples_carry_the_run_id_in_their_frame():
    from mas_sync_ros.core.agent import Sample
    from mas_sync_ros.ros.codec import SampleCodec
    from mas_sync_ros.ros.headers import base_frame, run_frame
    codec = SampleCodec(['a', 'b'])
    raw = codec.sender(run_frame('agent_2', RUN)).encode(
        Sample(tick=4, x=np.array([1.0, 2.0]), stamp=0.04, hops=1), 0.04)
    frame, _, sample, _, _ = codec.decode(raw)
    assert base_frame(frame, RUN) == 'agent_2' and sample.tick == 4
    assert base_frame(frame, 'another') is None


def test_the_run_id_is_part_of_the_configuration_the_nodes_agree_on():
    sc = load_scenario('counterexample_3', ['mode=sampled'])
    off = run_configuration(sc, 1, 'lockstep')
    mine = run_configuration(sc, 1, 'lockstep', RUN)
    assert config_differences(mine, off) == [('run_id', RUN, '')]
    assert run_configuration(sc, 1, 'lockstep', RUN) == mine


@pytest.mark.parametrize('bad', ['a b', 'x/y', 'é', 'a' * 65, 'id;rm', '-\n', '5715286841443482',
                                 '12e4', '0x1f', '_a', '-a'])
def test_a_run_id_that_cannot_name_a_run_is_a_clear_error(bad):
    with pytest.raises(ScenarioError, match='run_id'):
        check_run_id(bad)
    assert check_run_id('') == '' and check_run_id(RUN) == RUN


def test_two_different_payloads_for_one_key_are_counted_copies_are_not():
    tell = ConflictTell(window=3)
    assert not tell.offer(2, 10, b'real')
    assert not tell.offer(2, 10, b'real')  # a republication (or a copy) of the same message
    assert tell.offer(2, 10, b'forged') and tell.conflicts == {2: 1}
    assert not tell.offer(3, 10, b'forged')  # another source's tick 10
    for k in (11, 12, 13):
        tell.offer(2, k, b'x')
    # Tick 10 was forgotten (window 3): memory stays bounded whatever a writer sends.
    assert not tell.offer(2, 10, b'other') and tell.total == 1
    with pytest.raises(ValueError):
        ConflictTell(window=0)


def test_a_drawn_run_id_is_a_string_to_ros_even_when_its_hex_is_all_digits(monkeypatch):
    # A run drew 5715286841443482; `-p run_id:=5715286841443482` is an integer to ROS (YAML),
    # and the clock refused its parameter (exit 2) before the run started.
    import secrets
    from mas_sync_ros.spawner import plan
    for drawn in ('5715286841443482', '12e4000000000000', '0000000000000000'):
        monkeypatch.setattr(secrets, 'token_hex', lambda _n, drawn=drawn: drawn)
        run_id = plan.new_run_id()
        assert check_run_id(run_id) == run_id
        assert isinstance(yaml.safe_load(run_id), str)
