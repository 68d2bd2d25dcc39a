"""Topic names, QoS profiles and message <-> core conversions (standard messages only)."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..core.agent import Sample
from ..core.links import LinkSchedule

#: Global topics (absolute); per-agent topics are relative to the agent's namespace.
TOPIC_CLOCK = '/clock'
TOPIC_LINKS = '/links'
TOPIC_LEADER_STATE = '/leader/state'
TOPIC_STATE = 'state'
#: Observer scenarios: the leader's output ``y0 = C x0``, published only under the namespace
#: of each agent that measures it (the pinned agents); ``/leader/state`` then carries the
#: external system's true state for the monitor and the clock only.
TOPIC_MEASUREMENT = 'measurement'
#: Start-up barrier: each node publishes its fully qualified name here once its own readers
#: and writers have matched the endpoints the run needs (std_msgs/String).
TOPIC_READY = '/ready'


def _latched(depth: Optional[int]) -> QoSProfile:
    """Reliable, transient-local QoS keeping ``depth`` samples (None: all)."""
    history = HistoryPolicy.KEEP_ALL if depth is None else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=depth or 0,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


#: Samples: reliable, and transient-local with a short history so a subscriber that matches
#: a little late (start-up, restart) still gets the recent ticks.
STATE_QOS = _latched(20)
#: What the monitor hears: the lockstep clock does not wait for the monitor, so under load it
#: may fall many ticks behind; a deep reader history keeps every sample until it is taken.
MONITOR_QOS = _latched(2000)
#: Readiness: one message per node, kept by its writer for a clock that matches late.
READY_QOS = _latched(1)
#: The clock's reader of readiness: every node's message must be kept until taken (a
#: depth-1 reader of a keyless topic keeps one sample for *all* writers and lost 25 of 34).
READY_READER_QOS = _latched(None)
#: Link states are published ahead of their effective time; late joiners need the recent
#: and the announced future ones.
LINKS_QOS = _latched(200)
#: The clock: reliable, and transient-local so that a subscriber matching just after a tick
#: was published (start-up, a restarted follower) still gets the current time.
CLOCK_QOS = _latched(1)

#: Extra named fields of a sample message after the plant's state labels.
FIELD_STAMP = 'announce.stamp'
FIELD_HOPS = 'announce.hops'
FIELD_GAIN = 'gain'
FIELD_TICK = 'tick'
EXTRA_FIELDS = (FIELD_STAMP, FIELD_HOPS, FIELD_GAIN, FIELD_TICK)
LEADER_FRAME = 'leader'
NANOSECONDS_PER_SECOND = 1_000_000_000


def agent_namespace(agent_id: int) -> str:
    """Namespace of agent ``agent_id``: ``/agent_07`` (two digits at least)."""
    return f'/agent_{agent_id:02d}'


def agent_state_topic(agent_id: int) -> str:
    """Absolute state topic of agent ``agent_id``."""
    return f'{agent_namespace(agent_id)}/{TOPIC_STATE}'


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


def to_time(t: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    ns = int(round(t * NANOSECONDS_PER_SECOND))
    return Time(sec=ns // NANOSECONDS_PER_SECOND, nanosec=ns % NANOSECONDS_PER_SECOND)


def from_time(stamp: Time) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def sample_to_msg(frame: str, sample: Sample, t: float, labels: Sequence[str],
                  gain: float = float('nan')) -> JointState:
    """Convert a sample to a JointState: state labels then the announcement, gain and tick."""
    msg = JointState()
    msg.header.stamp = to_time(t)
    msg.header.frame_id = frame
    msg.name = list(labels) + list(EXTRA_FIELDS)
    msg.position = [float(v) for v in sample.x] + [float(sample.stamp), float(sample.hops),
                                                   float(gain), float(sample.tick)]
    return msg


def msg_to_sample(msg: JointState, n_state: int) -> Tuple[str, Sample, float]:
    """
    Parse a sample message; return ``(frame, sample, gain)``.

    Raises
    ------
    ValueError
        With a short reason (``wrong_length``, ``malformed``) if the message does not hold
        ``n_state`` values and the extra fields.

    """
    values = np.asarray(msg.position, dtype=float)
    if len(values) != n_state + len(EXTRA_FIELDS) or len(msg.name) != len(values):
        raise ValueError('wrong_length')
    if list(msg.name[n_state:]) != list(EXTRA_FIELDS):
        raise ValueError('malformed')
    tick = values[n_state + 3]
    hops = values[n_state + 1]
    if not np.isfinite(tick) or tick != int(tick) or not np.isfinite(hops):
        raise ValueError('malformed')
    sample = Sample(tick=int(tick), x=values[:n_state], stamp=float(values[n_state]),
                    hops=int(hops))
    return msg.header.frame_id, sample, float(values[n_state + 2])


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
    msg.header.frame_id = 'links'
    msg.name = [arc_name(int(s), int(d)) for s, d in schedule.arcs]
    msg.position = [1.0 if up else 0.0 for up in live]
    return msg


def msg_to_links(msg: JointState, arcs: np.ndarray) -> Tuple[float, np.ndarray]:
    """Parse a link-state message against the topology's arcs; ValueError if it does not fit."""
    expected = [arc_name(int(s), int(d)) for s, d in arcs]
    if list(msg.name) != expected or len(msg.position) != len(expected):
        raise ValueError('link state does not match the topology')
    return from_time(msg.header.stamp), np.asarray(msg.position, dtype=float) > 0.5
