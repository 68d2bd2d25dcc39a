"""
The CDR layout every message of the package starts with, and the Header-only messages.

XCDR1 (OMG DDS-XTypes 7.4.2): a 4-byte encapsulation header, then std_msgs/Header (int32
sec, uint32 nanosec, string frame_id); strings are a uint32 length counting the NUL,
sequences a uint32 count, every primitive aligned to its size from the end of the
encapsulation header.  With a run key the frame id ends in the message's MAC
(ros/codec.py says where); :func:`verify_header_mac` checks it before anything is parsed.
Tick completions are a Header alone (:func:`encode_tick_done`, :func:`peek_header`).
"""

from __future__ import annotations

import struct
from typing import Optional, Sequence, Tuple

from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from .messages import BAD_MAC, DecodeError, EXTRA_FIELDS, MALFORMED, N_EXTRA
from ..core.runkey import MAC_HEX, MAC_SEPARATOR, MacChannel
from ..core.stamps import NANOSECONDS_PER_SECOND

#: Encapsulation headers: plain CDR, little or big endian (the options bytes are zero).
CDR_LE = b'\x00\x01\x00\x00'
CDR_BE = b'\x00\x00\x00\x00'
#: The encapsulation identifier (the options that follow it are ignored, as rclpy does).
LE_ID = CDR_LE[:2]
HEADER_BYTES = 4
U32 = struct.Struct('<I')
#: std_msgs/Header's stamp: int32 sec, uint32 nanosec.
STAMP = struct.Struct('<iI')
#: Where the stamp and the frame id's length are, and where the frame's text starts.
STAMP_AT = HEADER_BYTES
FRAME_LENGTH_AT = STAMP_AT + STAMP.size
FRAME_AT = FRAME_LENGTH_AT + U32.size
#: A Header's stamp and frame length, per byte order of the encapsulation identifier.
HEADER_FIELDS = {LE_ID: struct.Struct('<iII'), CDR_BE[:2]: struct.Struct('>iII')}
#: JointState's velocity and effort, always empty: two zero counts.
EMPTY_SEQUENCES = bytes(8)
#: A link state's empty velocity and its effort of one element, the time it holds until.
UNTIL_SEQUENCES = U32.pack(0) + U32.pack(1)
F64 = struct.Struct('<d')
#: A frame id's MAC suffix as bytes: the separator, and the placeholder a layout holds.
MAC_SEPARATOR_BYTES = MAC_SEPARATOR.encode()
MAC_PLACEHOLDER = b'0' * MAC_HEX


def mac_frame(frame: str, keyed: bool) -> str:
    """Return the frame id text a layout holds: ``frame#000...`` when keyed (the MAC's place)."""
    return f'{frame}{MAC_SEPARATOR}{MAC_PLACEHOLDER.decode()}' if keyed else frame


def strip_mac(frame: str) -> str:
    """Return a frame id without its MAC suffix (the frame itself if it has none)."""
    head, sep, _ = frame.rpartition(MAC_SEPARATOR)
    return head if sep else frame


def split_at_mac(middle: bytes, frame_at: int, frame: bytes) -> Tuple[bytes, bytes]:
    """Split a layout's bytes around the MAC placeholder at the end of ``frame``'s text."""
    start = frame_at + len(frame) + len(MAC_SEPARATOR_BYTES)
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
    fields = HEADER_FIELDS.get(raw[:2])
    if fields is None or len(raw) < FRAME_AT:
        raise DecodeError(BAD_MAC, 'no header')
    length = fields.unpack_from(raw, STAMP_AT)[2]
    end = FRAME_AT + length - 1  # the frame's NUL
    start = end - MAC_HEX
    if length < MAC_HEX + 2 or end >= len(raw) or raw[start - 1] != MAC_SEPARATOR_BYTES[0]:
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
        body = bytearray(STAMP.pack(sec, nanosec))
        cdr_string(frame, body)
        return CDR_LE + bytes(body)
    text = frame.encode() + MAC_SEPARATOR_BYTES
    head = CDR_LE + STAMP.pack(sec, nanosec) + U32.pack(len(text) + MAC_HEX + 1) + text
    # The NUL and zeros up to a multiple of 4 bytes: Fast DDS pads a payload so between
    # processes (measured: 73 bytes sent, 76 received), and the MAC covers every byte.
    tail = bytes(1 + pad(len(head) + MAC_HEX + 1, 4))
    return head + channel.hex_tag(head, tail) + tail


def pad(n: int, align: int) -> int:
    """Return the padding after ``n`` bytes of payload to the next multiple of ``align``."""
    return -n % align


def cdr_string(text: str, body: bytearray) -> None:
    data = text.encode() + b'\x00'
    body += b'\x00' * pad(len(body), 4)
    body += U32.pack(len(data)) + data


def encode_names(labels: Sequence[str]) -> bytes:
    """CDR of the ``name`` field of a sample message, as it follows an aligned header."""
    body = bytearray(U32.pack(len(labels) + N_EXTRA))
    for name in list(labels) + list(EXTRA_FIELDS):
        cdr_string(name, body)
    return bytes(body)


def deserialize_joint_state(raw: bytes) -> JointState:
    """
    Deserialize plain CDR bytes with rclpy (the fallback of every decoder of JointStates).

    Raises
    ------
    DecodeError
        ``malformed`` for another encapsulation (XCDR2: no writer of a run sends it) or bytes
        that do not deserialize.

    """
    if raw[:2] not in HEADER_FIELDS:
        raise DecodeError(MALFORMED, 'not plain CDR')
    try:
        return deserialize_message(bytes(raw), JointState)
    except Exception:  # rclpy raises several types for bytes that are no JointState
        raise DecodeError(MALFORMED, 'does not deserialize as a JointState') from None


# --- samples ------------------------------------------------------------------------------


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
    fields = HEADER_FIELDS.get(raw[:2])
    if fields is None or len(raw) < FRAME_AT:
        raise DecodeError(MALFORMED)
    sec, nanosec, length = fields.unpack_from(raw, STAMP_AT)
    if length < 1 or FRAME_AT + length > len(raw) or sec < 0 or \
            nanosec >= NANOSECONDS_PER_SECOND:
        raise DecodeError(MALFORMED)
    try:
        frame = raw[FRAME_AT:FRAME_AT + length - 1].decode()
    except UnicodeDecodeError:
        raise DecodeError(MALFORMED) from None
    return sec * NANOSECONDS_PER_SECOND + nanosec, frame


def frame_or_none(raw: bytes) -> Optional[str]:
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
