"""Helpers shared by the nodes: the configuration check, the clock's ticks, notes."""

from __future__ import annotations

from typing import Callable, Optional

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from .configcheck import ConfigCheck
from .lifecycle import RunNode
from ..core.runkey import RunKey
from ..core.scenario import Scenario
from ..core.stepping import WARNING
from ..ros.cdr import peek_header
from ..ros.headers import CLOCK_FRAME, clock_tag, ns_tick, run_frame, stamp_tick
from ..ros.messages import DecodeError, RUN_ID
from ..ros.topics import CLOCK_READER_QOS, TOPIC_CLOCK, TOPIC_CLOCK_AUTH


def check_configuration(node: 'RunNode', scenario: Scenario) -> ConfigCheck:
    """
    Announce the node's configuration and compare it with its clock's (nodes/configcheck.py).

    On a difference the node ends (its ``run_end``) with ``exit_code`` set: 2 when its own
    configuration differs, 1 when the clock refused the run for another node's.
    """
    def refused(status: int, why: str) -> None:
        node.exit_code = status
        # Not at once: the clock stays up until it has heard every node of the run, so this
        # node's own announcement must have time to reach it (a node ended at once by the
        # clock's refusal had not been heard yet, and the clock waited its longest).
        node.run_end.begin('configuration refused')

    check = ConfigCheck(node, scenario, node.get_parameter('seed').value,
                        node.get_parameter('mode').value, refused,
                        agents=node.hosted_agents(), run_id=node.get_parameter('run_id').value,
                        run_key=node.run_key)
    # Ready only once the clock hears this node's configuration: the clock then knows every
    # node's before it starts the run.
    for reporter in node.ready_reporters():
        reporter.needs.append((check.publisher, 1))
    return check


def log_note(logger, note, throttle_s: float) -> None:
    """
    Log a :class:`~mas_sync_ros.core.stepping.Note` at its severity.

    rclpy keys a log call's state by its call site and refuses (ValueError) a call site whose
    severity changes between calls: each severity, throttled or not, has a line of its own.
    """
    if note.level == WARNING:
        if note.throttled:
            logger.warning(note.text, throttle_duration_sec=throttle_s)
        else:
            logger.warning(note.text)
    elif note.throttled:
        logger.info(note.text, throttle_duration_sec=throttle_s)
    else:
        logger.info(note.text)


class ClockReader:
    """
    The run's clock ticks as a node hears them.

    Without a run key: ``/clock`` (rosgraph_msgs/Clock, the run's tag in its nanoseconds).
    With one: ``/clock/auth``, the clock's companion of each tick (std_msgs/Header: the
    same stamp, frame ``<run_id>/clock#<MAC>``), since a Clock message has no field for a
    MAC; ``/clock`` then stays for ROS tools (``use_sim_time``, a bag) and drives nothing.
    ``callback`` gets each message; :meth:`tick` reads it.
    """

    def __init__(self, node: Node, h: float, run_id: str, run_key: Optional[RunKey],
                 callback: Callable[[object], None]) -> None:
        self.h = h
        self.tag = clock_tag(run_id)
        self.channel = None if run_key is None else run_key.channel(TOPIC_CLOCK_AUTH, run_id)
        self.frame = run_frame(CLOCK_FRAME, run_id)
        #: The topic the ticks come on.
        self.topic = TOPIC_CLOCK if self.channel is None else TOPIC_CLOCK_AUTH
        if self.channel is None:
            self.subscription = node.create_subscription(Clock, TOPIC_CLOCK, callback,
                                                         CLOCK_READER_QOS)
        else:
            self.subscription = node.create_subscription(Header, TOPIC_CLOCK_AUTH, callback,
                                                         CLOCK_READER_QOS, raw=True)

    def tick(self, msg) -> int:
        """
        Return the tick of a message the subscription took.

        Raises
        ------
        DecodeError
            ``run_id`` without the run's tag (or frame), ``mac``, ``malformed``.

        """
        if self.channel is None:
            tick = stamp_tick(msg.clock, self.h, self.tag)
        else:
            stamp_ns, frame = peek_header(msg, self.channel)
            if frame != self.frame:
                raise DecodeError(RUN_ID)
            # From the nanoseconds: building a builtin_interfaces/Time per tick cost more
            # than the MAC (profile_followers.py).
            tick = ns_tick(stamp_ns, self.h, self.tag)
        if tick is None:
            raise DecodeError(RUN_ID)
        return tick
