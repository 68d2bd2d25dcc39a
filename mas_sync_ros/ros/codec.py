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

from .cdr import (CDR_LE, cdr_string, deserialize_joint_state, EMPTY_SEQUENCES, encode_names, F64,
                  FRAME_AT, FRAME_LENGTH_AT, frame_or_none, HEADER_BYTES, LE_ID, mac_frame, pad,
                  split_at_mac, STAMP, STAMP_AT, strip_mac, U32, UNTIL_SEQUENCES,
                  verify_header_mac)
from .headers import LINKS_FRAME, run_frame
from .messages import (check_link_until, check_link_values, checked_sample, DecodeError,
                       link_names, link_state_until, msg_to_links, msg_to_sample, N_EXTRA,
                       RUN_ID)
from ..core.agent import Sample
from ..core.runkey import MAC_HEX, MacChannel
from ..core.stamps import join_time, NANOSECONDS_PER_SECOND, split_time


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
        self._block = self.names + bytes(pad(len(self.names), 4)) + U32.pack(count)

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
        if raw[:2] != LE_ID or len(raw) < FRAME_AT:
            return None
        (length,) = U32.unpack_from(raw, FRAME_LENGTH_AT)
        end = FRAME_AT + length
        at = end + pad(end - HEADER_BYTES, 4)
        if length < 1 or not raw.startswith(self._block, at):
            return None
        at += len(self._block)
        at += pad(at - HEADER_BYTES, 8)
        if not raw.startswith(EMPTY_SEQUENCES, at + self._values.size):
            return None
        text = raw[FRAME_AT:end - 1]
        # rclpy ends a string at its first NUL: a frame with one inside is read its way.
        if raw[end - 1] != 0 or 0 in text:
            return None
        try:
            frame = text.decode()
        except UnicodeDecodeError:
            return None
        sec, nanosec = STAMP.unpack_from(raw, STAMP_AT)
        return DecodedSample(frame, sec * NANOSECONDS_PER_SECOND + nanosec,
                             *checked_sample(self._values.unpack_from(raw, at), self.n_state))

    def deserialize(self, raw: bytes) -> DecodedSample:
        """:meth:`decode` of any bytes through rclpy's deserialization (the slow path)."""
        msg = deserialize_joint_state(raw)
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
        body = bytearray(STAMP.pack(0, 0))
        cdr_string(text, body)
        body += bytes(pad(len(body), 4))
        body += codec._block
        body += bytes(pad(len(body), 8))
        self._middle = bytes(body[STAMP.size:])
        # With a key: the bytes before and after the MAC's place (the end of the frame).
        self._before, self._after = split_at_mac(self._middle, FRAME_AT - FRAME_LENGTH_AT,
                                                 frame.encode())
        self._values = codec._values
        self._at = FRAME_LENGTH_AT + len(self._middle)
        self._size = self._at + self._values.size + len(EMPTY_SEQUENCES)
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
            return b''.join((CDR_LE, STAMP.pack(*split_time(t)), self._middle, values,
                             EMPTY_SEQUENCES))
        head = CDR_LE + STAMP.pack(*split_time(t)) + self._before
        tail = self._after + values + EMPTY_SEQUENCES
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
        if len(raw) != self._size or raw[:2] != LE_ID or not raw.endswith(EMPTY_SEQUENCES):
            return None
        if self.channel is None:
            if not raw.startswith(self._middle, FRAME_LENGTH_AT):
                return None
        elif not (raw.startswith(self._before, FRAME_LENGTH_AT) and raw.startswith(
                self._after, FRAME_LENGTH_AT + len(self._before) + MAC_HEX)):
            return None  # the MAC's place is the caller's to check (SampleCodec.decode)
        sec, nanosec = STAMP.unpack_from(raw, STAMP_AT)
        if sec < 0 or nanosec >= NANOSECONDS_PER_SECOND:
            return None
        return DecodedSample(self.frame, sec * NANOSECONDS_PER_SECOND + nanosec,
                             *checked_sample(self._values.unpack_from(raw, self._at), self._n))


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
        body = bytearray(STAMP.pack(0, 0))
        cdr_string(mac_frame(frame, channel is not None), body)
        body += b'\x00' * pad(len(body), 4)
        body += U32.pack(len(names))
        for name in names:
            cdr_string(name, body)
        body += b'\x00' * pad(len(body), 4)
        body += U32.pack(len(names))
        body += b'\x00' * pad(len(body), 8)
        self._middle = bytes(body[STAMP.size:])
        self._before, self._after = split_at_mac(self._middle, FRAME_AT - FRAME_LENGTH_AT,
                                                 frame.encode())
        self._values_at = HEADER_BYTES + len(body)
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
        tail = (EMPTY_SEQUENCES if until is None
                else UNTIL_SEQUENCES + F64.pack(float(until)))
        if self.channel is None:
            return b''.join((CDR_LE, STAMP.pack(*split_time(effective_time)), self._middle,
                             live.astype('<f8').tobytes(), tail))
        head = CDR_LE + STAMP.pack(*split_time(effective_time)) + self._before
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
        frame = frame_or_none(raw)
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
        if raw[:2] != LE_ID:
            return None
        if self.channel is None:
            if not raw.startswith(self._middle, FRAME_LENGTH_AT):
                return None
        elif not (raw.startswith(self._before, FRAME_LENGTH_AT) and raw.startswith(
                self._after, FRAME_LENGTH_AT + len(self._before) + MAC_HEX)):
            return None
        if len(raw) == end + len(EMPTY_SEQUENCES) and raw.startswith(EMPTY_SEQUENCES, end):
            until = None
        elif len(raw) == end + len(UNTIL_SEQUENCES) + F64.size and \
                raw.startswith(UNTIL_SEQUENCES, end):
            until = F64.unpack_from(raw, end + len(UNTIL_SEQUENCES))[0]
        else:
            return None
        sec, nanosec = STAMP.unpack_from(raw, STAMP_AT)
        values = np.frombuffer(raw, dtype='<f8', count=self._n, offset=self._values_at)
        check_link_values(values, sec)
        t = join_time(sec, nanosec)
        if until is not None:
            check_link_until(until, t)
        return t, values == 1.0, until

    def deserialize(self, raw: bytes) -> Tuple[float, np.ndarray, Optional[float]]:
        """:meth:`decode_state` of any bytes through rclpy's deserialization (the slow path)."""
        msg = deserialize_joint_state(raw)
        if self.channel is not None:
            msg.header.frame_id = strip_mac(msg.header.frame_id)
        t, live = msg_to_links(msg, self._arcs, self._run_id or None)
        return t, live, link_state_until(msg, t)
