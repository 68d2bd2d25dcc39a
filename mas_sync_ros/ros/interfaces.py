"""Topic names, QoS profiles and message <-> core conversions (standard messages only)."""

from __future__ import annotations

from array import array
import struct
from typing import Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from ..core.agent import Sample
from ..core.digest import sha256
from ..core.links import LinkSchedule
from ..status import Diagnostic

#: Global topics (absolute); per-agent topics are relative to the agent's namespace.
TOPIC_CLOCK = '/clock'
TOPIC_LINKS = '/links'
TOPIC_LEADER_STATE = '/leader/state'
TOPIC_STATE = 'state'
#: An agent's samples of the recorded ticks (every ``record_period``), for the monitor: the
#: same messages as on ``state``, so the monitor neither takes nor is sent the others.
TOPIC_RECORD = 'record'
#: Per tick and follower process, once all its agents have published their samples of the
#: tick (std_msgs/Header: stamp = the tick's time, frame_id = the agent ids, comma-separated):
#: what the lockstep clock waits for, one message per process instead of one per agent.
TOPIC_TICK_DONE = '/tick_done'
#: Observer scenarios: the leader's output ``y0 = C x0``, published only under the namespace
#: of each agent that measures it (the pinned agents); ``/leader/state`` then carries the
#: external system's true state for the monitor and the clock only.
TOPIC_MEASUREMENT = 'measurement'
#: Start-up barrier: each node publishes its fully qualified name here once its own readers
#: and writers have matched the endpoints the run needs (std_msgs/String).
TOPIC_READY = '/ready'
#: The run's configuration as the clock loaded it (std_msgs/String, JSON,
#: :func:`~mas_sync_ros.core.runconfig.encode_announcement`): every other node compares its
#: own with it and refuses to run on another one.
TOPIC_RUN_CONFIG = '/run_config'
#: Every other node's configuration, for the clock (same format).
TOPIC_NODE_CONFIG = '/run_config/nodes'
#: The monitor's statuses of the run and of each agent (diagnostic_msgs/DiagnosticArray),
#: what rqt_runtime_monitor and Foxglove's diagnostics panel read.
TOPIC_DIAGNOSTICS = '/diagnostics'


def _latched(depth: Optional[int]) -> QoSProfile:
    """Reliable, transient-local QoS keeping ``depth`` samples (None: all)."""
    history = HistoryPolicy.KEEP_ALL if depth is None else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=depth or 0,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: Samples: reliable, and transient-local with a short history so a subscriber that matches
#: a little late (start-up, restart) still gets the recent ticks.
STATE_QOS = _latched(20)
#: The followers' readers of samples: the same, and a deep history, so that a writer that
#: floods an agent's topic (a keyless topic: every writer's samples share one history) does
#: not push the agent's own sample out before it is taken (a 20-deep one lost it under a
#: 5,000 message/s flood).
STATE_READER_QOS = _latched(1000)
#: What the monitor hears: the lockstep clock does not wait for the monitor, so under load it
#: may fall many ticks behind; a deep reader history keeps every sample until it is taken.
MONITOR_QOS = _latched(2000)
#: Readiness: one message per node, kept by its writer for a clock that matches late.
READY_QOS = _latched(1)
#: The clock's reader of readiness: every node's message must be kept until taken (a
#: depth-1 reader of a keyless topic keeps one sample for *all* writers and lost 25 of 34).
READY_READER_QOS = _latched(None)
#: Configurations: the clock's announcement is kept for nodes that start later; the clock's
#: reader of the nodes' keeps every node's (one keyless topic, many writers).
RUN_CONFIG_QOS = _latched(1)
NODE_CONFIG_READER_QOS = _latched(None)
#: Link states kept by the writer (and each reader) of ``/links``.
LINKS_DEPTH = 200
#: Link states are published ahead of their effective time; late joiners need the recent
#: and the announced future ones (the injector keeps fewer than LINKS_DEPTH ahead).
LINKS_QOS = _latched(LINKS_DEPTH)
#: The monitor's reader of ``/links``: the lockstep clock does not wait for the monitor, so
#: under load it takes the link states long after they came, and a reader keeping 200
#: overwrote those it had not taken yet: at 1000 agents (about 1000 states per sim second, the
#: monitor 1.9 s of sim time behind at most) its true-reachability column differed from the
#: simulation's at 25 of 41 records.  Link states it holds unread cost their size (25 kB
#: each at 1375 arcs) only while it lags.
MONITOR_LINKS_QOS = _latched(10_000)
#: The clock: reliable, and transient-local so that a subscriber matching just after a tick
#: was published (start-up, a restarted follower) still gets the current time.
CLOCK_QOS = _latched(1)
#: Readers of the clock keep more than one tick: with depth 1 a second message arriving before
#: the first is taken replaces it, and a stray writer's rejected tick then ate a real one
#: (a follower waited 3 s for a lockstep tick it had lost).
CLOCK_READER_QOS = _latched(10)
#: Diagnostics: reliable and volatile, a short history, as ``diagnostic_updater`` publishes
#: (a reliable writer also serves best-effort readers).
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: Tick completions: reliable; volatile, since only the current tick's matter.  One keyless
#: topic written by every follower process: the reader's history holds the samples of all
#: writers together, so it is deep.
TICK_DONE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
TICK_DONE_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                  reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.VOLATILE)

#: Extra named fields of a sample message after the plant's state labels.
FIELD_STAMP = 'announce.stamp'
FIELD_HOPS = 'announce.hops'
FIELD_GAIN = 'gain'
FIELD_TICK = 'tick'
#: The sender's count of ticks so far at which one of its live inputs was late or absent
#: (skipped ticks included): the monitor sums them into the run's lateness figures.
FIELD_LATE = 'late_ticks'
EXTRA_FIELDS = (FIELD_STAMP, FIELD_HOPS, FIELD_GAIN, FIELD_TICK, FIELD_LATE)
_N_EXTRA = len(EXTRA_FIELDS)
#: Largest tick, hop count and late count a message may carry: integers carried as floats
#: stay exact below 2**53, and anything larger would overflow the core's int64 arithmetic.
MAX_MESSAGE_INT = 2 ** 53
#: Largest magnitude of a state value accepted, the simulator's divergence limit: a finite
#: 1e308 would overflow the first arithmetic done with it.
MAX_STATE_MAGNITUDE = 1e100
LEADER_FRAME = 'leader'
#: Frame of the fault injector's link-state messages.
LINKS_FRAME = 'links'
NANOSECONDS_PER_SECOND = 1_000_000_000
#: Nodes report the foreign writers they see here (std_msgs/String, JSON
#: ``{"node", "run_id", "foreign": {topic: [writer, ...]}, "messages": {topic: {kind: n}}}``):
#: the monitor puts the union into ``summary.json``, also for nodes on other hosts.
TOPIC_FOREIGN_WRITERS = '/foreign_writers'
#: Each node's report is kept by its writer (a monitor that matches late gets it); the
#: monitor's reader keeps every node's (one keyless topic, many writers).
FOREIGN_QOS = _latched(1)
FOREIGN_READER_QOS = _latched(None)


# --- a run's identity in its messages ---------------------------------------------------------
#
# With a run id (the ``run_id`` parameter, drawn by the spawner), every frame id a run writes
# is ``<run_id>/<frame>`` (the tf-prefix form: ``r3f9c01d2a4b6e8f0/agent_3``), and a /ready
# report ``<run_id>/<node name>``; rosgraph_msgs/Clock has no field but the time, so a clock
# tick carries :func:`clock_tag` of the run id as nanoseconds beyond the tick's time (below
# one microsecond: every reader's tick is unchanged).  A message without the run's id is
# dropped before it reaches a core and counted.  Without a run id (nodes started by hand with
# plain ``-p``) frames are bare, the clock untagged, and the check is off.

#: Separator between the run id and the frame.
RUN_ID_SEPARATOR = '/'
#: Clock tags are ``1 .. CLOCK_TAG_SPAN_NS - 1`` nanoseconds (0: no run id).
CLOCK_TAG_SPAN_NS = 1000


def run_frame(frame: str, run_id: str) -> str:
    """Return the frame id ``frame`` as a run with ``run_id`` writes it (bare without one)."""
    return f'{run_id}{RUN_ID_SEPARATOR}{frame}' if run_id else frame


def base_frame(frame: str, run_id: str) -> Optional[str]:
    """Return the frame of a run's message without its run id; None if not this run's."""
    if not run_id:
        return frame
    n = len(run_id)
    if len(frame) > n + 1 and frame[n] == RUN_ID_SEPARATOR and frame.startswith(run_id):
        return frame[n + 1:]
    return None


def clock_tag(run_id: str) -> int:
    """Nanoseconds a run's clock ticks carry beyond the tick's time (0 without a run id)."""
    if not run_id:
        return 0
    digest = int(sha256(run_id.encode()).hexdigest()[:8], 16)
    return 1 + digest % (CLOCK_TAG_SPAN_NS - 1)


def tick_stamp(tick: int, h: float, tag: int = 0) -> Time:
    """Return the clock's stamp of ``tick`` (period ``h`` [s]) with the run's ``tag`` [ns]."""
    sec, nanosec = _split_time(tick * h)
    return Time(sec=sec + (nanosec + tag) // NANOSECONDS_PER_SECOND,
                nanosec=(nanosec + tag) % NANOSECONDS_PER_SECOND)


def stamp_tick(stamp: Time, h: float, tag: int = 0) -> Optional[int]:
    """
    Return the tick of a clock stamp (:func:`tick_stamp`); None if it lacks ``tag``.

    Without a tag (no run id) any stamp is rounded to its nearest tick, as before run ids.
    """
    if not tag:
        return int(round(from_time(stamp) / h))
    ns = stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec - tag
    tick = int(round(ns / (h * NANOSECONDS_PER_SECOND)))
    sec, nanosec = _split_time(tick * h)
    return tick if ns == sec * NANOSECONDS_PER_SECOND + nanosec else None


def agent_namespace(agent_id: int) -> str:
    """Namespace of agent ``agent_id``: ``/agent_07`` (two digits at least)."""
    return f'/agent_{agent_id:02d}'


def agent_state_topic(agent_id: int) -> str:
    """Absolute state topic of agent ``agent_id``."""
    return f'{agent_namespace(agent_id)}/{TOPIC_STATE}'


def agent_record_topic(agent_id: int) -> str:
    """Absolute record topic of an agent (what the monitor subscribes to)."""
    return f'{agent_namespace(agent_id)}/{TOPIC_RECORD}'


def agent_measurement_topic(agent_id: int) -> str:
    """Absolute measurement topic of agent ``agent_id`` (observer scenarios)."""
    return f'{agent_namespace(agent_id)}/{TOPIC_MEASUREMENT}'


def output_labels(C: np.ndarray, state_labels: Sequence[str]) -> Tuple[str, ...]:
    """
    Names of the outputs ``y = C x``: a row picking one state is named after it.

    Any other row is ``y[k]``; the names label the measurement messages.
    """
    names = []
    for k, row in enumerate(np.atleast_2d(np.asarray(C, dtype=float))):
        hit = np.flatnonzero(row)
        if len(hit) == 1 and row[hit[0]] == 1.0:
            names.append(state_labels[int(hit[0])])
        else:
            names.append(f'y[{k}]')
    return tuple(names)


def _split_time(t: float) -> Tuple[int, int]:
    """Seconds -> ``(sec, nanosec)``, rounded to the nanosecond."""
    return divmod(int(round(t * NANOSECONDS_PER_SECOND)), NANOSECONDS_PER_SECOND)


def _join_time(sec: int, nanosec: int) -> float:
    """``(sec, nanosec)`` -> seconds."""
    return sec + nanosec * 1e-9


def to_time(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    sec, nanosec = _split_time(t)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return _join_time(stamp.sec, stamp.nanosec)


def diagnostics_to_msg(statuses: Sequence[Diagnostic], stamp: Time) -> DiagnosticArray:
    """Convert the statuses of :func:`mas_sync_ros.status.run_diagnostics` to a message."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [DiagnosticStatus(level=bytes([d.level]), name=d.name, message=d.message,
                                   hardware_id=d.hardware_id,
                                   values=[KeyValue(key=k, value=v) for k, v in d.values])
                  for d in statuses]
    return msg


def sample_to_msg(frame: str, sample: Sample, t: float, labels: Sequence[str],
                  gain: float = float('nan'), late_ticks: int = 0) -> JointState:
    """Convert a sample to a JointState: state labels, announcement, gain, tick, late count."""
    msg = JointState()
    msg.header.stamp = to_time(t)
    msg.header.frame_id = frame
    msg.name = list(labels) + list(EXTRA_FIELDS)
    values = array('d', sample.x.tolist())
    values.extend((float(sample.stamp), float(sample.hops), float(gain), float(sample.tick),
                   float(late_ticks)))
    msg.position = values
    return msg


def _whole(value: float, lo: int) -> bool:
    """Whether ``value`` is an integer in ``lo .. MAX_MESSAGE_INT``."""
    return lo <= value <= MAX_MESSAGE_INT and value == int(value)


def msg_to_sample(msg: JointState, n_state: int) -> Tuple[str, Sample, float, int]:
    """
    Parse a sample message; return ``(frame, sample, gain, late_ticks)``.

    Every field is range-checked here, before anything reaches the core: the tick, the hop
    count and the late count are integers (tick >= 0, hops >= -1, late >= 0) below
    :data:`MAX_MESSAGE_INT`, the state values are finite with magnitude at most
    :data:`MAX_STATE_MAGNITUDE`.  (The core checks the announcement stamp against the tick.)

    Raises
    ------
    ValueError
        With a short reason: ``wrong_length`` if the message does not hold ``n_state``
        values and the extra fields, ``malformed`` if the names or an integer field are
        wrong, ``non_finite`` or ``out_of_range`` for the state values.

    """
    position = msg.position
    if len(position) != n_state + _N_EXTRA or len(msg.name) != len(position):
        raise ValueError('wrong_length')
    if list(msg.name[n_state:]) != list(EXTRA_FIELDS):
        raise ValueError('malformed')
    return (msg.header.frame_id, *_checked(position, n_state))


# --- the wire format of sample messages -------------------------------------------------------
#
# Nodes publish and take sample messages as serialized CDR (``Publisher.publish(bytes)``,
# ``create_subscription(..., raw=True)``): building and parsing a JointState object cost more
# Python time per message than everything else a follower does with it (measured: 44 us to
# deserialize, 31 us to validate, 15 us to build, 69 us to serialize one message).  The layout
# is fixed by the message definition and by XCDR1 (OMG DDS-XTypes 7.4.2): a 4-byte
# encapsulation header, then std_msgs/Header (int32 sec, uint32 nanosec, string frame_id),
# string[] name, float64[] position, velocity, effort; strings are a uint32 length counting
# the NUL, sequences a uint32 count, every primitive aligned to its size from the end of the
# encapsulation header.  test_interfaces.py checks both directions against rclpy's own
# (de)serialization.

#: Encapsulation headers: plain CDR, little or big endian (the options bytes are zero).
CDR_LE = b'\x00\x01\x00\x00'
CDR_BE = b'\x00\x00\x00\x00'
_HEADER_BYTES = 4
_U32 = struct.Struct('<I')
#: std_msgs/Header's stamp: int32 sec, uint32 nanosec.
_STAMP = struct.Struct('<iI')
#: JointState's velocity and effort, always empty: two zero counts.
_EMPTY_SEQUENCES = bytes(8)


def _pad(n: int, align: int) -> int:
    """Return the padding after ``n`` bytes of payload to the next multiple of ``align``."""
    return -n % align


def _cdr_string(text: str, body: bytearray) -> None:
    data = text.encode() + b'\x00'
    body += b'\x00' * _pad(len(body), 4)
    body += struct.pack('<I', len(data)) + data


def encode_names(labels: Sequence[str]) -> bytes:
    """CDR of the ``name`` field of a sample message, as it follows an aligned header."""
    body = bytearray(struct.pack('<I', len(labels) + _N_EXTRA))
    for name in list(labels) + list(EXTRA_FIELDS):
        _cdr_string(name, body)
    return bytes(body)


class SampleEncoder:
    """
    Serializer of one sender's sample messages (the :func:`sample_to_msg` message) as CDR.

    Between the stamp and the values everything is the same in every message of a sender
    (its frame, the names, the paddings, the count): those bytes are laid out once here.
    ``names`` is :func:`encode_names` of the state labels.
    """

    def __init__(self, frame: str, names: bytes, n_state: int) -> None:
        count = n_state + _N_EXTRA
        body = bytearray(_STAMP.pack(0, 0))
        _cdr_string(frame, body)
        body += b'\x00' * _pad(len(body), 4)
        body += names
        body += b'\x00' * _pad(len(body), 4)
        body += _U32.pack(count)
        body += b'\x00' * _pad(len(body), 8)
        self._middle = bytes(body[_STAMP.size:])
        self._values = struct.Struct(f'<{count}d')
        self._n = n_state

    def encode(self, sample: Sample, t: float, gain: float = float('nan'),
               late_ticks: int = 0) -> bytes:
        """Return the serialized message of ``sample`` stamped ``t`` [s]."""
        x = np.asarray(sample.x, dtype=float)
        if x.shape != (self._n,):
            raise ValueError(f'a sample of this sender has {self._n} values, not {len(x)}')
        return b''.join((CDR_LE, _STAMP.pack(*_split_time(t)), self._middle, self._values.pack(
            *x.tolist(), float(sample.stamp), float(sample.hops), float(gain),
            float(sample.tick), float(late_ticks)), _EMPTY_SEQUENCES))


class SampleDecoder:
    """
    Parser of one expected sender's sample messages, the layout :class:`SampleEncoder` writes.

    A message of that layout (little endian, the sender's frame and ``names`` byte for byte,
    ``n_state + 5`` values, its exact length) is read at fixed offsets with one ``struct``
    call: no cursor, no frame string, no label comparison.  Its frame is then known to be
    ``frame`` (the run id included).  :meth:`decode` returns None for anything else; the
    caller then parses it with :func:`decode_sample`, which gives the reason of a refusal.
    The monitor hears one message per agent and recorded tick, a thousand per record at
    1000 agents: the general parser was most of its cost per message.
    """

    __slots__ = ('_middle', '_values', '_at', '_size', '_n')

    def __init__(self, frame: str, names: bytes, n_state: int) -> None:
        encoder = SampleEncoder(frame, names, n_state)
        self._middle = encoder._middle
        self._values = encoder._values
        self._at = _HEADER_BYTES + _STAMP.size + len(self._middle)
        self._size = self._at + self._values.size + len(_EMPTY_SEQUENCES)
        self._n = n_state

    def decode(self, raw: bytes) -> Optional[Tuple[int, Sample, float, int]]:
        """
        Return ``(stamp [ns], sample, gain, late_ticks)``, or None for another layout.

        Raises
        ------
        ValueError
            The reasons of :func:`decode_sample` for values out of range in this layout.

        """
        if len(raw) != self._size or raw[:2] != CDR_LE[:2] or \
                not raw.startswith(self._middle, _HEADER_BYTES + _STAMP.size):
            return None
        sec, nanosec = _STAMP.unpack_from(raw, _HEADER_BYTES)
        if sec < 0 or nanosec >= NANOSECONDS_PER_SECOND:
            return None  # the general parser refuses it with its reason
        sample, gain, late = _checked(self._values.unpack_from(raw, self._at), self._n)
        return sec * NANOSECONDS_PER_SECOND + nanosec, sample, gain, late


def encode_sample(frame: str, sample: Sample, t: float, names: bytes, gain: float = float('nan'),
                  late_ticks: int = 0) -> bytes:
    """
    Serialize a sample message (the :func:`sample_to_msg` message) as little-endian CDR.

    One message; a node that sends many holds a :class:`SampleEncoder` per sender.
    """
    return SampleEncoder(frame, names, len(sample.x)).encode(sample, t, gain, late_ticks)


def done_frame(agent_ids: Sequence[int]) -> str:
    """``frame_id`` of a tick completion: the process's agent ids, comma-separated."""
    return ','.join(str(int(a)) for a in agent_ids)


def encode_tick_done(frame: str, tick_ns: int) -> bytes:
    """Serialize a tick completion (std_msgs/Header) for the tick at ``tick_ns`` [ns]."""
    sec, nanosec = divmod(int(tick_ns), NANOSECONDS_PER_SECOND)
    body = bytearray(struct.pack('<iI', sec, nanosec))
    _cdr_string(frame, body)
    return CDR_LE + bytes(body)


def parse_done_frame(frame: str, n_agents: int) -> Tuple[int, ...]:
    """
    Agent ids of a tick completion's ``frame_id``.

    Raises
    ------
    ValueError
        ``malformed`` unless it is a comma-separated list of distinct ids in 1..n_agents.

    """
    parts = frame.split(',')
    if not frame or len(parts) > n_agents or not all(
            p.isascii() and p.isdigit() and len(p) <= 6 for p in parts):
        raise ValueError('malformed')
    ids = tuple(int(p) for p in parts)
    if len(set(ids)) != len(ids) or not all(1 <= i <= n_agents for i in ids):
        raise ValueError('malformed')
    return ids


class _Reader:
    """Cursor over a CDR body (after the encapsulation header)."""

    __slots__ = ('buf', 'pos', 'end')

    def __init__(self, buf: bytes) -> None:
        if len(buf) < _HEADER_BYTES + 8:
            raise ValueError('malformed')
        head = buf[:_HEADER_BYTES]
        if head[:2] == CDR_LE[:2]:
            self.end = '<'
        elif head[:2] == CDR_BE[:2]:
            self.end = '>'
        else:
            raise ValueError('malformed')
        self.buf = buf
        self.pos = _HEADER_BYTES

    def uint(self, fmt: str = 'I', size: int = 4) -> int:
        self.pos += _pad(self.pos - _HEADER_BYTES, size)
        (value,) = struct.unpack_from(self.end + fmt, self.buf, self.pos)
        self.pos += size
        return value

    def string(self) -> str:
        n = self.uint()
        if n < 1 or self.pos + n > len(self.buf):
            raise ValueError('malformed')
        data = self.buf[self.pos:self.pos + n - 1]
        self.pos += n
        return data.decode()

    def doubles(self) -> np.ndarray:
        n = self.uint()
        self.pos += _pad(self.pos - _HEADER_BYTES, 8)
        if self.pos + 8 * n > len(self.buf):
            raise ValueError('malformed')
        values = np.frombuffer(self.buf, dtype=self.end + 'f8', count=n, offset=self.pos)
        self.pos += 8 * n
        return values


def peek_header(raw: bytes) -> Tuple[int, str]:
    """
    Return ``(stamp [ns], frame_id)`` of a serialized message that starts with a Header.

    Raises
    ------
    ValueError
        ``malformed`` if the bytes do not hold a header.

    """
    try:
        r = _Reader(raw)
        sec = r.uint('i')
        nanosec = r.uint()
        frame = r.string()
    except (struct.error, UnicodeDecodeError, ValueError):
        raise ValueError('malformed') from None
    if sec < 0 or nanosec >= NANOSECONDS_PER_SECOND:
        raise ValueError('malformed')
    return sec * NANOSECONDS_PER_SECOND + nanosec, frame


def peek_frame(raw: bytes) -> Optional[str]:
    """Return the ``frame_id`` of a serialized message that starts with a Header, or None."""
    try:
        return peek_header(raw)[1]
    except ValueError:
        return None


def decode_sample(raw: bytes, n_state: int,
                  names: Optional[bytes] = None) -> Tuple[str, Sample, float, int]:
    """
    Parse a serialized sample message: what :func:`msg_to_sample` does for a JointState.

    ``names`` (:func:`encode_names` of the expected labels) checks the labels too: a sample
    whose state is named differently is ``malformed``.  The same range checks and reasons
    as :func:`msg_to_sample`.
    """
    if names is not None and raw[:2] == CDR_LE[:2]:
        fast = _decode_le(raw, n_state, names)
        if fast is not None:
            return fast
    try:
        r = _Reader(raw)
        r.uint('i')
        r.uint()
        frame = r.string()
        r.pos += _pad(r.pos - _HEADER_BYTES, 4)
        if names is not None and r.end == '<' and raw.startswith(names, r.pos):
            # The expected labels, byte for byte: no need to read them one by one.
            r.pos += len(names)
            count, extra_ok = n_state + _N_EXTRA, True
        else:
            count = r.uint()
            if count > len(raw):
                raise ValueError('malformed')
            labels = [r.string() for _ in range(count)]
            extra_ok = labels[n_state:] == list(EXTRA_FIELDS)
        position = r.doubles()
    except (struct.error, UnicodeDecodeError):
        raise ValueError('malformed') from None
    if len(position) != n_state + _N_EXTRA or count != len(position):
        raise ValueError('wrong_length')
    if not extra_ok:
        raise ValueError('malformed')
    return (frame, *_checked(position, n_state))


def _decode_le(raw: bytes, n_state: int, names: bytes):
    """
    :func:`decode_sample` for the layout a node of this package writes, or None.

    Little endian, the expected labels byte for byte and ``n_state + 5`` values: fixed
    offsets and one ``struct`` call, no per-field cursor.  Anything else (None) goes through
    the general parser, which gives the reason.
    """
    try:
        flen = _U32.unpack_from(raw, 12)[0]
        pos = 16 + flen
        pos += _pad(pos - _HEADER_BYTES, 4)
        if flen < 1 or not raw.startswith(names, pos):
            return None
        pos += len(names)
        pos += _pad(pos - _HEADER_BYTES, 4)
        count = n_state + _N_EXTRA
        if _U32.unpack_from(raw, pos)[0] != count:
            return None
        pos += 4
        pos += _pad(pos - _HEADER_BYTES, 8)
        values = struct.unpack_from(f'<{count}d', raw, pos)
        frame = raw[16:16 + flen - 1].decode()
    except (struct.error, UnicodeDecodeError):
        return None
    return (frame, *_checked(values, n_state))


def _checked(position, n_state: int) -> Tuple[Sample, float, int]:
    stamp, hops, gain, tick, late = (float(v) for v in position[n_state:])
    if not (_whole(tick, 0) and _whole(hops, -1) and _whole(late, 0)):
        raise ValueError('malformed')
    state = [float(v) for v in position[:n_state]]
    for v in state:
        # NaN fails both comparisons; +-inf and overflow-prone magnitudes the second.
        if not -MAX_STATE_MAGNITUDE <= v <= MAX_STATE_MAGNITUDE:
            raise ValueError('non_finite' if v != v or abs(v) == float('inf')
                             else 'out_of_range')
    x = np.array(state, dtype=float)
    return Sample(tick=int(tick), x=x, stamp=stamp, hops=int(hops)), gain, int(late)


def agent_id_of(frame: str) -> Optional[int]:
    """Agent id from a frame id ``agent_7`` (None if it is not one)."""
    if not frame.startswith('agent_'):
        return None
    try:
        return int(frame[len('agent_'):])
    except ValueError:
        return None


def arc_name(src: int, dst: int) -> str:
    """Name of an arc in a link-state message: ``'3->7'``."""
    return f'{src}->{dst}'


def links_to_msg(schedule: LinkSchedule, live: np.ndarray, effective_time: float) -> JointState:
    """Full link state effective from ``effective_time``: 1.0 up, 0.0 down, one per arc."""
    msg = JointState()
    msg.header.stamp = to_time(effective_time)
    msg.header.frame_id = LINKS_FRAME
    msg.name = link_names(schedule.arcs)
    msg.position = [1.0 if up else 0.0 for up in live]
    return msg


def link_names(arcs: np.ndarray) -> list:
    """Names of the arcs in a link-state message, in the topology's order."""
    return [arc_name(int(s), int(d)) for s, d in arcs]


def msg_to_links(msg: JointState, arcs: np.ndarray,
                 run_id: Optional[str] = None) -> Tuple[float, np.ndarray]:
    """
    Parse a link-state message against the topology's arcs; ValueError if it does not fit.

    Every value must be exactly 1.0 (up) or 0.0 (down) and the effective time not negative:
    a NaN or 7.0 is no link state (a NaN would otherwise read as "down").  With ``run_id``
    the frame must be the run's (ValueError ``run_id`` otherwise); None checks no frame.
    """
    if run_id is not None and msg.header.frame_id != run_frame(LINKS_FRAME, run_id):
        raise ValueError('run_id')
    expected = link_names(arcs)
    if list(msg.name) != expected or len(msg.position) != len(expected):
        raise ValueError('link state does not match the topology')
    values = np.asarray(msg.position, dtype=float)
    if not np.all((values == 0.0) | (values == 1.0)):
        raise ValueError('link state values must be 0 or 1')
    if msg.header.stamp.sec < 0:
        raise ValueError('link state effective time is negative')
    return from_time(msg.header.stamp), values == 1.0


class LinkStateCodec:
    """
    Link-state messages of one topology as CDR bytes, without building a JointState.

    What :func:`links_to_msg` and :func:`msg_to_links` do, on bytes.  Every follower hears
    every link state of the run (about one every other tick in the paper's scenario);
    building and parsing a JointState of dozens of named arcs cost it more than anything it
    did with the message.  The fault injector writes with :meth:`encode`;
    :meth:`decode` reads that layout (little endian, frame ``links``, the topology's names
    byte for byte, zero padding) at fixed offsets, and deserializes anything else and checks
    it with :func:`msg_to_links`, with its reasons.  With ``run_id`` the frame is
    ``<run_id>/links`` and a state of any other frame is refused (``run_id``); without, the
    frame is not checked.
    """

    def __init__(self, arcs: np.ndarray, run_id: str = '') -> None:
        self._arcs = np.asarray(arcs)
        self._run_id = run_id
        names = link_names(self._arcs)
        body = bytearray(_STAMP.pack(0, 0))
        _cdr_string(run_frame(LINKS_FRAME, run_id), body)
        body += b'\x00' * _pad(len(body), 4)
        body += _U32.pack(len(names))
        for name in names:
            _cdr_string(name, body)
        body += b'\x00' * _pad(len(body), 4)
        body += _U32.pack(len(names))
        body += b'\x00' * _pad(len(body), 8)
        self._middle = bytes(body[_STAMP.size:])
        self._values_at = _HEADER_BYTES + len(body)
        self._n = len(names)

    def encode(self, live: np.ndarray, effective_time: float) -> bytes:
        """Serialize the full link state ``live`` effective from ``effective_time`` [s]."""
        live = np.asarray(live, dtype=bool)
        if live.shape != (self._n,):
            raise ValueError(f'a link state of this topology has {self._n} arcs')
        return b''.join((CDR_LE, _STAMP.pack(*_split_time(effective_time)), self._middle,
                         live.astype('<f8').tobytes(), _EMPTY_SEQUENCES))

    def decode(self, raw: bytes) -> Tuple[float, np.ndarray]:
        """Return ``(effective time [s], live per arc)``; ValueError if it is no link state."""
        start = _HEADER_BYTES + _STAMP.size
        if raw[:2] == CDR_LE[:2] and raw.startswith(self._middle, start) and \
                len(raw) >= self._values_at + 8 * self._n:
            sec, nanosec = _STAMP.unpack_from(raw, _HEADER_BYTES)
            values = np.frombuffer(raw, dtype='<f8', count=self._n, offset=self._values_at)
            if np.count_nonzero((values == 0.0) | (values == 1.0)) != self._n:
                raise ValueError('link state values must be 0 or 1')
            if sec < 0:
                raise ValueError('link state effective time is negative')
            return _join_time(sec, nanosec), values == 1.0
        if self._run_id and peek_frame(raw) != run_frame(LINKS_FRAME, self._run_id):
            # Not this run's: refused before the costlier deserialization (a flood's cost).
            raise ValueError('run_id')
        try:
            msg = deserialize_message(bytes(raw), JointState)
        except Exception:  # rclpy raises several types for bytes that are no JointState
            raise ValueError('link state does not deserialize as a JointState') from None
        return msg_to_links(msg, self._arcs, self._run_id or None)
