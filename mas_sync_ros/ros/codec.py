"""
The messages' wire format: one codec per message kind, a fixed-offset fast path first.

Nodes publish and take samples and link states as serialized CDR (``Publisher.publish(bytes)``,
``create_subscription(..., raw=True)``): building and parsing a JointState object cost more
Python time per message than everything else a follower does with it (measured: 44 us to
deserialize, 31 us to validate, 15 us to build, 69 us to serialize one message).  The layout
is fixed by the message definition and by XCDR1 (OMG DDS-XTypes 7.4.2): a 4-byte
encapsulation header, then std_msgs/Header (int32 sec, uint32 nanosec, string frame_id),
string[] name, float64[] position, velocity, effort; strings are a uint32 length counting
the NUL, sequences a uint32 count, every primitive aligned to its size from the end of the
encapsulation header.

Every reader of a kind goes through its one decoder, which reads the layout this package
writes at fixed offsets and hands anything else to rclpy's own deserialization
(``rclpy.serialization.deserialize_message``) and the checks of ``ros/messages.py``; a fast
path takes only bytes that rclpy reads the same way, so both give the same result or the
same :class:`~mas_sync_ros.ros.messages.DecodeError` reason (test_codec.py):

* samples, the leader's state and measurements: :meth:`SampleCodec.decode` (with a
  sender's :class:`SenderLayout`, the exact bytes of one sender, checked first);
* link states: :meth:`LinkStateCodec.decode`;
* anything that starts with a Header (tick completions; the stamp and frame of a sample):
  :func:`peek_header`, at fixed offsets in either byte order (nothing in a header moves, so
  there is no other path).

With a run key (``core/runkey.py``) every message that starts with a Header carries its MAC
as the last :data:`~mas_sync_ros.core.runkey.MAC_HEX` characters of its frame id, after a
``#`` (``r3f9c01d2a4b6e8f0/agent_7#<32 hex digits>``): the MAC of every other byte of the
serialized message, the encapsulation header and the trailing sequences included, on the
message's channel (its topic) and run.  The place of the MAC is fixed by the frame's length
field, which the MAC covers.  :func:`verify_header_mac` checks it before anything is parsed;
the decoders then return the frame without it.
"""

from __future__ import annotations

import struct
from typing import NamedTuple, Optional, Sequence, Tuple

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from .headers import LINKS_FRAME, run_frame
from .messages import (BAD_MAC, check_link_until, check_link_values, checked_sample,
                       DecodeError, EXTRA_FIELDS, link_names, link_state_until, MALFORMED,
                       msg_to_links, msg_to_sample, N_EXTRA, RUN_ID)
from ..core.agent import Sample
from ..core.runkey import MAC_HEX, MAC_SEPARATOR, MacChannel
from ..core.stamps import join_time, NANOSECONDS_PER_SECOND, split_time

#: Encapsulation headers: plain CDR, little or big endian (the options bytes are zero).
CDR_LE = b'\x00\x01\x00\x00'
CDR_BE = b'\x00\x00\x00\x00'
#: The encapsulation identifier (the options that follow it are ignored, as rclpy does).
_LE_ID = CDR_LE[:2]
_HEADER_BYTES = 4
_U32 = struct.Struct('<I')
#: std_msgs/Header's stamp: int32 sec, uint32 nanosec.
_STAMP = struct.Struct('<iI')
#: Where the stamp and the frame id's length are, and where the frame's text starts.
_STAMP_AT = _HEADER_BYTES
_FRAME_LENGTH_AT = _STAMP_AT + _STAMP.size
_FRAME_AT = _FRAME_LENGTH_AT + _U32.size
#: A Header's stamp and frame length, per byte order of the encapsulation identifier.
_HEADER_FIELDS = {_LE_ID: struct.Struct('<iII'), CDR_BE[:2]: struct.Struct('>iII')}
#: JointState's velocity and effort, always empty: two zero counts.
_EMPTY_SEQUENCES = bytes(8)
#: A link state's empty velocity and its effort of one element, the time it holds until.
_UNTIL_SEQUENCES = _U32.pack(0) + _U32.pack(1)
_F64 = struct.Struct('<d')
#: A frame id's MAC suffix as bytes: the separator, and the placeholder a layout holds.
_MAC_SEPARATOR = MAC_SEPARATOR.encode()
_MAC_PLACEHOLDER = b'0' * MAC_HEX


def mac_frame(frame: str, keyed: bool) -> str:
    """Return the frame id text a layout holds: ``frame#000...`` when keyed (the MAC's place)."""
    return f'{frame}{MAC_SEPARATOR}{_MAC_PLACEHOLDER.decode()}' if keyed else frame


def strip_mac(frame: str) -> str:
    """Return a frame id without its MAC suffix (the frame itself if it has none)."""
    head, sep, _ = frame.rpartition(MAC_SEPARATOR)
    return head if sep else frame


def _split_at_mac(middle: bytes, frame_at: int, frame: bytes) -> Tuple[bytes, bytes]:
    """Split a layout's bytes around the MAC placeholder at the end of ``frame``'s text."""
    start = frame_at + len(frame) + len(_MAC_SEPARATOR)
    return middle[:start], middle[start + MAC_HEX:]


def verify_header_mac(raw: bytes, channel: MacChannel) -> None:
    """
    Check the MAC at the end of the frame id of a serialized message that starts with a Header.

    The MAC covers every other byte of ``raw`` (either byte order), on ``channel``.

    Raises
    ------
    DecodeError
        ``mac`` for a message without a frame that ends in ``#<MAC>`` or whose MAC is not
        that of its bytes.

    """
    fields = _HEADER_FIELDS.get(raw[:2])
    if fields is None or len(raw) < _FRAME_AT:
        raise DecodeError(BAD_MAC, 'no header')
    length = fields.unpack_from(raw, _STAMP_AT)[2]
    end = _FRAME_AT + length - 1  # the frame's NUL
    start = end - MAC_HEX
    if length < MAC_HEX + 2 or end >= len(raw) or raw[start - 1] != _MAC_SEPARATOR[0]:
        raise DecodeError(BAD_MAC, 'no MAC')
    view = memoryview(raw)
    if not channel.check_hex(view[start:end], view[:start], view[end:]):
        raise DecodeError(BAD_MAC, 'the MAC does not verify')


def encode_header(stamp_ns: int, frame: str, channel: Optional[MacChannel] = None) -> bytes:
    """
    Serialize a std_msgs/Header stamped ``stamp_ns`` [ns] with ``frame``, MAC'd on ``channel``.

    Tick completions and, with a run key, the clock's authenticated ticks.  With a channel
    the message is padded to a multiple of 4 bytes itself, so that it arrives as it was
    MAC'd.
    """
    sec, nanosec = divmod(int(stamp_ns), NANOSECONDS_PER_SECOND)
    if channel is None:
        body = bytearray(_STAMP.pack(sec, nanosec))
        _cdr_string(frame, body)
        return CDR_LE + bytes(body)
    text = frame.encode() + _MAC_SEPARATOR
    head = CDR_LE + _STAMP.pack(sec, nanosec) + _U32.pack(len(text) + MAC_HEX + 1) + text
    # The NUL and zeros up to a multiple of 4 bytes: Fast DDS pads a payload so between
    # processes (measured: 73 bytes sent, 76 received), and the MAC covers every byte.
    tail = bytes(1 + _pad(len(head) + MAC_HEX + 1, 4))
    return head + channel.hex_tag(head, tail) + tail


def _pad(n: int, align: int) -> int:
    """Return the padding after ``n`` bytes of payload to the next multiple of ``align``."""
    return -n % align


def _cdr_string(text: str, body: bytearray) -> None:
    data = text.encode() + b'\x00'
    body += b'\x00' * _pad(len(body), 4)
    body += _U32.pack(len(data)) + data


def encode_names(labels: Sequence[str]) -> bytes:
    """CDR of the ``name`` field of a sample message, as it follows an aligned header."""
    body = bytearray(_U32.pack(len(labels) + N_EXTRA))
    for name in list(labels) + list(EXTRA_FIELDS):
        _cdr_string(name, body)
    return bytes(body)


def _deserialize_joint_state(raw: bytes) -> JointState:
    """
    Deserialize plain CDR bytes with rclpy (the fallback of every decoder of JointStates).

    Raises
    ------
    DecodeError
        ``malformed`` for another encapsulation (XCDR2: no writer of a run sends it) or bytes
        that do not deserialize.

    """
    if raw[:2] not in _HEADER_FIELDS:
        raise DecodeError(MALFORMED, 'not plain CDR')
    try:
        return deserialize_message(bytes(raw), JointState)
    except Exception:  # rclpy raises several types for bytes that are no JointState
        raise DecodeError(MALFORMED, 'does not deserialize as a JointState') from None


# --- samples ------------------------------------------------------------------------------


class DecodedSample(NamedTuple):
    """A sample message as the core takes it, with its header."""

    #: Frame id, the run id included (the sender's, for a :class:`SenderLayout` hit).
    frame: str
    #: Header stamp, [ns].
    stamp_ns: int
    sample: Sample
    gain: float
    late_ticks: int


class SampleCodec:
    """
    Sample messages of one kind: the state labels ``labels``, then the extra fields.

    One codec per kind a node reads or writes (the plant's state; an observer scenario's
    measurements, named by ``output_labels``).  :meth:`sender` lays out one sender's
    messages; :meth:`decode` is the one way samples are read.
    """

    __slots__ = ('labels', 'n_state', 'names', '_values', '_block', '_key', '_run_id')

    def __init__(self, labels: Sequence[str], run_key=None, run_id: str = '') -> None:
        self.labels = tuple(labels)
        # With a run key (core/runkey.RunKey) every message read or written carries its MAC.
        self._key = run_key
        self._run_id = run_id
        self.n_state = len(self.labels)
        #: The ``name`` field's bytes, the same in every message of the kind.
        self.names = encode_names(self.labels)
        count = self.n_state + N_EXTRA
        self._values = struct.Struct(f'<{count}d')
        # From the name field to the position count: the same bytes whatever the frame,
        # since the name field starts 4-aligned (only the padding before the values moves).
        self._block = self.names + bytes(_pad(len(self.names), 4)) + _U32.pack(count)

    @property
    def keyed(self) -> bool:
        """Whether messages of this codec carry a MAC."""
        return self._key is not None

    def channel(self, topic: str) -> Optional[MacChannel]:
        """Return the MAC channel of ``topic`` of this codec's run (None without a key)."""
        return None if self._key is None else self._key.channel(topic, self._run_id)

    def sender(self, frame: str, topic: str = '') -> SenderLayout:
        """
        Return the layout of one sender's messages (``frame``: its frame id, run id in).

        With a run key, ``topic`` names the channel its MACs are bound to (the sample topic
        of the sender: its ``record`` topic carries the same messages).
        """
        if self._key is not None and not topic:
            raise ValueError('a keyed sample codec needs the topic of each sender')
        return SenderLayout(self, frame, self.channel(topic) if topic else None)

    def decode(self, raw: bytes, sender: Optional[SenderLayout] = None,
               topic: str = '') -> DecodedSample:
        """
        Parse a serialized sample message (the :func:`~.messages.msg_to_sample` checks).

        With a run key, first the MAC (:func:`verify_header_mac`, on ``sender``'s channel or
        ``topic``'s), and the frame is returned without it.  Then ``sender``'s exact layout
        (the frame expected on the topic), then this kind's layout with any frame
        (:meth:`fast`), then rclpy (:meth:`deserialize`).

        Raises
        ------
        DecodeError
            ``mac``; the reasons of :func:`~.messages.msg_to_sample`; ``malformed`` for
            bytes that are no JointState.

        """
        if self._key is not None:
            channel = sender.channel if sender is not None else self.channel(topic)
            if channel is None:
                raise ValueError('a keyed sample codec decodes on a channel')
            verify_header_mac(raw, channel)
        if sender is not None:
            hit = sender.match(raw)
            if hit is not None:
                return hit
        hit = self.fast(raw)
        if hit is None:
            hit = self.deserialize(raw)
        if self._key is not None:
            hit = hit._replace(frame=strip_mac(hit.frame))
        return hit

    def fast(self, raw: bytes) -> Optional[DecodedSample]:
        """
        :meth:`decode` for this kind's layout with any frame, at computed offsets; else None.

        Little endian, this kind's names byte for byte and ``n_state + 5`` values, empty
        velocity and effort (trailing bytes are ignored, as rclpy does), a frame of valid
        UTF-8 without a NUL before its end.  Anything else (None) is rclpy's to read.

        Raises
        ------
        DecodeError
            The reasons of :func:`~.messages.checked_sample` for values out of range.

        """
        if raw[:2] != _LE_ID or len(raw) < _FRAME_AT:
            return None
        (length,) = _U32.unpack_from(raw, _FRAME_LENGTH_AT)
        end = _FRAME_AT + length
        at = end + _pad(end - _HEADER_BYTES, 4)
        if length < 1 or not raw.startswith(self._block, at):
            return None
        at += len(self._block)
        at += _pad(at - _HEADER_BYTES, 8)
        if not raw.startswith(_EMPTY_SEQUENCES, at + self._values.size):
            return None
        text = raw[_FRAME_AT:end - 1]
        # rclpy ends a string at its first NUL: a frame with one inside is read its way.
        if raw[end - 1] != 0 or 0 in text:
            return None
        try:
            frame = text.decode()
        except UnicodeDecodeError:
            return None
        sec, nanosec = _STAMP.unpack_from(raw, _STAMP_AT)
        return DecodedSample(frame, sec * NANOSECONDS_PER_SECOND + nanosec,
                             *checked_sample(self._values.unpack_from(raw, at), self.n_state))

    def deserialize(self, raw: bytes) -> DecodedSample:
        """:meth:`decode` of any bytes through rclpy's deserialization (the slow path)."""
        msg = _deserialize_joint_state(raw)
        frame, sample, gain, late = msg_to_sample(msg, self.n_state)
        stamp = msg.header.stamp
        return DecodedSample(frame, stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec,
                             sample, gain, late)


class SenderLayout:
    """
    One sender's sample messages of a :class:`SampleCodec`: written, and read at fixed offsets.

    Between the stamp and the values everything is the same in every message of a sender
    (its frame, the names, the paddings, the count): those bytes are laid out once here.
    :meth:`encode` writes that layout; :meth:`match` reads it with one ``struct`` call (no
    frame string, no label comparison): the monitor hears one message per agent and
    recorded tick, a thousand per record at 1000 agents, and the general parser was most of
    its cost per message.
    """

    __slots__ = ('frame', 'channel', '_middle', '_before', '_after', '_values', '_at', '_size',
                 '_n')

    def __init__(self, codec: SampleCodec, frame: str,
                 channel: Optional[MacChannel] = None) -> None:
        self.frame = frame
        #: The MAC channel of this sender's messages (None: no run key).
        self.channel = channel
        text = mac_frame(frame, channel is not None)
        body = bytearray(_STAMP.pack(0, 0))
        _cdr_string(text, body)
        body += bytes(_pad(len(body), 4))
        body += codec._block
        body += bytes(_pad(len(body), 8))
        self._middle = bytes(body[_STAMP.size:])
        # With a key: the bytes before and after the MAC's place (the end of the frame).
        self._before, self._after = _split_at_mac(self._middle, _FRAME_AT - _FRAME_LENGTH_AT,
                                                  frame.encode())
        self._values = codec._values
        self._at = _FRAME_LENGTH_AT + len(self._middle)
        self._size = self._at + self._values.size + len(_EMPTY_SEQUENCES)
        self._n = codec.n_state

    def encode(self, sample: Sample, t: float, gain: float = float('nan'),
               late_ticks: int = 0) -> bytes:
        """Return the serialized message of ``sample`` stamped ``t`` [s]."""
        x = np.asarray(sample.x, dtype=float)
        if x.shape != (self._n,):
            raise ValueError(f'a sample of this sender has {self._n} values, not {len(x)}')
        values = self._values.pack(*x.tolist(), float(sample.stamp), float(sample.hops),
                                   float(gain), float(sample.tick), float(late_ticks))
        if self.channel is None:
            return b''.join((CDR_LE, _STAMP.pack(*split_time(t)), self._middle, values,
                             _EMPTY_SEQUENCES))
        head = CDR_LE + _STAMP.pack(*split_time(t)) + self._before
        tail = self._after + values + _EMPTY_SEQUENCES
        return head + self.channel.hex_tag(head, tail) + tail

    def match(self, raw: bytes) -> Optional[DecodedSample]:
        """
        :meth:`SampleCodec.decode` of exactly this sender's layout; None for other bytes.

        The layout :meth:`encode` writes, its exact length, and a stamp from 1970 on with
        a nanosecond field below a second (the monitor's bag stores no other): its frame is
        then this sender's.

        Raises
        ------
        DecodeError
            The reasons of :func:`~.messages.checked_sample` for values out of range.

        """
        if len(raw) != self._size or raw[:2] != _LE_ID or not raw.endswith(_EMPTY_SEQUENCES):
            return None
        if self.channel is None:
            if not raw.startswith(self._middle, _FRAME_LENGTH_AT):
                return None
        elif not (raw.startswith(self._before, _FRAME_LENGTH_AT) and raw.startswith(
                self._after, _FRAME_LENGTH_AT + len(self._before) + MAC_HEX)):
            return None  # the MAC's place is the caller's to check (SampleCodec.decode)
        sec, nanosec = _STAMP.unpack_from(raw, _STAMP_AT)
        if sec < 0 or nanosec >= NANOSECONDS_PER_SECOND:
            return None
        return DecodedSample(self.frame, sec * NANOSECONDS_PER_SECOND + nanosec,
                             *checked_sample(self._values.unpack_from(raw, self._at), self._n))


# --- headers and tick completions ---------------------------------------------------------


def peek_header(raw: bytes, channel: Optional[MacChannel] = None) -> Tuple[int, str]:
    """
    Return ``(stamp [ns], frame_id)`` of a serialized message that starts with a Header.

    With ``channel`` (a run key's), the MAC first (:func:`verify_header_mac`); the frame is
    then returned without it.

    Raises
    ------
    DecodeError
        ``mac``; ``malformed`` if the bytes do not hold a header (a stamp before 1970 or a
        nanosecond field of a second or more is none).

    """
    if channel is not None:
        verify_header_mac(raw, channel)
        stamp_ns, frame = peek_header(raw)
        return stamp_ns, strip_mac(frame)
    fields = _HEADER_FIELDS.get(raw[:2])
    if fields is None or len(raw) < _FRAME_AT:
        raise DecodeError(MALFORMED)
    sec, nanosec, length = fields.unpack_from(raw, _STAMP_AT)
    if length < 1 or _FRAME_AT + length > len(raw) or sec < 0 or \
            nanosec >= NANOSECONDS_PER_SECOND:
        raise DecodeError(MALFORMED)
    try:
        frame = raw[_FRAME_AT:_FRAME_AT + length - 1].decode()
    except UnicodeDecodeError:
        raise DecodeError(MALFORMED) from None
    return sec * NANOSECONDS_PER_SECOND + nanosec, frame


def _frame_or_none(raw: bytes) -> Optional[str]:
    """Return the ``frame_id`` of a serialized message that starts with a Header, or None."""
    try:
        return peek_header(raw)[1]
    except DecodeError:
        return None


def done_frame(agent_ids: Sequence[int]) -> str:
    """``frame_id`` of a tick completion: the process's agent ids, comma-separated."""
    return ','.join(str(int(a)) for a in agent_ids)


def encode_tick_done(frame: str, tick_ns: int, channel: Optional[MacChannel] = None) -> bytes:
    """Serialize a tick completion (std_msgs/Header) for the tick at ``tick_ns`` [ns]."""
    return encode_header(tick_ns, frame, channel)


def parse_done_frame(frame: str, n_agents: int) -> Tuple[int, ...]:
    """
    Agent ids of a tick completion's ``frame_id`` (the frame :func:`peek_header` returns).

    Raises
    ------
    DecodeError
        ``malformed`` unless it is a comma-separated list of distinct ids in 1..n_agents.

    """
    parts = frame.split(',')
    if not frame or len(parts) > n_agents or not all(
            p.isascii() and p.isdigit() and len(p) <= 6 for p in parts):
        raise DecodeError(MALFORMED)
    ids = tuple(int(p) for p in parts)
    if len(set(ids)) != len(ids) or not all(1 <= i <= n_agents for i in ids):
        raise DecodeError(MALFORMED)
    return ids


# --- link states --------------------------------------------------------------------------


class LinkStateCodec:
    """
    Link-state messages of one topology as CDR bytes, without building a JointState.

    What :func:`~.messages.links_to_msg` and :func:`~.messages.msg_to_links` do, on bytes.
    Every follower hears every link state of the run (about one every other tick in the
    paper's scenario); building and parsing a JointState of dozens of named arcs cost it more
    than anything it did with the message.  The fault injector writes with :meth:`encode`;
    :meth:`decode` reads that layout (little endian, frame ``links``, the topology's names
    byte for byte, zero padding, empty velocity and effort) at fixed offsets, and
    deserializes anything else and checks it with :func:`~.messages.msg_to_links`, with its
    reasons.  With ``run_id`` the frame is ``<run_id>/links`` and a state of any other frame
    is refused (``run_id``); without, the frame is not checked.
    """

    def __init__(self, arcs: np.ndarray, run_id: str = '',
                 channel: Optional[MacChannel] = None) -> None:
        self._arcs = np.asarray(arcs)
        self._run_id = run_id
        #: With a run key: the MAC channel of ``/links`` (every state carries its MAC).
        self.channel = channel
        names = link_names(self._arcs)
        frame = run_frame(LINKS_FRAME, run_id)
        body = bytearray(_STAMP.pack(0, 0))
        _cdr_string(mac_frame(frame, channel is not None), body)
        body += b'\x00' * _pad(len(body), 4)
        body += _U32.pack(len(names))
        for name in names:
            _cdr_string(name, body)
        body += b'\x00' * _pad(len(body), 4)
        body += _U32.pack(len(names))
        body += b'\x00' * _pad(len(body), 8)
        self._middle = bytes(body[_STAMP.size:])
        self._before, self._after = _split_at_mac(self._middle, _FRAME_AT - _FRAME_LENGTH_AT,
                                                  frame.encode())
        self._values_at = _HEADER_BYTES + len(body)
        self._n = len(names)

    def encode(self, live: np.ndarray, effective_time: float,
               until: Optional[float] = None) -> bytes:
        """
        Serialize the full link state ``live`` effective from ``effective_time`` [s].

        With ``until`` [s] (``effort[0]``: the next change's time, inf if none) receivers
        know when the next state is due; without, ``effort`` is empty.
        """
        live = np.asarray(live, dtype=bool)
        if live.shape != (self._n,):
            raise ValueError(f'a link state of this topology has {self._n} arcs')
        tail = (_EMPTY_SEQUENCES if until is None
                else _UNTIL_SEQUENCES + _F64.pack(float(until)))
        if self.channel is None:
            return b''.join((CDR_LE, _STAMP.pack(*split_time(effective_time)), self._middle,
                             live.astype('<f8').tobytes(), tail))
        head = CDR_LE + _STAMP.pack(*split_time(effective_time)) + self._before
        tail = self._after + live.astype('<f8').tobytes() + tail
        return head + self.channel.hex_tag(head, tail) + tail

    def decode(self, raw: bytes) -> Tuple[float, np.ndarray]:
        """
        Return ``(effective time [s], live per arc)`` of a serialized link state.

        :meth:`decode_state` without the time the state holds until.
        """
        t, live, _ = self.decode_state(raw)
        return t, live

    def decode_state(self, raw: bytes) -> Tuple[float, np.ndarray, Optional[float]]:
        """
        Return ``(effective time [s], live per arc, until [s] or None)`` of a link state.

        The injector's layout (:meth:`fast`), else, unless it is another run's, rclpy
        (:meth:`deserialize`).

        With a run key, the MAC first (:func:`verify_header_mac`).

        Raises
        ------
        DecodeError
            ``mac``; the reasons of :func:`~.messages.msg_to_links` and
            :func:`~.messages.link_state_until`; ``malformed`` for bytes that are no
            JointState.

        """
        if self.channel is not None:
            verify_header_mac(raw, self.channel)
        hit = self.fast(raw)
        if hit is not None:
            return hit
        frame = _frame_or_none(raw)
        if self.channel is not None and frame is not None:
            frame = strip_mac(frame)
        if self._run_id and frame != run_frame(LINKS_FRAME, self._run_id):
            # Not this run's: refused before the costlier deserialization (a flood's cost).
            raise DecodeError(RUN_ID)
        return self.deserialize(raw)

    def fast(self, raw: bytes) -> Optional[Tuple[float, np.ndarray, Optional[float]]]:
        """
        :meth:`decode_state` of the injector's layout at fixed offsets; None for other bytes.

        Raises
        ------
        DecodeError
            The reasons of :func:`~.messages.check_link_values` and
            :func:`~.messages.check_link_until`.

        """
        end = self._values_at + 8 * self._n
        if raw[:2] != _LE_ID:
            return None
        if self.channel is None:
            if not raw.startswith(self._middle, _FRAME_LENGTH_AT):
                return None
        elif not (raw.startswith(self._before, _FRAME_LENGTH_AT) and raw.startswith(
                self._after, _FRAME_LENGTH_AT + len(self._before) + MAC_HEX)):
            return None
        if len(raw) == end + len(_EMPTY_SEQUENCES) and raw.startswith(_EMPTY_SEQUENCES, end):
            until = None
        elif len(raw) == end + len(_UNTIL_SEQUENCES) + _F64.size and \
                raw.startswith(_UNTIL_SEQUENCES, end):
            until = _F64.unpack_from(raw, end + len(_UNTIL_SEQUENCES))[0]
        else:
            return None
        sec, nanosec = _STAMP.unpack_from(raw, _STAMP_AT)
        values = np.frombuffer(raw, dtype='<f8', count=self._n, offset=self._values_at)
        check_link_values(values, sec)
        t = join_time(sec, nanosec)
        if until is not None:
            check_link_until(until, t)
        return t, values == 1.0, until

    def deserialize(self, raw: bytes) -> Tuple[float, np.ndarray, Optional[float]]:
        """:meth:`decode_state` of any bytes through rclpy's deserialization (the slow path)."""
        msg = _deserialize_joint_state(raw)
        if self.channel is not None:
            msg.header.frame_id = strip_mac(msg.header.frame_id)
        t, live = msg_to_links(msg, self._arcs, self._run_id or None)
        return t, live, link_state_until(msg, t)
