"""A node process's life: init, spin, stop on a signal, save, tear down (``run_node``)."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
from typing import Callable, List, Optional, Sequence, Tuple

import rclpy
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .configcheck import announce_start_refusal
from .exitguard import ExitGuard, flush_c_streams
from .readiness import ReadyReporter
from ..core.codes import NODE_EXIT_CONFIG
from ..core.errors import ConfigurationError, EnvironmentVariableError
from ..core.runkey import RunKey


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
    #: The run's key (None: no key; ``declare_run_parameters`` sets it from ``run_key_file``).
    run_key: Optional[RunKey] = None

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
