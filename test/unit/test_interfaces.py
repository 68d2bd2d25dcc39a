"""The sample messages' wire format against rclpy's own (de)serialization, and range checks."""

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.ros import interfaces as ri
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

pytestmark = pytest.mark.unit

LABELS = ('q1_rad', 'q2_rad', 'dq1_rad_s', 'dq2_rad_s')


def _sample(tick=7, hops=2, x=(0.5, -1.25, 3.0, 1e-300)):
    return Sample(tick, np.array(x, dtype=float), stamp=tick * 0.01 - 0.02, hops=hops)


def test_encoded_sample_deserializes_to_the_same_message():
    raw = ri.encode_sample('agent_12', _sample(), 0.07, ri.encode_names(LABELS), 1.5, 3)
    msg = deserialize_message(raw, JointState)
    ref = ri.sample_to_msg('agent_12', _sample(), 0.07, LABELS, 1.5, 3)
    assert msg.header == ref.header
    assert list(msg.name) == list(ref.name)
    assert list(msg.position) == list(ref.position)
    assert len(msg.velocity) == 0 and len(msg.effort) == 0


@pytest.mark.parametrize('labels, frame', [(LABELS, 'agent_3'), (('a',), 'leader'),
                                           (('q1', 'q2', 'q3'), '')])
def test_decode_reads_rclpy_serialized_messages(labels, frame):
    sample = _sample(x=np.linspace(-2.0, 2.0, len(labels)))
    ref = ri.sample_to_msg(frame, sample, 0.07, labels, 2.5, 11)
    raw = serialize_message(ref)
    for names in (None, ri.encode_names(labels)):
        got_frame, got, gain, late = ri.decode_sample(raw, len(labels), names)
        assert got_frame == frame and gain == 2.5 and late == 11
        assert got.tick == sample.tick and got.hops == sample.hops and got.stamp == sample.stamp
        np.testing.assert_array_equal(got.x, sample.x)
    assert ri.peek_header(raw) == (70_000_000, frame)


def test_decode_agrees_with_msg_to_sample_on_bad_messages():
    good = ri.sample_to_msg('agent_2', _sample(), 0.07, LABELS)
    cases = {
        'hops_overflow': lambda m: m.position.__setitem__(5, 1e30),
        'hops_below': lambda m: m.position.__setitem__(5, -2.0),
        'tick_negative': lambda m: m.position.__setitem__(7, -1.0),
        'tick_fraction': lambda m: m.position.__setitem__(7, 1.5),
        'late_nan': lambda m: m.position.__setitem__(8, float('nan')),
        'huge_state': lambda m: m.position.__setitem__(0, 1e308),
        'nan_state': lambda m: m.position.__setitem__(1, float('nan')),
        'short': lambda m: setattr(m, 'position', list(m.position)[:-1]),
        'renamed': lambda m: setattr(m, 'name', list(m.name)[:-1] + ['other']),
    }
    expected = {'hops_overflow': 'malformed', 'hops_below': 'malformed',
                'tick_negative': 'malformed', 'tick_fraction': 'malformed',
                'late_nan': 'malformed', 'huge_state': 'out_of_range',
                'nan_state': 'non_finite', 'short': 'wrong_length', 'renamed': 'malformed'}
    for name, spoil in cases.items():
        msg = ri.sample_to_msg('agent_2', _sample(), 0.07, LABELS)
        spoil(msg)
        with pytest.raises(ValueError, match=expected[name]):
            ri.msg_to_sample(msg, 4)
        with pytest.raises(ValueError, match=expected[name]):
            ri.decode_sample(serialize_message(msg), 4, ri.encode_names(LABELS))
    assert ri.decode_sample(serialize_message(good), 4)[1].tick == 7


@pytest.mark.parametrize('raw', [b'', b'\x00\x01\x00\x00', b'\x07\x07\x00\x00' + bytes(40),
                                 ri.CDR_LE + bytes(8) + b'\xff\xff\xff\x7f'])
def test_truncated_or_garbage_bytes_are_malformed(raw):
    with pytest.raises(ValueError, match='malformed'):
        ri.decode_sample(raw, 4)
    with pytest.raises(ValueError, match='malformed'):
        ri.peek_header(raw)


def test_every_truncation_of_a_good_message_is_rejected_not_crashing():
    raw = ri.encode_sample('agent_1', _sample(), 0.07, ri.encode_names(LABELS))
    for cut in range(len(raw) - 8):  # the last 8 bytes are the empty velocity and effort
        with pytest.raises(ValueError):
            ri.decode_sample(raw[:cut], 4)


def test_tick_completion_round_trips_and_bad_frames_are_refused():
    raw = ri.encode_tick_done(ri.done_frame([3, 4, 5]), 12 * 10_000_000)
    msg = deserialize_message(raw, Header)  # what rclpy makes of our bytes
    assert (msg.frame_id, msg.stamp.sec, msg.stamp.nanosec) == ('3,4,5', 0, 120_000_000)
    assert ri.peek_header(raw) == (120_000_000, '3,4,5')
    assert ri.parse_done_frame('3,4,5', 30) == (3, 4, 5)
    for bad in ['', '0', '31', '3,3', '3,,4', '-1', ' 3', '\u00b2', '1' * 7, ','.join(
            str(i) for i in range(1, 32))]:
        with pytest.raises(ValueError, match='malformed'):
            ri.parse_done_frame(bad, 30)


@pytest.mark.parametrize('position, sec, ok', [
    ([1.0, 0.0, 1.0], 3, True), ([float('nan'), 1.0, 1.0], 3, False),
    ([7.0, 1.0, 1.0], 3, False), ([0.5, 1.0, 1.0], 3, False), ([1.0, 1.0, 1.0], -2, False),
])
def test_link_states_hold_zeros_and_ones_at_a_time_not_negative(position, sec, ok):
    # A NaN read as "down" (NaN > 0.5 is False): a malformed message took links down.
    from mas_sync_ros.ros.interfaces import msg_to_links
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    msg = JointState()
    msg.name = ['0->1', '1->2', '2->3']
    msg.position = position
    msg.header.stamp.sec = sec
    if ok:
        t, live = msg_to_links(msg, arcs)
        assert t == 3.0 and live.tolist() == [True, False, True]
    else:
        with pytest.raises(ValueError, match='link state'):
            msg_to_links(msg, arcs)


@pytest.mark.parametrize('position, sec, ok', [
    ([1.0, 0.0, 1.0], 3, True), ([float('nan'), 1.0, 1.0], 3, False),
    ([7.0, 1.0, 1.0], 3, False), ([0.5, 1.0, 1.0], 3, False), ([1.0, 1.0, 1.0], -2, False),
])
def test_link_state_bytes_decode_as_the_message_does(position, sec, ok):
    # The followers read /links as bytes: the same state and the same refusals as
    # msg_to_links on the deserialized message, for the injector's layout and another frame.
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    decoder = ri.LinkStateCodec(arcs)
    for frame in (ri.LINKS_FRAME, 'elsewhere'):
        msg = JointState()
        msg.header.frame_id = frame
        msg.name = ['0->1', '1->2', '2->3']
        msg.position = position
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, 250_000_000
        raw = serialize_message(msg)
        if ok:
            t, live = decoder.decode(raw)
            assert (t, live.tolist()) == (3.25, [True, False, True])
            want_t, want = ri.msg_to_links(msg, arcs)
            assert t == want_t and np.array_equal(live, want)
        else:
            with pytest.raises(ValueError, match='link state'):
                decoder.decode(raw)


def test_link_state_bytes_of_another_topology_or_garbage_are_refused():
    decoder = ri.LinkStateCodec(np.array([[0, 1], [1, 2]]))
    msg = ri.links_to_msg(type('S', (), {'arcs': np.array([[0, 1], [2, 1]])})(),
                          np.array([True, True]), 1.0)
    with pytest.raises(ValueError, match='does not match the topology'):
        decoder.decode(serialize_message(msg))
    for raw in (b'', b'\x00\x01\x00\x00', bytes(range(40))):
        with pytest.raises(ValueError, match='link state'):
            decoder.decode(raw)


def test_the_injectors_link_states_are_the_message_and_read_without_deserializing(
        monkeypatch):
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    schedule = type('S', (), {'arcs': arcs})()
    raw = ri.LinkStateCodec(arcs).encode(np.array([False, True, True]), 0.5)
    want = ri.links_to_msg(schedule, np.array([False, True, True]), 0.5)
    assert deserialize_message(raw, JointState) == want

    def refuse(*_):
        raise AssertionError('took the slow path')
    monkeypatch.setattr(ri, 'deserialize_message', refuse)
    t, live = ri.LinkStateCodec(arcs).decode(raw)
    assert t == 0.5 and live.tolist() == [False, True, True]


@pytest.mark.parametrize('value, sec, reason', [
    (float('nan'), 1, 'values must be 0 or 1'), (7.0, 1, 'values must be 0 or 1'),
    (1.0, -1, 'effective time is negative')])
def test_link_state_bytes_in_the_injectors_layout_are_range_checked(value, sec, reason):
    import struct
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    codec = ri.LinkStateCodec(arcs)
    raw = bytearray(codec.encode(np.array([True, True, True]), 1.0))
    struct.pack_into('<d', raw, len(raw) - 8 - 8 * len(arcs), value)  # the first arc
    struct.pack_into('<i', raw, 4, sec)
    with pytest.raises(ValueError, match=reason):
        codec.decode(bytes(raw))


def test_the_topic_tables_name_every_topic_and_every_field():
    from pathlib import Path

    from mas_sync_ros.core.plants import manipulator, motor
    from mas_sync_ros.nodes import monitor
    doc = (Path(__file__).resolve().parents[2] / 'docs' / 'distributed.md').read_text()
    section = doc.split('## Topics and their fields', 1)[1].split('\n## ', 1)[0]
    topics = [v for k, v in vars(ri).items() if k.startswith('TOPIC_')]
    topics += [monitor.TOPIC_AGENTS, monitor.TOPIC_UNREACHABLE]
    for topic in topics:
        shown = topic if topic.startswith('/') else f'/agent_XX/{topic}'
        assert f'| `{shown}` |' in section, topic
    for name in ri.EXTRA_FIELDS + manipulator().state_labels + motor().state_labels:
        assert f'`{name}`' in section, name


def test_a_senders_decoder_reads_its_layout_as_decode_sample_does():
    # The monitor reads each agent's samples at fixed offsets (SampleDecoder): the same
    # figures as the general parser, the stamp too.
    names = ri.encode_names(LABELS)
    for frame in ('agent_7', 'r0123456789abcdef/agent_1000'):
        enc, dec = ri.SampleEncoder(frame, names, 4), ri.SampleDecoder(frame, names, 4)
        raw = enc.encode(_sample(), 0.07, 1.5, 3)
        stamp_ns, sample, gain, late = dec.decode(raw)
        ref_frame, ref, ref_gain, ref_late = ri.decode_sample(raw, 4, names)
        assert (stamp_ns, gain, late) == (ri.peek_header(raw)[0], ref_gain, ref_late)
        assert (sample.tick, sample.hops, sample.stamp) == (ref.tick, ref.hops, ref.stamp)
        np.testing.assert_array_equal(sample.x, ref.x)


def test_a_senders_decoder_leaves_every_other_layout_to_the_general_parser():
    names = ri.encode_names(LABELS)
    dec = ri.SampleDecoder('agent_7', names, 4)
    good = ri.SampleEncoder('agent_7', names, 4).encode(_sample(), 0.07)
    others = {
        'another sender': ri.SampleEncoder('agent_8', names, 4).encode(_sample(), 0.07),
        'another run': ri.SampleEncoder('r1/agent_7', names, 4).encode(_sample(), 0.07),
        'other labels': ri.SampleEncoder('agent_7', ri.encode_names(('a', 'b', 'c', 'd')),
                                         4).encode(_sample(), 0.07),
        'rclpy serialized': serialize_message(ri.sample_to_msg('agent_7', _sample(), 0.07,
                                                               LABELS)),
        'big endian': ri.CDR_BE + good[4:],
        'truncated': good[:-1],
        'longer': good + b'\x00' * 8,
        'negative stamp': good[:4] + b'\xff\xff\xff\xff' + good[8:],
    }
    for what, raw in others.items():
        if what == 'rclpy serialized' and raw == good:
            continue  # the same bytes: the fixed layout is rclpy's too
        assert dec.decode(raw) is None, what
    x = list(_sample().x)
    x[1] = float('nan')
    bad = ri.SampleEncoder('agent_7', names, 4).encode(_sample(x=x), 0.07)
    with pytest.raises(ValueError, match='non_finite'):
        dec.decode(bad)


def test_the_monitors_link_reader_keeps_the_states_it_lags_behind():
    # At 1000 agents about 1000 link states come per sim second and the monitor lagged up to
    # 1.9 s: a 200-deep reader overwrote states before it took them, and its
    # true-reachability column differed from the simulation's at 25 of 41 records.
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    qos = ri.MONITOR_LINKS_QOS
    assert qos.depth >= 10_000 > 5 * ri.LINKS_DEPTH
    # Compatible with the injector's writer (and a late monitor still gets its history).
    assert qos.reliability == ri.LINKS_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == ri.LINKS_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL
