"""
Every node of a run agrees on the run's configuration, or the run ends with a clear line.

The clock announces what it loaded on ``/run_config`` (:class:`ConfigAuthority`); every other
node announces its own on ``/run_config/nodes`` and compares it with the clock's
(:class:`ConfigCheck`).  A node whose configuration differs exits with one FATAL line naming
the keys and values (status 2), and the clock, hearing such a node before the start, refuses
the run the same way and tells every node, which then ends too: a run started by hand with
``-p horizon:=5.0`` on one node only ends within seconds instead of hanging.

A node that cannot start (its parameters, scenario or run directory refused, or an error while
it is made) tells the clock so before it exits (:func:`announce_start_refusal`): an
announcement without a configuration, ``refused`` its one line; the clock, hearing it before
the start, refuses the run naming the node, and the run ends within seconds as it does for a
differing configuration.

Another run on the same ``ROS_DOMAIN_ID`` has another clock: a node takes the first clock
whose configuration equals its own as its run's (each announcement carries its process's
random ``instance``) and only reports the others; a node that hears no equal configuration
for :data:`CONFIG_GRACE_S` refuses.

With a run key the configuration holds the key's fingerprint (``run_key``), and each
announcement carries a MAC of the key (``core/runkey.sign_json``, on the topic, not bound to
the run id, which the configuration holds).  An announcement with this node's fingerprint
and no valid MAC is a forgery: dropped, counted and reported.  One with another fingerprint
(or none, as a node that could not start sends) cannot be checked and is what it says,
another configuration: nodes with different keys refuse each other as for any other
difference, one line naming the fingerprints (``run_key: clock 3f..., /agent_01/follower
9a...``).
"""

from __future__ import annotations

import time
from typing import Callable, Dict, Optional, Sequence, Set
import uuid

from rclpy.clock import Clock as RosClock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import String

from ..core.codes import NODE_EXIT_CONFIG, NODE_EXIT_REFUSED
from ..core.configdigest import (Announcement, config_differences, decode_announcement,
                                 describe_differences, encode_announcement, run_configuration,
                                 RUN_KEY_ENTRY)
from ..core.runkey import MacChannel, open_json, RunKey, sign_json
from ..core.scenario import Scenario
from ..core.stamps import clock_seconds
from ..ros.topics import (agent_namespace, NODE_CONFIG_READER_QOS, RUN_CONFIG_QOS,
                          TOPIC_NODE_CONFIG, TOPIC_RUN_CONFIG)

#: Exit status of a node whose configuration differs from its clock's (that of a refused
#: configuration: the spawner ends the run on it).
EXIT_CONFIG_DRIFT = NODE_EXIT_CONFIG
#: Exit status of a node whose configuration was right but whose clock refused the run.
EXIT_RUN_REFUSED = NODE_EXIT_REFUSED
#: Wall seconds a node waits, after hearing a clock with another configuration, for one with
#: its own (another run's clock may be heard first) before it refuses.
CONFIG_GRACE_S = 3.0
#: Wall seconds between two log lines about the same kind of foreign announcement.
FOREIGN_LOG_PERIOD_S = 10.0
#: A node that cannot start waits this long at most for a clock to hear its refusal, [s]
#: (nodes started by hand come up over seconds; without a clock it exits after this).
REFUSAL_DELIVERY_S = 10.0
#: ... and then this long for the clock's acknowledgement, [s].
REFUSAL_ACK_S = 1.0
#: How often it looks for the clock's reader meanwhile, [s].
REFUSAL_POLL_S = 0.1


#: A message whose MAC does not verify with the run's key (what a node's writer watch
#: reports it as).
SEEN_BAD_MAC = "messages that fail the run key's MAC"


def _instance() -> str:
    return uuid.uuid4().hex[:16]


def _channels(run_key: Optional[RunKey]) -> Dict[str, Optional[MacChannel]]:
    """Return the MAC channels of the two announcement topics (not bound to a run id)."""
    return {topic: None if run_key is None else run_key.channel(topic)
            for topic in (TOPIC_RUN_CONFIG, TOPIC_NODE_CONFIG)}


def _encode(ann: Announcement, channel: Optional[MacChannel]) -> String:
    text = encode_announcement(ann)
    return String(data=text if channel is None else sign_json(channel, text))


def _decode(side, msg: String, topic: str) -> Optional[Announcement]:
    """Return the announcement in ``msg``, or None (logged, counted in ``side.rejected``)."""
    channel = side.channels[topic]
    text = msg.data
    opened = None if channel is None else open_json(channel, text)
    try:
        ann = decode_announcement(text if opened is None else opened)
    except ValueError as exc:
        side.rejected += 1
        side.node.get_logger().warning(f'{topic}: dropped: {exc}',
                                       throttle_duration_sec=FOREIGN_LOG_PERIOD_S)
        return None
    fingerprint = side.config.get(RUN_KEY_ENTRY)
    if channel is not None and opened is None and \
            ann.config.get(RUN_KEY_ENTRY) == fingerprint:
        # It claims this run's key and cannot prove it: a forgery.
        side.rejected += 1
        watch = getattr(side.node, 'watch', None)
        if watch is not None:
            watch.saw(topic, SEEN_BAD_MAC)
        side.node.get_logger().warning(
            f'{topic}: dropped an announcement of {ann.node!r} without a valid MAC of the '
            "run's key", throttle_duration_sec=FOREIGN_LOG_PERIOD_S)
        return None
    return ann


def announce_start_refusal(node: Node, why: str) -> bool:
    """
    Tell the clock that ``node`` cannot start, and why (one line); True once it has it.

    Published on ``/run_config/nodes`` (latched, so a clock that starts later still reads it
    while this node is up), then waited for: a reader there (the clock's) acknowledging it,
    or :data:`REFUSAL_DELIVERY_S`.  Without it, a run started by hand waited for the node
    until the clock's ``start_timeout``.
    """
    publisher = node.create_publisher(String, TOPIC_NODE_CONFIG, RUN_CONFIG_QOS)
    publisher.publish(String(data=encode_announcement(Announcement(
        node.get_fully_qualified_name(), _instance(), {}, why))))
    steady = RosClock(clock_type=ClockType.STEADY_TIME)
    deadline = clock_seconds(steady) + REFUSAL_DELIVERY_S
    while publisher.get_subscription_count() == 0:
        if clock_seconds(steady) > deadline:
            return False
        time.sleep(REFUSAL_POLL_S)
    return publisher.wait_for_all_acked(Duration(nanoseconds=int(REFUSAL_ACK_S * 1e9)))


class ConfigCheck:
    """
    A node's side: announce the node's configuration, compare it with its clock's.

    ``on_refused(status, why)`` ends the node (its ``run_end``) with that exit status; it is
    called once.
    """

    def __init__(self, node: Node, scenario: Scenario, seed: int, mode: str,
                 on_refused: Callable[[int, str], None], agents: Sequence[int] = (),
                 run_id: str = '', run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.name = node.get_fully_qualified_name()
        self.config = run_configuration(scenario, seed, mode, run_id,
                                        '' if run_key is None else run_key.fingerprint)
        self.channels = _channels(run_key)
        self.mine = Announcement(self.name, _instance(), self.config,
                                 agents=tuple(int(a) for a in agents))
        self.on_refused = on_refused
        #: The instance of the clock whose configuration equals this node's (None: not yet).
        self.clock_instance: Optional[str] = None
        #: A clock heard with another configuration: (its announcement, wall time heard).
        self.other: Optional[Announcement] = None
        self._other_wall = 0.0
        self.rejected = 0
        self.refused = False
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.publisher = node.create_publisher(String, TOPIC_NODE_CONFIG, RUN_CONFIG_QOS)
        self.publisher.publish(_encode(self.mine, self.channels[TOPIC_NODE_CONFIG]))
        node.create_subscription(String, TOPIC_RUN_CONFIG, self.on_announcement,
                                 RUN_CONFIG_QOS)
        # Armed only while a clock with another configuration is the only one heard: a node
        # that waits for its clock does not wake for this check (it polled at 4 Hz before).
        self._timer = node.create_timer(CONFIG_GRACE_S, self.check, clock=self._steady)
        self._timer.cancel()

    def _wall(self) -> float:
        return clock_seconds(self._steady)

    def on_announcement(self, msg: String) -> None:
        """Take the clock's announcement: the run's configuration, or its refusal."""
        if self.refused:
            return
        ann = _decode(self, msg, TOPIC_RUN_CONFIG)
        if ann is None:
            return
        if self.clock_instance is not None and ann.instance != self.clock_instance:
            # This node has its clock: another is another run's (the writer watch says so),
            # whatever it says, a refusal of this node included.
            self.node.get_logger().warning(
                f'{TOPIC_RUN_CONFIG}: ignoring {ann.node} ({ann.instance}), not the clock of '
                'this run', throttle_duration_sec=FOREIGN_LOG_PERIOD_S)
            return
        if ann.digest == self.mine.digest:
            self.clock_instance = ann.instance
            self._timer.cancel()
            if ann.refused:
                self._refuse(EXIT_RUN_REFUSED, f'the clock {ann.node} refused the run: '
                                               f'{ann.refused}')
            return
        if self.mine.instance in ann.refused_instances:
            self._refuse(EXIT_CONFIG_DRIFT, self._drift_line(ann))
            return
        if self.other is None:
            self._other_wall = self._wall()
            self._timer.reset()
        self.other = ann

    def _drift_line(self, ann: Announcement) -> str:
        diffs = config_differences(ann.config, self.config)
        return ("configuration differs from the clock's: "
                + describe_differences(diffs, ann.node.lstrip('/') or ann.node, self.name)
                + '; give every node of the run the same parameters (one --params-file)')

    def check(self) -> None:
        """Refuse once a clock with another configuration was the only one for the grace."""
        if self.refused or self.clock_instance is not None:
            if self.clock_instance is not None:
                self._timer.cancel()
            return
        if self.other is not None and self._wall() - self._other_wall >= CONFIG_GRACE_S:
            self._refuse(EXIT_CONFIG_DRIFT, self._drift_line(self.other))

    def _refuse(self, status: int, why: str) -> None:
        if self.refused:
            return
        self.refused = True
        self._timer.cancel()
        if status == EXIT_CONFIG_DRIFT:
            self.node.get_logger().fatal(why)
        else:
            self.node.get_logger().error(why)
        self.on_refused(status, why)


class ConfigAuthority:
    """
    The clock's side: announce the run's configuration; refuse nodes with another one.

    Before the start (``started()`` False) a node with another configuration refuses the
    run: one FATAL line, the refusal announced, ``on_refused(status, why)`` called once.
    Afterwards such a node is reported (it is not of this run, or it refuses by itself).
    """

    def __init__(self, node: Node, scenario: Scenario, seed: int, mode: str,
                 started: Callable[[], bool],
                 on_refused: Callable[[int, str], None], run_id: str = '',
                 run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.name = node.get_fully_qualified_name()
        self.config = run_configuration(scenario, seed, mode, run_id,
                                        '' if run_key is None else run_key.fingerprint)
        self.channels = _channels(run_key)
        self.mine = Announcement(self.name, _instance(), self.config)
        self.started = started
        self.on_refused = on_refused
        self.refused = ''
        self.rejected = 0
        #: Nodes heard with another configuration: name -> the differences, one line; and
        #: their instances.
        self.others: Dict[str, str] = {}
        self._other_instances: Set[str] = set()
        #: Every node heard (a follower process also as its agents' follower names), and the
        #: wall time the last new one was heard, [s].
        self.heard: Set[str] = set()
        self.last_new_wall = 0.0
        #: Nodes that said they could not start: name -> why (one line).
        self.failed: Dict[str, str] = {}
        self._steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.publisher = node.create_publisher(String, TOPIC_RUN_CONFIG, RUN_CONFIG_QOS)
        self.publisher.publish(_encode(self.mine, self.channels[TOPIC_RUN_CONFIG]))
        node.create_subscription(String, TOPIC_NODE_CONFIG, self.on_node,
                                 NODE_CONFIG_READER_QOS)

    def on_node(self, msg: String) -> None:
        """Compare one node's configuration with the run's."""
        ann = _decode(self, msg, TOPIC_NODE_CONFIG)
        if ann is None:
            return
        names = {ann.node} | {f'{agent_namespace(a)}/follower' for a in ann.agents}
        if not names <= self.heard:
            self.heard |= names
            self.last_new_wall = clock_seconds(self._steady)
        if ann.refused and not ann.config:
            self._start_refused(ann)
            return
        if ann.digest == self.mine.digest or ann.instance in self._other_instances:
            return
        self._other_instances.add(ann.instance)
        diffs = describe_differences(config_differences(self.config, ann.config),
                                     self.name.lstrip('/') or self.name, ann.node)
        self.others[ann.node] = diffs
        if self.refused:
            return
        if self.started():
            self.node.get_logger().error(
                f'{ann.node} has another configuration than this run ({diffs}): it is not '
                "of this run's configuration and refuses by itself, or belongs to another run "
                'on this ROS_DOMAIN_ID')
            return
        self.refuse_run(f'refusing to start: {ann.node} has another configuration: {diffs} '
                        '(give every node of the run the same parameters, or choose another '
                        'ROS_DOMAIN_ID if another run is on this one)', EXIT_CONFIG_DRIFT)

    def _start_refused(self, ann: Announcement) -> None:
        """Refuse the run if it has not started: a node said it could not start."""
        self.failed[ann.node] = ann.refused
        if self.refused:
            return
        if self.started():
            self.node.get_logger().error(f'{ann.node} could not start: {ann.refused}')
            return
        self.refuse_run(f'refusing to start: {ann.node} could not start ({ann.refused}); '
                        'the run cannot go on without it', EXIT_RUN_REFUSED)

    def refuse_run(self, why: str, status: int) -> None:
        """Refuse the run: one FATAL line, the refusal announced to every node."""
        self.refused = why
        self.node.get_logger().fatal(why)
        self.publisher.publish(_encode(Announcement(
            self.name, self.mine.instance, self.config, self.refused,
            tuple(sorted(self._other_instances))), self.channels[TOPIC_RUN_CONFIG]))
        self.on_refused(status, why)
