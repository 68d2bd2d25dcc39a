"""
What a run's messages hold, how they are checked, and message objects <-> core values.

A sample (sensor_msgs/JointState) names the plant's state labels and then
:data:`EXTRA_FIELDS`; a link state names one arc per value (1.0 up, 0.0 down); every field is
range-checked here before anything reaches a core.  A message that fails raises
:class:`DecodeError` with a short, stable ``reason`` (:data:`DECODE_REASONS`): the followers
count refusals under it (``rejected`` in ``agents/agent_XX.json``).  The wire format of the
same messages, and their fast paths, are ``ros/codec.py``.
"""

from __future__ import annotations

from array import array
from typing import Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from sensor_msgs.msg import JointState

from .headers import from_time, LINKS_FRAME, run_frame, to_time
from ..core.agent import Sample
from ..core.diagnostics import Diagnostic
from ..core.links import LinkSchedule

#: Bytes that are no message of the type, or a field of the wrong form (names, an integer
#: field that is not one, a frame id that is no list of agents).
MALFORMED = 'malformed'
#: A sample without the plant's number of values and the extra fields.
WRONG_LENGTH = 'wrong_length'
#: A state value that is NaN or infinite.
NON_FINITE = 'non_finite'
#: A finite state value beyond :data:`MAX_STATE_MAGNITUDE`.
OUT_OF_RANGE = 'out_of_range'
#: A message of another run (or of none), refused before it is parsed in full.
RUN_ID = 'run_id'
#: A message whose MAC does not verify with the run's key (forged, altered, moved to
#: another topic, tick or run, or written with another key), refused before it is parsed.
BAD_MAC = 'mac'
#: A link state whose arcs are not the topology's (names, order or count).
WRONG_TOPOLOGY = 'wrong_topology'
#: A link state value that is neither 1.0 (up) nor 0.0 (down): a NaN is no "down".
NOT_UP_OR_DOWN = 'not_up_or_down'
#: A link state effective before t = 0.
NEGATIVE_TIME = 'negative_time'
DECODE_REASONS = frozenset((MALFORMED, WRONG_LENGTH, NON_FINITE, OUT_OF_RANGE, RUN_ID, BAD_MAC,
                            WRONG_TOPOLOGY, NOT_UP_OR_DOWN, NEGATIVE_TIME))


class DecodeError(ValueError):
    """
    A message refused by a decoder, with a short stable ``reason`` (:data:`DECODE_REASONS`).

    A ``ValueError``, so that a caller catching those still catches it; counters key on
    ``reason``, never on the text, which may carry a ``detail`` for people.
    """

    def __init__(self, reason: str, detail: str = '') -> None:
        if reason not in DECODE_REASONS:
            raise ValueError(f'unknown decode reason {reason!r}')
        super().__init__(f'{reason}: {detail}' if detail else reason)
        self.reason = reason
        self.detail = detail


#: Extra named fields of a sample message after the plant's state labels.
FIELD_STAMP = 'announce.stamp'
FIELD_HOPS = 'announce.hops'
FIELD_GAIN = 'gain'
FIELD_TICK = 'tick'
#: The sender's count of ticks so far at which one of its live inputs was late or absent
#: (skipped ticks included): the monitor sums them into the run's lateness figures.
FIELD_LATE = 'late_ticks'
EXTRA_FIELDS = (FIELD_STAMP, FIELD_HOPS, FIELD_GAIN, FIELD_TICK, FIELD_LATE)
N_EXTRA = len(EXTRA_FIELDS)
#: Largest tick, hop count and late count a message may carry: integers carried as floats
#: stay exact below 2**53, and anything larger would overflow the core's int64 arithmetic.
MAX_MESSAGE_INT = 2 ** 53
#: Largest magnitude of a state value accepted, the simulator's divergence limit: a finite
#: 1e308 would overflow the first arithmetic done with it.
MAX_STATE_MAGNITUDE = 1e100


def checked_sample(position: Sequence[float], n_state: int) -> Tuple[Sample, float, int]:
    """
    Range-check a sample's values (state, then the extra fields); return the core's values.

    ``(sample, gain, late_ticks)``.  The tick, the hop count and the late count are integers
    (tick >= 0, hops >= -1, late >= 0) below :data:`MAX_MESSAGE_INT`, the state values are
    finite with magnitude at most :data:`MAX_STATE_MAGNITUDE`.  (The core checks the
    announcement stamp against the tick.)  Every decoder of samples ends here.

    Raises
    ------
    DecodeError
        ``malformed`` for an integer field, ``non_finite`` or ``out_of_range`` for a state
        value.

    """
    stamp, hops, gain, tick, late = position[n_state:]
    # The range first: NaN and infinities fail it before int() could raise on them.
    if not (0 <= tick <= MAX_MESSAGE_INT and -1 <= hops <= MAX_MESSAGE_INT
            and 0 <= late <= MAX_MESSAGE_INT
            and tick == int(tick) and hops == int(hops) and late == int(late)):
        raise DecodeError(MALFORMED)
    state = position[:n_state]
    for v in state:
        # NaN fails both comparisons; +-inf and overflow-prone magnitudes the second.
        if not -MAX_STATE_MAGNITUDE <= v <= MAX_STATE_MAGNITUDE:
            raise DecodeError(NON_FINITE if v != v or abs(v) == float('inf')
                              else OUT_OF_RANGE)
    return (Sample(tick=int(tick), x=np.array(state, dtype=float), stamp=float(stamp),
                   hops=int(hops)), float(gain), int(late))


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


def msg_to_sample(msg: JointState, n_state: int) -> Tuple[str, Sample, float, int]:
    """
    Parse a sample message; return ``(frame, sample, gain, late_ticks)``.

    The names of the extra fields are checked, not the state labels (a sender of the run
    names them as its plant does; the byte-level fast paths compare them all).  Then
    :func:`checked_sample`.

    Raises
    ------
    DecodeError
        ``wrong_length`` if the message does not hold ``n_state`` values and the extra
        fields (or names as many), ``malformed`` if the extra fields' names are wrong, and
        the reasons of :func:`checked_sample`.

    """
    position = msg.position
    if len(position) != n_state + N_EXTRA or len(msg.name) != len(position):
        raise DecodeError(WRONG_LENGTH)
    if list(msg.name[n_state:]) != list(EXTRA_FIELDS):
        raise DecodeError(MALFORMED)
    return (msg.header.frame_id, *checked_sample(position, n_state))


def arc_name(src: int, dst: int) -> str:
    """Name of an arc in a link-state message: ``'3->7'``."""
    return f'{src}->{dst}'


def link_names(arcs: np.ndarray) -> list:
    """Names of the arcs in a link-state message, in the topology's order."""
    return [arc_name(int(s), int(d)) for s, d in arcs]


def links_to_msg(schedule: LinkSchedule, live: np.ndarray, effective_time: float,
                 until: Optional[float] = None) -> JointState:
    """
    Full link state effective from ``effective_time``: 1.0 up, 0.0 down, one per arc.

    ``until`` [s], if given, is ``effort[0]``: the state holds before that time (the next
    change's, inf if none); see :func:`link_state_until`.
    """
    msg = JointState()
    msg.header.stamp = to_time(effective_time)
    msg.header.frame_id = LINKS_FRAME
    msg.name = link_names(schedule.arcs)
    msg.position = [1.0 if up else 0.0 for up in live]
    if until is not None:
        msg.effort = [float(until)]
    return msg


def check_link_until(until: float, effective_time: float) -> None:
    """
    Refuse a link state's ``until`` [s] that is NaN or not after its ``effective_time`` [s].

    Raises
    ------
    DecodeError
        ``out_of_range``.

    """
    if not until > effective_time:  # NaN included
        raise DecodeError(OUT_OF_RANGE, 'link state holds until a time not after its own')


def link_state_until(msg: JointState, effective_time: float) -> Optional[float]:
    """
    Return until when a link-state message holds (``effort[0]``, [s]), None if it does not say.

    Raises
    ------
    DecodeError
        ``wrong_length`` for more than one effort value, the reasons of
        :func:`check_link_until`.

    """
    if len(msg.effort) == 0:
        return None
    if len(msg.effort) != 1:
        raise DecodeError(WRONG_LENGTH, 'a link state has at most one effort value (until)')
    until = float(msg.effort[0])
    check_link_until(until, effective_time)
    return until


def check_link_values(values: np.ndarray, sec: int) -> None:
    """
    Refuse link-state values other than 0.0 and 1.0, and an effective time before t = 0.

    Raises
    ------
    DecodeError
        ``not_up_or_down`` (a NaN or 7.0 is no link state: a NaN would otherwise read as
        "down"), ``negative_time``.

    """
    if np.count_nonzero((values == 0.0) | (values == 1.0)) != len(values):
        raise DecodeError(NOT_UP_OR_DOWN, 'link state values must be 0 or 1')
    if sec < 0:
        raise DecodeError(NEGATIVE_TIME, 'link state effective time is negative')


def msg_to_links(msg: JointState, arcs: np.ndarray,
                 run_id: Optional[str] = None) -> Tuple[float, np.ndarray]:
    """
    Parse a link-state message against the topology's arcs: ``(effective time [s], live)``.

    With ``run_id`` the frame must be the run's; None checks no frame.

    Raises
    ------
    DecodeError
        ``run_id``, ``wrong_topology`` (other arcs, in another order or number), and the
        reasons of :func:`check_link_values`.

    """
    if run_id is not None and msg.header.frame_id != run_frame(LINKS_FRAME, run_id):
        raise DecodeError(RUN_ID)
    expected = link_names(arcs)
    if list(msg.name) != expected or len(msg.position) != len(expected):
        raise DecodeError(WRONG_TOPOLOGY, 'link state does not match the topology')
    values = np.asarray(msg.position, dtype=float)
    check_link_values(values, msg.header.stamp.sec)
    return from_time(msg.header.stamp), values == 1.0


def joint_state_parts(msg: JointState) -> Optional[Tuple[list, Sequence[float],
                                                         Sequence[float], float]]:
    """
    Return ``(name, position, velocity, stamp_s)`` of an external plant's joint state.

    None for a message that is not a JointState at all (the caller counts it ``malformed``).
    """
    try:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        return list(msg.name), msg.position, msg.velocity, stamp
    except (AttributeError, TypeError):  # pragma: no cover - rclpy gives a JointState
        return None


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


def diagnostics_to_msg(statuses: Sequence[Diagnostic], stamp: Time) -> DiagnosticArray:
    """Convert the statuses of :func:`~mas_sync_ros.core.diagnostics.run_diagnostics` to a msg."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = [DiagnosticStatus(level=bytes([d.level]), name=d.name, message=d.message,
                                   hardware_id=d.hardware_id,
                                   values=[KeyValue(key=k, value=v) for k, v in d.values])
                  for d in statuses]
    return msg
