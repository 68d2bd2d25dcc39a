"""Helpers shared by the nodes: configuration check, readiness, foreign writers, main idiom."""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import sys
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
import rclpy
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.event_handler import EventHandler, QoSPublisherEventType, QoSSubscriptionEventType
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header, String

from .configcheck import announce_start_refusal, ConfigCheck, SEEN_BAD_MAC
from ..core.codes import NODE_EXIT_CONFIG
from ..core.errors import ConfigurationError, EnvironmentVariableError
from ..core.runkey import RunKey, sign_json, sign_text
from ..core.scenario import Scenario
from ..core.stepping import WARNING
from ..exitguard import ExitGuard, flush_c_streams
from ..ros.codec import peek_header
from ..ros.headers import (CLOCK_FRAME, clock_tag, NANOSECONDS_PER_SECOND, run_frame,
                           stamp_tick)
from ..ros.messages import BAD_MAC, DecodeError, RUN_ID
from ..ros.topics import (CLOCK_READER_QOS, FOREIGN_QOS, READY_QOS, TOPIC_CLOCK,
                          TOPIC_CLOCK_AUTH, TOPIC_FOREIGN_WRITERS, TOPIC_READY)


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
                        run_key=getattr(node, 'run_key', None))
    # Ready only once the clock hears this node's configuration: the clock then knows every
    # node's before it starts the run.
    for reporter in node.ready_reporters():
        reporter.needs.append((check.publisher, 1))
    return check


#: Longest wait of the loop around spin_until_future_complete, [s]: how late a stop signal
#: may be noticed (rclpy 7.1's EventsExecutor never returns from it without a timeout, and
#: its ``spin()`` hangs on a callback's exception; this loop is safe under both executors).
SPIN_UNTIL_TIMEOUT_S = 0.2
#: Environment variable choosing the executor of every node process of this package.
EXECUTOR_ENV = 'MAS_SYNC_EXECUTOR'
#: ``events``: rclpy's EventsExecutor (rclpy.experimental); ``single``: SingleThreadedExecutor.
EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'
#: Signals that stop a node process cleanly (the spawner sends SIGINT, then SIGTERM).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


#: Wall seconds between a waiting node's checks of its endpoints' matches, besides the check
#: at each matched event.  The events do the work; the check is a fallback, rare so that a
#: waiting node sleeps (docs/performance.md, "Why the constants are what they are").
READY_RECHECK_PERIOD_S = 5.0
#: Wall seconds between a waiting node's log lines about what has not matched.
READY_LOG_PERIOD_S = 5.0


def _matched_event_type(endpoint) -> object:
    if isinstance(endpoint, Publisher):
        return QoSPublisherEventType.RCL_PUBLISHER_MATCHED
    return QoSSubscriptionEventType.RCL_SUBSCRIPTION_MATCHED


class MatchEvents:
    """
    Call ``callback`` when any of ``node``'s ``endpoints`` matches or loses a peer.

    DDS matched events, taken by ``node``'s executor.  One handler per endpoint: the
    middleware keeps one callback per event type of an endpoint, so a second handler on the
    same endpoint would silence the first.  Each handler joins its endpoint's own handlers,
    which rclpy destroys with the endpoint.
    """

    def __init__(self, node: Node, endpoints: Sequence[object],
                 callback: Callable[[], None]) -> None:
        self._callback = callback
        seen = set()
        for endpoint in endpoints:
            if id(endpoint) in seen:
                continue
            seen.add(id(endpoint))
            handler = EventHandler(callback_group=node.default_callback_group,
                                   callback=self._on_event,
                                   event_type=_matched_event_type(endpoint),
                                   parent_impl=endpoint.handle)
            node.add_waitable(handler)
            endpoint.event_handlers.append(handler)

    def _on_event(self, _info: object) -> None:
        self._callback()


class ReadyReporter:
    """
    Publish the node's name on ``/ready`` once each endpoint has matched enough peers.

    ``needs`` pairs a subscription with the publishers it must have matched, or a publisher
    with the subscriptions.  The counts are the node's own DDS matches
    (``get_publisher_count`` / ``get_subscription_count``), which a graph query from another
    node cannot tell: a run whose clock started when every endpoint was merely *discovered*
    lost an agent's first 1.7 s at the monitor.  The clock starts when every node is ready.

    The counts are checked at each matched event of the endpoints (:class:`MatchEvents`) and
    every :data:`READY_RECHECK_PERIOD_S`, so a waiting node sleeps.  With ``watch=False``
    (the per-agent nodes of a group, which no executor spins) the owner calls :meth:`check`
    (``follower_group.GROUP_READY_CHECK_PERIOD_S``).
    """

    def __init__(self, node: Node, needs: Sequence[Tuple[object, int]],
                 run_id: str = '', watch: bool = True, run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.needs = list(needs)
        self.ready = False
        #: Checks made so far (at events, at the period, by the owner).
        self.checks = 0
        text = run_frame(node.get_fully_qualified_name(), run_id)
        if run_key is not None:
            text = sign_text(run_key.channel(TOPIC_READY, run_id), text)
        self._msg = String(data=text)
        self._pub = node.create_publisher(String, TOPIC_READY, READY_QOS)
        self._timer = None
        if watch:
            MatchEvents(node, [e for e, _need in self.needs], self.check)
            steady = RosClock(clock_type=ClockType.STEADY_TIME)
            # Matches made before the handlers existed are events too: the middleware keeps
            # them until an executor takes them.
            self._timer = node.create_timer(READY_RECHECK_PERIOD_S, self.check, clock=steady)

    @staticmethod
    def matched(endpoint) -> int:
        """Peers an endpoint has matched."""
        if hasattr(endpoint, 'get_publisher_count'):
            return endpoint.get_publisher_count()
        return endpoint.get_subscription_count()

    def missing(self) -> List[str]:
        """Topics of the endpoints that lack peers, with ``have/need``."""
        return [f'{e.topic_name} {self.matched(e)}/{need}' for e, need in self.needs
                if self.matched(e) < need]

    def check(self) -> None:
        """Publish once when everything has matched, then stop checking."""
        if self.ready:
            return
        self.checks += 1
        missing = self.missing()
        if missing:
            self.node.get_logger().info(f'waiting for matches: {missing}',
                                        throttle_duration_sec=READY_LOG_PERIOD_S)
            return
        self.ready = True
        self._pub.publish(self._msg)
        if self._timer is not None:
            self._timer.cancel()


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


#: Wall seconds a node stays up once its part of the run is over: its reliable writers
#: deliver their last samples, and the monitor takes everyone's.
END_GRACE_S = 2.0
#: Wall seconds a node process, its recorded data saved (``on_exit``), may spend in rclpy's and
#: Fast DDS's teardown (``destroy_node``, shutdown, the interpreter's exit) before it is ended
#: with status 1 after dumping its stacks: that teardown can hang for good in rclpy's C++ code,
#: where no Python thread can end it (docs/performance.md).
TEARDOWN_LIMIT_S = 20.0
#: Wall seconds after the start of its grace period, and again after its spin has returned,
#: past which a node process still alive dumps every thread's Python stack to its log: a node
#: that does not end says where it is stuck.  Generous, so that a large monitor's final write
#: is not taken for a hang.
END_STACK_DUMP_S = 60.0


#: Wall seconds a saved node's ``destroy_node`` may take before the process ends with the
#: node's own status (:func:`destroy_saved_node`).  It destroys the node's endpoints and, in
#: the last node of a process, Fast DDS's participant, whose deletion can busy-spin with the
#: GIL held (eProsima/Fast-DDS#6513).  The normal teardown takes well under a second
#: (docs/performance.md).
PARTICIPANT_TEARDOWN_LIMIT_S = 2.0


def destroy_saved_node(node: 'RunNode', name: str) -> None:
    """
    Destroy a node whose data is saved; end the process if that does not return in time.

    A teardown still running after :data:`PARTICIPANT_TEARDOWN_LIMIT_S` ends the process
    with the node's ``exit_code`` (0 for a run that went well), as the run would have: the
    process has nothing left to lose.  Its peers then see its participant go by its lease
    (its endpoints are destroyed first, which they hear at once).  Python's and C's output
    buffers are flushed first; the ROS log file may lack its last lines (it is flushed
    every few seconds), the console has them.
    """
    status = node.exit_code or 0
    status = status if 0 <= status <= 255 else 1
    message = (f"[WARN] [{name}]: Fast DDS's participant teardown is still running after "
               f'{PARTICIPANT_TEARDOWN_LIMIT_S:g} s (eProsima/Fast-DDS#6513); the node saved '
               f'what it recorded, so the process ends now with status {status}')
    sys.stdout.flush()
    sys.stderr.flush()
    flush_c_streams()
    with ExitGuard(PARTICIPANT_TEARDOWN_LIMIT_S, status, message):
        node.destroy_node()


class RunEnd:
    """
    A node's own end of the run: :attr:`finished` completes ``grace_s`` after :meth:`begin`.

    A run started by hand, one ``ros2 run`` per node with no spawner, then ends by itself:
    each node ends once its part is over (the clock at the horizon, the leader and each
    follower after their final sample, the injector at the horizon, the monitor after the
    final record), and :func:`run_node` saves what the node recorded.

    A node that still takes in data after :meth:`begin` (the monitor working off what its
    readers hold) calls :meth:`progressed`: the end then waits until a whole grace period
    has passed without progress, not the grace period from :meth:`begin`.
    """

    def __init__(self, node: Node, grace_s: float = END_GRACE_S) -> None:
        self.node = node
        self.grace_s = grace_s
        self.finished = Future()
        self._timer = None
        #: Seconds after :meth:`begin` to dump the process's stacks; None: never (set by
        #: :func:`run_node` only, so that an in-process test does not dump pytest's).
        self.stack_dump_s: Optional[float] = None
        self._progressed = False

    def begin(self, why: str) -> None:
        """Start the grace period (once)."""
        if self._timer is not None or self.finished.done():
            return
        self.node.get_logger().info(f'{why}: ending once {self.grace_s:g} s pass without '
                                    'progress')
        if self.stack_dump_s is not None:
            # faulthandler's own C thread: it fires whether the executor, Fast DDS or the
            # interpreter's exit is stuck.
            faulthandler.dump_traceback_later(self.grace_s + self.stack_dump_s,
                                              file=sys.stderr)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._progressed = False
        self._timer = self.node.create_timer(self.grace_s, self._end, clock=steady)

    def progressed(self) -> None:
        """Note progress (one attribute set: cheap enough per message)."""
        self._progressed = True

    def end_now(self, why: str) -> None:
        """End at once (the node's part is complete; no grace period needed)."""
        if self.finished.done():
            return
        self.node.get_logger().info(f'{why}: ending now')
        if self._timer is not None:
            self._timer.cancel()
        self.finished.set_result(True)

    def _end(self) -> None:
        if self._progressed:
            # Progress within the last grace period: another one (the timer is periodic).
            self._progressed = False
            return
        self._timer.cancel()
        if not self.finished.done():
            self.finished.set_result(True)


class CallbackProfile:
    """
    CPU time of a node's callbacks and of chosen calls inside them (``profile_callbacks``).

    Each wrapped callable adds its calls and the thread CPU time they took
    (``time.thread_time``) under its name; :meth:`report` gives those and the process CPU
    time since the first call of ``start_on`` (the run window, start-up left out).  The
    numbers ``scripts/bench/profile_followers.py`` prints; off (nothing wrapped) by default.
    """

    def __init__(self, start_on: str) -> None:
        self.calls: Dict[str, List[float]] = {}
        self._start_on = start_on
        self._process_start: Optional[float] = None

    def wrap(self, name: str, fn: Callable) -> Callable:
        """Return ``fn`` timed under ``name``."""
        entry = self.calls.setdefault(name, [0, 0.0])

        def timed(*args, **kwargs):
            if self._process_start is None and name == self._start_on:
                self._process_start = time.process_time()
            t0 = time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                entry[0] += 1
                entry[1] += time.thread_time() - t0
        return timed

    def report(self) -> Dict[str, object]:
        """Return calls and CPU seconds per name, and process CPU seconds since the start."""
        window = (None if self._process_start is None
                  else time.process_time() - self._process_start)
        return {'process_cpu_s': window,
                'calls': {n: {'count': int(c), 'cpu_s': t} for n, (c, t) in self.calls.items()}}


#: Wall seconds between two checks of the writers on a node's topics.
WRITER_WATCH_PERIOD_S = 2.0
#: Longest one periodic check may look at the graph, [s] (it goes on with the next topics at
#: the next period).  ``count_publishers`` scans the whole ROS graph, so a check of
#: thousands of topics at once would hold the executor (docs/performance.md).
WRITER_WATCH_BUDGET_S = 0.02
#: How a writer seen only in the data is named in a report (``unattributed: <kind>``).
UNATTRIBUTED = 'unattributed'
#: Kinds of data evidence of a foreign writer (:meth:`WriterWatch.saw`).
SEEN_WITHOUT_RUN_ID = 'messages without the run id'
SEEN_CONFLICT = 'two different messages for one tick or time'


def seen_kind(reason: str) -> str:
    """Return the kind of data evidence of a decoder's refusal ``reason`` (WriterWatch.saw)."""
    return {RUN_ID: SEEN_WITHOUT_RUN_ID, BAD_MAC: SEEN_BAD_MAC}.get(reason, reason)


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
            sec, nanosec = divmod(stamp_ns, NANOSECONDS_PER_SECOND)
            tick = stamp_tick(Time(sec=sec, nanosec=nanosec), self.h, self.tag)
        if tick is None:
            raise DecodeError(RUN_ID)
        return tick


class WriterWatch:
    """
    Watch, for the whole run, that no topic of the run has a writer that is not the run's.

    Two tells.  The graph: ``expected`` maps each topic the node reads or writes to the
    number of publishers the run puts on it (1 for every sample, link and clock topic); a
    second run on the same ``ROS_DOMAIN_ID``, a stale process of an earlier run or a stray
    tool shows up as an extra publisher, looked for every :data:`WRITER_WATCH_PERIOD_S`
    (node names are logged; rclpy's EventsExecutor hands no message info, no publisher GID,
    to a callback, so a sample cannot be attributed to its writer one by one).  The data:
    the node calls :meth:`saw` for a message without the run's id or a second, different
    message for one key (:mod:`~mas_sync_ros.core.tells`), which only another writer sends.

    What it sees is logged (an error line per new topic and kind), kept for the node's
    statistics (:meth:`report`, :attr:`messages`) and published on ``/foreign_writers``
    whenever it changes, so the monitor's summary has the union over every node of the run,
    those on other hosts included; the clock refuses to start beside a foreign writer.  A
    node killed and restarted counts twice until its old participant's lease expires
    (about 20 s).
    """

    def __init__(self, node: Node, expected: Dict[str, int], run_id: str = '',
                 run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.expected = dict(expected)
        self.run_id = run_id
        # With a run key the reports carry its MAC (the monitor takes no other).
        self._channel = (None if run_key is None
                         else run_key.channel(TOPIC_FOREIGN_WRITERS, run_id))
        #: Topic -> the writers the graph showed on it (when more than the run's).
        self.foreign: Dict[str, List[str]] = {}
        self._next = 0
        #: Topic -> kind of data evidence -> messages.
        self.messages: Dict[str, Dict[str, int]] = {}
        self._published: Optional[str] = None
        self._changed = False
        self._pub = node.create_publisher(String, TOPIC_FOREIGN_WRITERS, FOREIGN_QOS)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(WRITER_WATCH_PERIOD_S, self.check_some, clock=steady)

    def writers(self, topic: str) -> List[str]:
        """Fully qualified names of the nodes publishing on ``topic``."""
        names = []
        for info in self.node.get_publishers_info_by_topic(topic):
            ns = info.node_namespace.rstrip('/')
            names.append(f'{ns}/{info.node_name}')
        return sorted(names)

    def saw(self, topic: str, kind: str) -> None:
        """Count a message on ``topic`` that only a foreign writer sends (``kind``: why)."""
        kinds = self.messages.setdefault(topic, {})
        first = kind not in kinds
        kinds[kind] = kinds.get(kind, 0) + 1
        if first:
            self._changed = True
            self.node.get_logger().error(
                f'{topic}: {kind}: a writer that is not of this run is writing on it')
            # At once, not at the next check: the run may end before it, and the monitor
            # writes its summary with the reports it has.  Once per new kind, so a flood
            # costs one message; the counts follow on the check's period.
            self.publish()

    def report(self) -> Dict[str, List[str]]:
        """Topic -> foreign writers: names from the graph, ``unattributed: <kind>`` else."""
        topics = sorted(set(self.foreign) | set(self.messages))
        return {t: sorted(set(self.foreign.get(t, [])) | {
            f'{UNATTRIBUTED}: {k}' for k in self.messages.get(t, {})}) for t in topics}

    def final_check(self) -> None:
        """Look once more at the end of the node, so what it reports is as of its end."""
        try:
            self.check()
        except Exception as exc:  # noqa: B902 - the graph may be gone; the record is not
            self.node.get_logger().warning(f'final check of the writers failed: {exc}')

    def check_some(self) -> None:
        """
        Look at the topics in turn for at most :data:`WRITER_WATCH_BUDGET_S` (at least one).

        The periodic check: with a few dozen topics it covers them all every period, as
        :meth:`check` does; with thousands it takes several periods for one round.
        """
        topics = list(self.expected)
        started = time.monotonic()
        for _ in range(len(topics)):
            self._next %= len(topics)
            self._check_topic(topics[self._next])
            self._next += 1
            if time.monotonic() - started > WRITER_WATCH_BUDGET_S:
                break
        self.publish()

    def check(self, topics: Optional[Sequence[str]] = None) -> Dict[str, List[str]]:
        """Look at every topic (or ``topics``) now; log and remember extra writers; publish."""
        for topic in self.expected if topics is None else topics:
            self._check_topic(topic)
        self.publish()
        return self.foreign

    def _check_topic(self, topic: str) -> None:
        want = self.expected[topic]
        if self.node.count_publishers(topic) <= want:
            return
        names = self.writers(topic)
        if len(names) <= want or self.foreign.get(topic) == names:
            return
        self.foreign[topic] = names
        self._changed = True
        self.node.get_logger().error(
            f'{topic} has {len(names)} publishers, the run has {want}: {names}; another '
            'run on this ROS_DOMAIN_ID or a stray node is writing on it')

    def publish(self) -> None:
        """Publish the report on ``/foreign_writers`` if it changed since the last one."""
        if not (self._changed or self.messages) or not self.node.context.ok():
            return
        text = json.dumps({'node': self.node.get_fully_qualified_name(), 'run_id': self.run_id,
                           'foreign': self.report(), 'messages': self.messages},
                          sort_keys=True)
        if text != self._published:
            self._pub.publish(String(data=text if self._channel is None
                                     else sign_json(self._channel, text)))
            self._published = text
        self._changed = False


def executor_kind() -> str:
    """Return the executor named by ``MAS_SYNC_EXECUTOR`` (EnvironmentVariableError if unknown)."""
    kind = os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR) or DEFAULT_EXECUTOR
    if kind not in EXECUTORS:
        raise EnvironmentVariableError(f'{EXECUTOR_ENV}: {kind!r} is not one of {EXECUTORS}')
    return kind


def make_executor(context) -> Executor:
    """
    Create the executor for this process's nodes.

    The EventsExecutor by default, the faster here with identical results
    (docs/performance.md); ``MAS_SYNC_EXECUTOR=single`` selects the other.
    """
    if executor_kind() == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


class StopRequest:
    """
    SIGINT / SIGTERM as a request to stop spinning, instead of a KeyboardInterrupt.

    rclpy's own handler raises KeyboardInterrupt wherever the main thread is; under the
    EventsExecutor that is inside a callback, where it is logged as a fatal callback error.
    Here the handler only sets a flag (safe in a signal handler: no lock, no rcl call), which
    :func:`spin_nodes` checks between waits of at most ``SPIN_UNTIL_TIMEOUT_S``.  (The
    EventsExecutor supports no guard condition that could wake it sooner.)  Use with
    ``rclpy.init(signal_handler_options=SignalHandlerOptions.NO)``.
    """

    def __init__(self) -> None:
        self.signum: Optional[int] = None
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}

    def _on_signal(self, signum, _frame) -> None:
        self.signum = signum

    @property
    def requested(self) -> bool:
        """Whether a stop signal has arrived."""
        return self.signum is not None

    def restore(self) -> None:
        """Put back the previous signal handlers."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def spin_nodes(nodes: Sequence[Node], stop: StopRequest,
               done: Optional[Future] = None) -> None:
    """
    Spin ``nodes`` with one executor until a stop signal, shutdown, or ``done`` completes.

    ``done`` is a node's own end (the clock's ``finished``).  The executor is chosen by
    :func:`make_executor`.
    """
    context = nodes[0].context
    end = Future() if done is None else done
    executor = make_executor(context)
    for node in nodes:
        executor.add_node(node)
    try:
        while not end.done() and not stop.requested and context.ok():
            executor.spin_until_future_complete(end, timeout_sec=SPIN_UNTIL_TIMEOUT_S)
    finally:
        executor.shutdown()


class RunNode(Node):
    """
    A node of a run, as :func:`run_node` runs it and :func:`check_configuration` checks it.

    Every node of the package is one; the defaults are those of a node that has none of it
    (the class attributes stand until the node sets its own in its ``__init__``).
    """

    #: Completes when the node's part of the run is over (None: spun until a stop signal).
    finished: Optional[Future] = None
    #: The node's own end of the run (None: it has none, the clock ends by ``finished``).
    run_end: Optional[RunEnd] = None
    #: The process's status once the node has ended (0: the run went well).
    exit_code: int = 0
    #: The node's readiness report on ``/ready`` (None: it has none, or several).
    ready: Optional[ReadyReporter] = None

    def on_exit(self) -> None:
        """Save what the node recorded (called before ``destroy_node``; nothing by default)."""

    def hosted_agents(self) -> Tuple[int, ...]:
        """Return the agent ids this process hosts (none but in a follower's)."""
        return ()

    def ready_reporters(self) -> List[ReadyReporter]:
        """Return the readiness reports the clock waits for from this process."""
        return [] if self.ready is None else [self.ready]


#: What a user's mistake raises while a node starts (bad scenario, environment variable or
#: run directory, a ``-p`` value out of its declared range or of the wrong type): logged as
#: one FATAL line, exit status 2.
CONFIG_ERRORS = (ConfigurationError, InvalidParameterValueException,
                 InvalidParameterTypeException, ParameterUninitializedException)


def config_error_message(exc: Exception) -> str:
    """One line for a :data:`CONFIG_ERRORS` exception (rclpy's say which parameter)."""
    text = ' '.join(str(exc).split())
    return text if isinstance(exc, ConfigurationError) else f'invalid parameter: {text}'


#: Modules a node process never runs, refused while :func:`lean_imports` preloads their
#: importers.  ``rosidl_generator_py/__init__.py`` imports its code generator
#: (``generate_py_impl``: lark, empy, rosidl_parser's grammar, hashlib) next to
#: ``import_type_support``, which every message class imports when rclpy first uses it; a
#: failed import of the generator is caught there (a debug log line).  ``_hashlib`` is
#: OpenSSL's libcrypto: ``numpy.random`` imports ``secrets``, thus ``hmac`` and ``hashlib``,
#: which use CPython's own digests without it (same results).  What each saves is in
#: docs/performance.md.
LEAN_REFUSED = ('rosidl_generator_py.generate_py_impl', '_hashlib')
#: What :func:`lean_imports` imports while :data:`LEAN_REFUSED` are refused.
LEAN_PRELOADED = ('rosidl_generator_py', 'hashlib', 'hmac')


def lean_imports() -> None:
    """
    Import :data:`LEAN_PRELOADED` without :data:`LEAN_REFUSED`, then allow those again.

    Only modules that nothing has imported yet are refused (an entry of None in
    ``sys.modules`` makes an import raise ImportError); the entries are removed afterwards,
    so a later explicit import of a refused module still works.  Called first by
    :func:`run_node`, in node processes only.
    """
    refused = [m for m in LEAN_REFUSED if m not in sys.modules]
    for module in refused:
        sys.modules[module] = None
    try:
        for module in LEAN_PRELOADED:
            try:
                __import__(module)
            except ImportError:  # pragma: no cover - an rclpy without rosidl_generator_py
                pass
    finally:
        for module in refused:
            if sys.modules.get(module, False) is None:
                del sys.modules[module]


def _unfinished_node(exc: BaseException) -> Optional[Node]:
    """
    Return the node whose ``__init__`` raised ``exc`` (None if none).

    Every node's ``__init__`` makes its rclpy node first (``super().__init__``), so the
    node exists, with its name and namespace (a follower's from its ``agent_id``), in the
    frames of the traceback even though the factory never returned it.
    """
    tb = exc.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get('self')
        if isinstance(candidate, Node) and tb.tb_frame.f_code.co_name == '__init__':
            return candidate
        tb = tb.tb_next
    return None


def _tell_the_clock(exc: BaseException, line: str) -> None:
    """Announce that the node which raised ``exc`` while being made cannot start."""
    node = _unfinished_node(exc)
    if node is None:
        return
    # The refusal line is logged already: whatever fails here, the node exits with it.
    try:
        announce_start_refusal(node, line)
        node.destroy_node()
    except Exception:  # noqa: B902 (a node half made by rclpy itself may not publish)
        pass


def run_node(factory: Callable[[], RunNode], name: str, args=None,
             tells_clock: bool = True) -> None:
    """
    Jazzy's ``main()`` idiom for one node: init, spin, clean up whatever happens.

    ``factory`` makes a :class:`RunNode`: its ``finished`` ends the spin, its ``on_exit()``
    saves what it recorded before ``destroy_node``, its ``exit_code`` is the process's status
    once it has ended, and with a ``run_end`` its exit path is guarded against a teardown
    that hangs.  A ConfigurationError (bad parameters, scenario, environment variable or
    run directory) or a parameter rclpy refuses (out of its declared range, wrong type) is logged
    as one fatal line and exits with status 2, without a traceback.  A middleware other than
    Fast DDS is refused the same way, earlier: when this package is imported, before rclpy
    is (``mas_sync_ros/nodes/__init__.py``).  A node that cannot be made tells the run's
    clock why before it exits (``tells_clock``; the clock itself has no one to tell), so
    that a run started by hand ends instead of waiting for it.
    """
    lean_imports()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    node = None
    try:
        executor_kind()  # an unknown executor is a clear error before anything starts
        node = factory()
        if node.run_end is not None:
            node.run_end.stack_dump_s = END_STACK_DUMP_S
        spin_nodes([node], stop, node.finished)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except CONFIG_ERRORS as exc:
        line = config_error_message(exc)
        rclpy.logging.get_logger(name).fatal(line)
        if node is None and tells_clock:
            _tell_the_clock(exc, line)
        raise SystemExit(NODE_EXIT_CONFIG)
    except Exception as exc:
        if node is None and tells_clock:  # an error while it was made: the run lacks it
            _tell_the_clock(exc, f'died at its start: {type(exc).__name__}: {exc}')
        raise
    finally:
        if node is not None and node.run_end is not None:
            # From here on, the exit path (on_exit, destroy_node, shutdown, the interpreter's
            # own exit) is what could hang; the dump runs in faulthandler's C thread.
            faulthandler.dump_traceback_later(END_STACK_DUMP_S, file=sys.stderr)
        if node is not None:
            node.on_exit()
            if node.run_end is not None:
                # Saved: what is left cannot lose data, so a hang there ends the process
                # (faulthandler's C thread: it fires while rclpy's C++ code holds the GIL).
                faulthandler.dump_traceback_later(TEARDOWN_LIMIT_S, exit=True,
                                                  file=sys.stderr)
                destroy_saved_node(node, name)
            else:
                node.destroy_node()
        stop.restore()
        rclpy.try_shutdown()
    # A node that ended its run with a failure (the clock refusing to start) says so.
    if node is not None and node.exit_code:
        raise SystemExit(node.exit_code)
