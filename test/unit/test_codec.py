"""
The messages' wire format against rclpy's own (de)serialization, and the range checks.

Every decoder's fast path gives what its rclpy fallback gives on the same bytes, the same
value or the same :class:`DecodeError` reason; malformed input raises that error with the
reason the nodes count it under.
"""

import math
import struct

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.ros import cdr, topics
from mas_sync_ros.ros.cdr import (CDR_BE, CDR_LE, done_frame, encode_tick_done, parse_done_frame,
                                  peek_header)
from mas_sync_ros.ros.codec import DecodedSample, LinkStateCodec, SampleCodec
from mas_sync_ros.ros.headers import LINKS_FRAME
from mas_sync_ros.ros.messages import (DECODE_REASONS, DecodeError, EXTRA_FIELDS, links_to_msg,
                                       msg_to_links, msg_to_sample, sample_to_msg)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

pytestmark = pytest.mark.unit

LABELS = ('q1_rad', 'q2_rad', 'dq1_rad_s', 'dq2_rad_s')
#: Frames of every length modulo 8 (the padding before the values moves with it).
FRAMES = ('agent_7', 'leader', 'r0123456789abcdef/agent_1000', 'a', 'agent_12', 'x' * 13,
          'r1/agent_7', '')


def _sample(tick=7, hops=2, x=(0.5, -1.25, 3.0, 1e-300)):
    return Sample(tick, np.array(x, dtype=float), stamp=tick * 0.01 - 0.02, hops=hops)


def _key(d: DecodedSample) -> tuple:
    """Return everything a decoded sample holds, comparable with NaNs in it."""
    s = d.sample
    return (d.frame, d.stamp_ns, s.tick, s.hops, repr(s.stamp), s.x.tobytes(), repr(d.gain),
            d.late_ticks)


def _outcome(fn, raw):
    """Return the key of what ``fn(raw)`` decodes, or the reason it refuses it."""
    try:
        got = fn(raw)
    except DecodeError as err:
        return ('refused', err.reason)
    return None if got is None else _key(got)


def _be_joint_state(frame, names, values, sec=0, nanosec=70_000_000):
    """Serialize a JointState big endian (what a big-endian host's writer sends)."""
    body = bytearray(struct.pack('>iI', sec, nanosec))

    def pad(align):
        body.extend(bytes(-len(body) % align))

    def string(text):
        data = text.encode() + b'\x00'
        pad(4)
        body.extend(struct.pack('>I', len(data)) + data)
    string(frame)
    pad(4)
    body.extend(struct.pack('>I', len(names)))
    for name in names:
        string(name)
    pad(4)
    body.extend(struct.pack('>I', len(values)))
    pad(8)
    body.extend(struct.pack(f'>{len(values)}d', *values))
    body.extend(struct.pack('>II', 0, 0))
    return CDR_BE + bytes(body)


# --- samples: encoding ---------------------------------------------------------------------


def test_encoded_sample_deserializes_to_the_same_message():
    raw = SampleCodec(LABELS).sender('agent_12').encode(_sample(), 0.07, 1.5, 3)
    msg = deserialize_message(raw, JointState)
    ref = sample_to_msg('agent_12', _sample(), 0.07, LABELS, 1.5, 3)
    assert msg.header == ref.header
    assert list(msg.name) == list(ref.name)
    assert list(msg.position) == list(ref.position)
    assert len(msg.velocity) == 0 and len(msg.effort) == 0


# --- samples: the fast paths give what rclpy gives ------------------------------------------


@pytest.mark.parametrize('labels', [LABELS, ('a',), ('q1', 'q2', 'q3'), ('x' * 5,) * 2])
def test_every_path_of_the_sample_decoder_reads_a_message_the_same(labels):
    sample = _sample(x=np.linspace(-2.0, 2.0, len(labels)))
    samples = SampleCodec(labels)
    for frame in FRAMES:
        sender = samples.sender(frame)
        ours = sender.encode(sample, 0.07, 2.5, 11)
        # rclpy's serializer leaves whatever was in memory in the padding: the same message,
        # other bytes, mostly not the fast layout (which compares the names' padding too).
        theirs = serialize_message(sample_to_msg(frame, sample, 0.07, labels, 2.5, 11))
        for raw in (ours, ours + bytes(8), theirs):
            slow = samples.deserialize(raw)
            fast = samples.fast(raw)
            assert fast is not None or raw is theirs, frame  # ours: the fast path took it
            assert _key(samples.decode(raw)) == _key(slow) == _key(fast or slow)
            assert _key(samples.decode(raw, sender)) == _key(slow)
            assert (slow.frame, slow.gain, slow.late_ticks) == (frame, 2.5, 11)
            assert slow.stamp_ns == 70_000_000 == peek_header(raw)[0]
            assert (slow.sample.tick, slow.sample.hops, slow.sample.stamp) == \
                (sample.tick, sample.hops, sample.stamp)
            np.testing.assert_array_equal(slow.sample.x, sample.x)
        exact = sender.match(ours)
        assert exact is not None and _key(exact) == _key(samples.deserialize(ours))


def test_a_sender_layout_is_matched_only_by_its_own_bytes():
    samples = SampleCodec(LABELS)
    mine = samples.sender('agent_7')
    good = mine.encode(_sample(), 0.07)
    others = {
        'another sender': samples.sender('agent_8').encode(_sample(), 0.07),
        'another run': samples.sender('r1/agent_7').encode(_sample(), 0.07),
        'other labels': SampleCodec(('a', 'b', 'c', 'd')).sender('agent_7').encode(
            _sample(), 0.07),
        'big endian': _be_joint_state('agent_7', list(LABELS) + list(EXTRA_FIELDS),
                                      [0.0] * 9),
        'truncated': good[:-1],
        'longer': good + b'\x00' * 8,
        'negative stamp': good[:4] + b'\xff\xff\xff\xff' + good[8:],
        'velocity': good[:-8] + struct.pack('<II', 1, 0),
    }
    for what, raw in others.items():
        assert mine.match(raw) is None, what
        # And what the general paths make of it is the sender's to judge (its frame).
        assert _outcome(samples.decode, raw) == _outcome(samples.deserialize, raw), what


def test_big_endian_and_foreign_layouts_are_read_by_rclpy():
    samples = SampleCodec(LABELS)
    values = [0.5, -1.25, 3.0, 1e-300, 0.05, 2.0, 1.5, 7.0, 3.0]
    raw = _be_joint_state('agent_3', list(LABELS) + list(EXTRA_FIELDS), values)
    assert samples.fast(raw) is None
    got = samples.decode(raw)
    assert (got.frame, got.stamp_ns, got.sample.tick, got.gain, got.late_ticks) == \
        ('agent_3', 70_000_000, 7, 1.5, 3)
    # Other state labels: not the fast layout, but the labels are not checked (as before).
    other = serialize_message(sample_to_msg('agent_3', _sample(), 0.07, ('a', 'b', 'c', 'd')))
    assert samples.fast(other) is None and samples.decode(other).sample.tick == 7


def test_the_fast_paths_agree_with_rclpy_on_every_mutation_of_a_message():
    # Every byte flipped, truncations, extensions: whenever a fast path decides, rclpy
    # decides the same (value or reason), and nothing but DecodeError ever escapes.
    rng = np.random.default_rng(7)
    samples = SampleCodec(LABELS)
    checked = 0
    for frame in ('agent_7', 'r0123456789abcdef/agent_10'):
        sender = samples.sender(frame)
        good = sender.encode(_sample(), 0.07, 1.5, 3)
        mutants = [good[:cut] for cut in range(len(good))] + [good + b'\x01' * 4]
        for at in range(len(good)):
            for value in (0, 0xff, int(rng.integers(1, 255))):
                raw = bytearray(good)
                raw[at] = value
                mutants.append(bytes(raw))
        for raw in mutants:
            slow = _outcome(samples.deserialize, raw)
            for fast in (sender.match, samples.fast):
                got = _outcome(fast, raw)
                if got is not None:
                    assert got == slow, (frame, raw)
                    checked += 1
            assert _outcome(samples.decode, raw) == slow
            assert _outcome(lambda r: samples.decode(r, sender), raw) == slow
    assert checked > 1000  # the fast paths did decide most of them


# --- samples: refusals and their reasons ----------------------------------------------------


SPOILED = {
    'hops_overflow': (lambda m: m.position.__setitem__(5, 1e30), 'malformed'),
    'hops_below': (lambda m: m.position.__setitem__(5, -2.0), 'malformed'),
    'tick_negative': (lambda m: m.position.__setitem__(7, -1.0), 'malformed'),
    'tick_fraction': (lambda m: m.position.__setitem__(7, 1.5), 'malformed'),
    'tick_huge': (lambda m: m.position.__setitem__(7, 2.0 ** 60), 'malformed'),
    'late_nan': (lambda m: m.position.__setitem__(8, float('nan')), 'malformed'),
    'late_negative': (lambda m: m.position.__setitem__(8, -1.0), 'malformed'),
    'huge_state': (lambda m: m.position.__setitem__(0, 1e308), 'out_of_range'),
    'nan_state': (lambda m: m.position.__setitem__(1, float('nan')), 'non_finite'),
    'inf_state': (lambda m: m.position.__setitem__(2, -float('inf')), 'non_finite'),
    'short': (lambda m: setattr(m, 'position', list(m.position)[:-1]), 'wrong_length'),
    'long': (lambda m: setattr(m, 'position', list(m.position) + [0.0]), 'wrong_length'),
    'names_short': (lambda m: setattr(m, 'name', list(m.name)[:-1]), 'wrong_length'),
    'renamed': (lambda m: setattr(m, 'name', list(m.name)[:-1] + ['other']), 'malformed'),
}


@pytest.mark.parametrize('case', sorted(SPOILED))
def test_a_spoiled_sample_is_refused_with_its_reason_on_every_path(case):
    spoil, reason = SPOILED[case]
    samples = SampleCodec(LABELS)
    msg = sample_to_msg('agent_2', _sample(), 0.07, LABELS)
    spoil(msg)
    raw = serialize_message(msg)
    paths = [lambda r: msg_to_sample(deserialize_message(r, JointState), 4),
             samples.deserialize, samples.decode,
             lambda r: samples.decode(r, samples.sender('agent_2'))]
    for path in paths:
        with pytest.raises(DecodeError) as err:
            path(raw)
        assert err.value.reason == reason, path
    if samples.fast(raw) is not None or reason in ('malformed', 'out_of_range', 'non_finite'):
        # Spoiled values in our own layout: the fast paths refuse them themselves.
        for fast in (samples.fast, samples.sender('agent_2').match):
            assert _outcome(fast, raw) in (None, ('refused', reason))


@pytest.mark.parametrize('raw', [b'', b'\x00\x01\x00\x00', b'\x07\x07\x00\x00' + bytes(40),
                                 CDR_LE + bytes(8) + b'\xff\xff\xff\x7f', bytes(range(40)),
                                 b'\x00\x07\x00\x00' + bytes(60)])
def test_truncated_or_garbage_bytes_are_malformed(raw):
    with pytest.raises(DecodeError) as err:
        SampleCodec(LABELS).decode(raw)
    assert err.value.reason == 'malformed'
    with pytest.raises(DecodeError) as err:
        peek_header(raw)
    assert err.value.reason == 'malformed'


def test_every_truncation_of_a_good_message_is_refused_not_crashing():
    samples = SampleCodec(LABELS)
    raw = samples.sender('agent_1').encode(_sample(), 0.07)
    for cut in range(len(raw)):  # the empty velocity and effort included (rclpy needs them)
        with pytest.raises(DecodeError) as err:
            samples.decode(raw[:cut])
        assert err.value.reason == 'malformed', cut


def test_a_decode_error_is_a_value_error_with_a_stable_reason():
    err = DecodeError('malformed', 'does not deserialize as a JointState')
    assert isinstance(err, ValueError) and err.reason == 'malformed'
    assert str(err) == 'malformed: does not deserialize as a JointState'
    assert str(DecodeError('wrong_length')) == 'wrong_length'
    with pytest.raises(ValueError, match='unknown decode reason'):
        DecodeError('something the counters have never seen')
    # The keys the followers' statistics have always had are reasons still.
    assert {'malformed', 'wrong_length', 'non_finite', 'out_of_range', 'run_id'} <= \
        DECODE_REASONS


# --- headers and tick completions -----------------------------------------------------------


def test_a_header_reads_as_rclpy_reads_it_in_either_byte_order():
    raw = encode_tick_done(done_frame([3, 4, 5]), 12 * 10_000_000)
    msg = deserialize_message(raw, Header)  # what rclpy makes of our bytes
    assert (msg.frame_id, msg.stamp.sec, msg.stamp.nanosec) == ('3,4,5', 0, 120_000_000)
    assert peek_header(raw) == (120_000_000, '3,4,5')
    be = CDR_BE + struct.pack('>iII', 2, 5, 6) + b'3,4,5\x00'
    msg = deserialize_message(be, Header)
    assert peek_header(be) == (msg.stamp.sec * 10 ** 9 + msg.stamp.nanosec, msg.frame_id) \
        == (2_000_000_005, '3,4,5')
    # The header of a sample: its stamp and frame, as the sample decoder reads them.
    sample = SampleCodec(LABELS).sender('r1/agent_3').encode(_sample(), 0.07)
    got = SampleCodec(LABELS).decode(sample)
    assert peek_header(sample) == (got.stamp_ns, got.frame)


@pytest.mark.parametrize('raw', [
    CDR_LE + struct.pack('<iII', -1, 0, 2) + b'1\x00',            # before 1970
    CDR_LE + struct.pack('<iII', 1, 10 ** 9, 2) + b'1\x00',       # a nanosecond field >= 1 s
    CDR_LE + struct.pack('<iII', 1, 0, 0),                        # no string at all
    CDR_LE + struct.pack('<iII', 1, 0, 9) + b'1\x00',             # longer than the bytes
    CDR_LE + struct.pack('<iII', 1, 0, 3) + b'\xff\xfe\x00',      # no UTF-8
])
def test_a_header_out_of_range_is_malformed(raw):
    with pytest.raises(DecodeError) as err:
        peek_header(raw)
    assert err.value.reason == 'malformed'


def test_tick_completion_frames_are_agent_lists_or_malformed():
    assert parse_done_frame('3,4,5', 30) == (3, 4, 5)
    for bad in ['', '0', '31', '3,3', '3,,4', '-1', ' 3', '\u00b2', '1' * 7, ','.join(
            str(i) for i in range(1, 32))]:
        with pytest.raises(DecodeError) as err:
            parse_done_frame(bad, 30)
        assert err.value.reason == 'malformed', bad


# --- link states ------------------------------------------------------------------------------


ARCS = np.array([[0, 1], [1, 2], [2, 3]])
ARC_NAMES = ['0->1', '1->2', '2->3']


def _links_msg(position, sec, frame=LINKS_FRAME, names=ARC_NAMES):
    msg = JointState()
    msg.header.frame_id = frame
    msg.name = names
    msg.position = position
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, 250_000_000
    return msg


LINK_CASES = [
    ([1.0, 0.0, 1.0], 3, None), ([float('nan'), 1.0, 1.0], 3, 'not_up_or_down'),
    ([7.0, 1.0, 1.0], 3, 'not_up_or_down'), ([0.5, 1.0, 1.0], 3, 'not_up_or_down'),
    ([1.0, 1.0, 1.0], -2, 'negative_time'),
]


@pytest.mark.parametrize('position, sec, reason', LINK_CASES)
def test_link_states_hold_zeros_and_ones_at_a_time_not_negative(position, sec, reason):
    # A NaN read as "down" (NaN > 0.5 is False): a malformed message took links down.
    msg = _links_msg(position, sec)
    if reason is None:
        t, live = msg_to_links(msg, ARCS)
        assert t == 3.25 and live.tolist() == [True, False, True]
    else:
        with pytest.raises(DecodeError) as err:
            msg_to_links(msg, ARCS)
        assert err.value.reason == reason


@pytest.mark.parametrize('position, sec, reason', LINK_CASES)
def test_the_link_state_fast_path_reads_what_rclpy_reads(position, sec, reason):
    # The same state and the same refusals as msg_to_links on the deserialized message: the
    # injector's layout (the fast path), and rclpy's bytes of it and of another frame.
    links = LinkStateCodec(ARCS)
    ours = bytearray(links.encode(np.ones(len(ARCS), dtype=bool), 3.25))
    struct.pack_into('<i', ours, 4, sec)
    struct.pack_into(f'<{len(ARCS)}d', ours, len(ours) - 8 - 8 * len(ARCS), *position)
    ours = bytes(ours)
    assert repr(deserialize_message(ours, JointState)) == repr(_links_msg(position, sec))
    cases = [(ours, [links.fast, links.decode, links.deserialize])] + [
        (serialize_message(_links_msg(position, sec, frame)), [links.decode, links.deserialize])
        for frame in (LINKS_FRAME, 'elsewhere')]
    want = (None if reason else msg_to_links(_links_msg(position, sec), ARCS))
    for raw, paths in cases:
        for path in paths:
            if reason is None:
                t, live = path(raw)[:2]
                assert (t, live.tolist()) == (want[0], want[1].tolist()) == \
                    (3.25, [True, False, True])
            else:
                with pytest.raises(DecodeError) as err:
                    path(raw)
                assert err.value.reason == reason


def test_link_states_of_another_topology_or_garbage_are_refused():
    links = LinkStateCodec(np.array([[0, 1], [1, 2]]))
    msg = links_to_msg(type('S', (), {'arcs': np.array([[0, 1], [2, 1]])})(),
                       np.array([True, True]), 1.0)
    for raw, reason in [(serialize_message(msg), 'wrong_topology'), (b'', 'malformed'),
                        (b'\x00\x01\x00\x00', 'malformed'), (bytes(range(40)), 'malformed'),
                        (links.encode(np.array([True, True]), 1.0)[:-4], 'malformed')]:
        with pytest.raises(DecodeError) as err:
            links.decode(raw)
        assert err.value.reason == reason, raw


def test_the_injectors_link_states_are_the_message_and_read_without_deserializing(
        monkeypatch):
    schedule = type('S', (), {'arcs': ARCS})()
    raw = LinkStateCodec(ARCS).encode(np.array([False, True, True]), 0.5)
    want = links_to_msg(schedule, np.array([False, True, True]), 0.5)
    assert deserialize_message(raw, JointState) == want

    def refuse(*_):
        raise AssertionError('took the slow path')
    monkeypatch.setattr(cdr, 'deserialize_message', refuse)
    t, live = LinkStateCodec(ARCS).decode(raw)
    assert t == 0.5 and live.tolist() == [False, True, True]


@pytest.mark.parametrize('value, sec, reason', [
    (float('nan'), 1, 'not_up_or_down'), (7.0, 1, 'not_up_or_down'),
    (1.0, -1, 'negative_time')])
def test_link_state_bytes_in_the_injectors_layout_are_range_checked(value, sec, reason):
    links = LinkStateCodec(ARCS)
    raw = bytearray(links.encode(np.array([True, True, True]), 1.0))
    struct.pack_into('<d', raw, len(raw) - 8 - 8 * len(ARCS), value)  # the first arc
    struct.pack_into('<i', raw, 4, sec)
    for path in (links.fast, links.decode, links.deserialize):
        with pytest.raises(DecodeError) as err:
            path(bytes(raw))
        assert err.value.reason == reason


@pytest.mark.parametrize('until', [0.75, float('inf')])
def test_a_link_state_says_until_when_it_holds(until, monkeypatch):
    # effort[0]: the next change's time (inf after the last), read the same both ways.
    schedule = type('S', (), {'arcs': ARCS})()
    live = np.array([False, True, True])
    links = LinkStateCodec(ARCS)
    raw = links.encode(live, 0.5, until)
    want = links_to_msg(schedule, live, 0.5, until)
    assert deserialize_message(raw, JointState) == want and list(want.effort) == [until]
    for got in (links.deserialize(raw), links.decode_state(serialize_message(want))):
        assert (got[0], got[1].tolist(), got[2]) == (0.5, live.tolist(), until)
    assert links.decode_state(links.encode(live, 0.5))[2] is None  # it does not say

    def refuse(*_):
        raise AssertionError('took the slow path')
    monkeypatch.setattr(cdr, 'deserialize_message', refuse)
    got = links.decode_state(raw)
    assert (got[0], got[1].tolist(), got[2]) == (0.5, live.tolist(), until)
    assert links.decode(raw)[0] == 0.5


@pytest.mark.parametrize('effort, reason', [
    ([float('nan')], 'out_of_range'), ([3.25], 'out_of_range'), ([1.0], 'out_of_range'),
    ([4.0, 5.0], 'wrong_length')])
def test_a_link_state_that_holds_until_before_its_time_is_refused(effort, reason):
    links = LinkStateCodec(ARCS)
    msg = _links_msg([1.0, 0.0, 1.0], 3)
    msg.effort = effort
    paths = [(serialize_message(msg), (links.decode_state, links.deserialize))]
    if len(effort) == 1:
        paths.append((links.encode(np.array([True, False, True]), 3.25, effort[0]),
                      (links.fast, links.decode_state, links.deserialize)))
    for raw, fns in paths:
        for fn in fns:
            with pytest.raises(DecodeError) as err:
                fn(raw)
            assert err.value.reason == reason


@pytest.mark.parametrize('until', [None, 2.0])
def test_the_link_fast_path_agrees_with_rclpy_on_every_mutation(until):
    links = LinkStateCodec(ARCS, 'r1')
    good = links.encode(np.array([True, False, True]), 1.5, until)

    def outcome(fn, raw):
        try:
            got = fn(raw)
        except DecodeError as err:
            return ('refused', err.reason)
        return None if got is None else (repr(got[0]), got[1].tolist(), repr(got[2]))
    checked = 0
    for at in range(len(good)):
        for value in (0, 0x3f, 0xff):
            raw = bytearray(good)
            raw[at] = value
            fast = outcome(links.fast, bytes(raw))
            if fast is not None:
                assert fast == outcome(links.deserialize, bytes(raw)), at
                checked += 1
            assert outcome(links.decode_state, bytes(raw)) in (
                fast, outcome(links.deserialize, bytes(raw)), ('refused', 'run_id'))
    assert checked > 100


# --- topics --------------------------------------------------------------------------------


def test_the_topic_tables_name_every_topic_and_every_field():
    from pathlib import Path

    from mas_sync_ros.core.plants import manipulator, motor
    from mas_sync_ros.nodes import monitor
    doc = (Path(__file__).resolve().parents[2] / 'docs' / 'distributed.md').read_text()
    section = doc.split('## Topics and their fields', 1)[1].split('\n## ', 1)[0]
    names = [v for k, v in vars(topics).items() if k.startswith('TOPIC_')]
    names += [monitor.TOPIC_AGENTS, monitor.TOPIC_UNREACHABLE]
    for topic in names:
        shown = topic if topic.startswith('/') else f'/agent_XX/{topic}'
        assert f'| `{shown}` |' in section, topic
    for name in EXTRA_FIELDS + manipulator().state_labels + motor().state_labels:
        assert f'`{name}`' in section, name


def test_the_monitors_link_reader_keeps_the_states_it_lags_behind():
    # At 1000 agents about 1000 link states come per sim second and the monitor lagged up to
    # 1.9 s: a 200-deep reader overwrote states before it took them, and its
    # true-reachability column differed from the simulation's at 25 of 41 records.
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    qos = topics.MONITOR_LINKS_QOS
    assert qos.depth >= 10_000 > 5 * topics.LINKS_DEPTH
    # Compatible with the injector's writer (and a late monitor still gets its history).
    assert qos.reliability == topics.LINKS_QOS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.durability == topics.LINKS_QOS.durability == DurabilityPolicy.TRANSIENT_LOCAL


def test_nan_gains_and_stamps_pass_as_they_are():
    # The gain of a fixed-gain law and a void announcement stamp are NaN on the wire.
    samples = SampleCodec(LABELS)
    s = Sample(3, np.zeros(4), stamp=float('nan'), hops=-1)
    raw = samples.sender('agent_1').encode(s, 0.03)
    for path in (samples.fast, samples.deserialize, samples.sender('agent_1').match):
        got = path(raw)
        assert math.isnan(got.gain) and math.isnan(got.sample.stamp) and got.sample.hops == -1
