"""
What a message's header carries: its stamp and its frame id, with the run's identity.

Times: seconds <-> builtin_interfaces/Time, and a clock tick's stamp with the run's tag.
Frames: the senders' frame ids (``agent_7``, ``leader``, ``links``) and the run id they
carry.

With a run id (the ``run_id`` parameter, drawn by the spawner), every frame id a run writes
is ``<run_id>/<frame>`` (the tf-prefix form: ``r3f9c01d2a4b6e8f0/agent_3``), and a /ready
report ``<run_id>/<node name>``; rosgraph_msgs/Clock has no field but the time, so a clock
tick carries :func:`clock_tag` of the run id as nanoseconds beyond the tick's time (below
one microsecond: every reader's tick is unchanged).  A message without the run's id is
dropped before it reaches a core and counted.  Without a run id (nodes started by hand with
plain ``-p``) frames are bare, the clock untagged, and the check is off.
"""

from __future__ import annotations

from typing import Optional

from builtin_interfaces.msg import Time

from ..core.digest import sha256
from ..core.stamps import join_time, NANOSECONDS_PER_SECOND, split_time
#: Frame of the leader's samples (and of an observer scenario's measurements).
LEADER_FRAME = 'leader'
#: Frame of the fault injector's link-state messages.
LINKS_FRAME = 'links'
#: Frame of the clock's authenticated ticks (``/clock/auth``, with a run key).
CLOCK_FRAME = 'clock'
#: Prefix of an agent's frame: ``agent_7``.
AGENT_FRAME_PREFIX = 'agent_'
#: Separator between the run id and the frame.
RUN_ID_SEPARATOR = '/'
#: Clock tags are ``1 .. CLOCK_TAG_SPAN_NS - 1`` nanoseconds (0: no run id).
CLOCK_TAG_SPAN_NS = 1000


def to_time(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    sec, nanosec = split_time(t)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return join_time(stamp.sec, stamp.nanosec)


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


def agent_id_of(frame: str) -> Optional[int]:
    """Agent id from a frame id ``agent_7`` (None if it is not one)."""
    if not frame.startswith(AGENT_FRAME_PREFIX):
        return None
    try:
        return int(frame[len(AGENT_FRAME_PREFIX):])
    except ValueError:
        return None


def clock_tag(run_id: str) -> int:
    """Nanoseconds a run's clock ticks carry beyond the tick's time (0 without a run id)."""
    if not run_id:
        return 0
    digest = int(sha256(run_id.encode()).hexdigest()[:8], 16)
    return 1 + digest % (CLOCK_TAG_SPAN_NS - 1)


def tick_stamp(tick: int, h: float, tag: int = 0) -> Time:
    """Return the clock's stamp of ``tick`` (period ``h`` [s]) with the run's ``tag`` [ns]."""
    sec, nanosec = split_time(tick * h)
    return Time(sec=sec + (nanosec + tag) // NANOSECONDS_PER_SECOND,
                nanosec=(nanosec + tag) % NANOSECONDS_PER_SECOND)


def stamp_tick(stamp: Time, h: float, tag: int = 0) -> Optional[int]:
    """
    Return the tick of a clock stamp (:func:`tick_stamp`); None if it lacks ``tag``.

    Without a tag (no run id) any stamp is rounded to its nearest tick, as before run ids.
    This is the one reading of a clock tick: rclpy deserializes rosgraph_msgs/Clock (a
    typed subscription), there is no byte-level path.
    """
    return ns_tick(stamp.sec * NANOSECONDS_PER_SECOND + stamp.nanosec, h, tag)


def ns_tick(stamp_ns: int, h: float, tag: int = 0) -> Optional[int]:
    """:func:`stamp_tick` of a stamp given in nanoseconds (a header's, read from bytes)."""
    if not tag:
        return int(round(stamp_ns * 1e-9 / h))
    ns = stamp_ns - tag
    tick = int(round(ns / (h * NANOSECONDS_PER_SECOND)))
    sec, nanosec = split_time(tick * h)
    return tick if ns == sec * NANOSECONDS_PER_SECOND + nanosec else None
