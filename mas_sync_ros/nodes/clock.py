"""
Clock node: the shared time of a run, published on ``/clock``.

``lockstep``: sim time advances by one control period only when the leader has published its
sample of the current tick and every live agent's process has reported the tick done on
``/tick_done`` (an agent silent for ``tick_timeout`` wall seconds is skipped until it reports
again), so a run is deterministic and reproduces the simulator's sampled mode.  The clock
hears one completion per follower process and tick, not the agents' samples.

Tick 0 is published once every node of the run has reported on ``/ready`` that its own
endpoints have matched (each counts its own DDS matches, which works across hosts and is what
a node can actually send to), then ``settle_time`` later.  ``realtime``: sim time follows
the wall clock times ``real_time_factor``, tick by tick, whatever the agents do.  The node
exits at the horizon.
"""

from __future__ import annotations

from typing import Dict, Optional

from rclpy.clock import Clock as RosClock, ClockType
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from .common import log_note
from .configcheck import ConfigAuthority, SEEN_BAD_MAC
from .lifecycle import run_node, RunNode
from .parameters import declare_run_parameters
from .writers import SEEN_CONFLICT, seen_kind, SEEN_WITHOUT_RUN_ID, WriterWatch
from ..core.barrier import BarrierConfig, BarrierStep, TickBarrier
from ..core.codes import NODE_EXIT_REFUSED
from ..core.params import CLOCK, MAX_LEAD_TICKS
from ..core.runkey import open_text
from ..core.stamps import clock_seconds, NANOSECONDS_PER_SECOND
from ..ros.cdr import encode_header, parse_done_frame, peek_header
from ..ros.headers import (base_frame, CLOCK_FRAME, clock_tag, LEADER_FRAME, run_frame,
                           tick_stamp)
from ..ros.messages import BAD_MAC, DecodeError
from ..ros.topics import (agent_namespace, agent_state_topic, CLOCK_QOS, READY_READER_QOS,
                          STATE_QOS, TICK_DONE_READER_QOS, TOPIC_CLOCK, TOPIC_CLOCK_AUTH,
                          TOPIC_LEADER_STATE, TOPIC_LINKS, TOPIC_READY, TOPIC_TICK_DONE)

#: Wall seconds between log lines while the start-up barrier waits.
WAITING_LOG_PERIOD_S = 5.0
#: Period of the wall-clock timer that checks start-up and timeouts, [s].
CHECK_PERIOD_S = 0.02
#: Wall seconds from the clock's start before it looks for another run's writers and may
#: publish t = 0: a participant of another run on the domain can take up to Fast DDS's 3 s
#: announcement period to be discovered (measured: 2.7 s after its start), so a check 1 s
#: after the own nodes are found can miss it.
FOREIGN_WINDOW_S = 3.5
#: After refusing a run the clock stays up until every node of the run has announced itself
#: and ``REFUSAL_GRACE_S`` more (for the refusal to reach it), or ``REFUSAL_LINGER_S`` at
#: most, [s]: nodes started by hand come up over many seconds.
REFUSAL_GRACE_S = 1.0
REFUSAL_LINGER_S = 60.0
#: Wall seconds from publishing the last tick to logging the horizon and ending, [s].
HORIZON_LINGER_S = 0.5
#: Distinct completion frames remembered (a hostile writer cannot grow the cache further).
MAX_DONE_FRAMES = 4096
#: While the start waits: how often the ROS graph is looked at for nodes of the run that have
#: gone, and how long one must be absent to count as gone (not a discovery hiccup), [s].
GRAPH_CHECK_PERIOD_S = 1.0
GONE_CONFIRM_S = 2.0


class ClockNode(RunNode):
    """Publishes ``/clock`` in lockstep with the agents, or at a fixed real-time factor."""

    def __init__(self, **kwargs) -> None:
        super().__init__('clock', **kwargs)
        scenario = declare_run_parameters(self, CLOCK)
        self.mode = self.get_parameter('mode').value
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        self.n_agents = scenario.n_agents
        self.run_id = self.get_parameter('run_id').value
        self.clock_tag = clock_tag(self.run_id)
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.pub = self.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
        # With a run key: every tick also on /clock/auth with its MAC (the nodes' ticks), and
        # every message the clock reads verified on its topic's channel.
        key = self.run_key
        self.channels = {topic: None if key is None else key.channel(topic, self.run_id)
                         for topic in (TOPIC_CLOCK_AUTH, TOPIC_LEADER_STATE, TOPIC_TICK_DONE,
                                       TOPIC_READY)}
        self.auth_pub = (None if key is None else
                         self.create_publisher(Header, TOPIC_CLOCK_AUTH, CLOCK_QOS))
        self.clock_frame = run_frame(CLOCK_FRAME, self.run_id)
        self.finished = Future()
        # The decisions (core/barrier.py): every node reports on /ready when its own
        # endpoints have matched (ReadyReporter), then the lockstep barrier or the wall clock.
        self.barrier = TickBarrier(BarrierConfig(
            n_agents=self.n_agents, last_tick=self.last_tick, control_period=self.h,
            must_be_ready=frozenset({'/leader', '/fault_injector', '/monitor'} | {
                f'{agent_namespace(i)}/follower' for i in range(1, self.n_agents + 1)}),
            lockstep=self.mode == 'lockstep',
            real_time_factor=self.get_parameter('real_time_factor').value,
            max_lead_ticks=MAX_LEAD_TICKS,
            start_timeout=self.get_parameter('start_timeout').value,
            settle_time=self.get_parameter('settle_time').value,
            start_window=FOREIGN_WINDOW_S, ready_topic=TOPIC_READY), self._wall())
        self.exit_code = 0
        self.refused_wall: Optional[float] = None
        self.graph_wall = self._wall()
        self.watch = WriterWatch(self, {
            TOPIC_CLOCK: 1, TOPIC_LINKS: 1, TOPIC_LEADER_STATE: 1,
            **({} if key is None else {TOPIC_CLOCK_AUTH: 1}),
            **{agent_state_topic(i): 1 for i in range(1, self.n_agents + 1)}}, self.run_id, key)
        self.rejected = 0
        # The leader's samples arrive serialized (raw): the clock needs a sample's sender
        # and tick only, which the header holds (frame id; stamp = tick x h).
        self.create_subscription(JointState, TOPIC_LEADER_STATE,
                                 self.on_leader, STATE_QOS, raw=True)
        self.create_subscription(Header, TOPIC_TICK_DONE, self.on_done, TICK_DONE_READER_QOS,
                                 raw=True)
        self.h_ns = int(round(self.h * NANOSECONDS_PER_SECOND))
        # Completion frames parsed (frame -> agent ids); which frame owns an agent is the
        # barrier's.
        self.done_frames: Dict[str, tuple] = {}
        self.create_subscription(String, TOPIC_READY, self.on_ready, READY_READER_QOS)
        # Realtime: check at least twice per tick, so that ticks go out one by one.
        period = CHECK_PERIOD_S if self.mode == 'lockstep' else min(CHECK_PERIOD_S, self.h / 2)
        self.create_timer(period, self.on_check, clock=self.steady)
        # Every node of the run compares its configuration with this one (configcheck.py).
        self.config = ConfigAuthority(self, scenario, self.get_parameter('seed').value,
                                      self.mode, started=lambda: self.barrier.tick >= 0,
                                      on_refused=self._refuse, run_id=self.run_id,
                                      run_key=key)
        self.get_logger().info(f'{self.mode} clock for {scenario.name}: {self.n_agents} agents,'
                               f' h = {self.h} s, {self.last_tick} ticks')

    def _refuse(self, status: int, why: str) -> None:
        """End without starting: a node of the run has another configuration."""
        self.exit_code = status
        self.barrier.stop()
        # The refusal is announced (latched): a moment for it to reach every node.
        self.refused_wall = self._wall()

    def _wall(self) -> float:
        return clock_seconds(self.steady)

    def on_ready(self, msg: String) -> None:
        """Note a node whose endpoints have all matched."""
        text = msg.data
        channel = self.channels[TOPIC_READY]
        if channel is not None:
            text = open_text(channel, text)
            if text is None:
                self.rejected += 1
                self.watch.saw(TOPIC_READY, SEEN_BAD_MAC)
                return
        name = base_frame(text, self.run_id)
        if name is None:
            self.rejected += 1
            self.watch.saw(TOPIC_READY, SEEN_WITHOUT_RUN_ID)
            return
        self.barrier.on_ready(name)

    def _apply(self, step: BarrierStep) -> None:
        """Publish and log what the barrier decided."""
        for note in step.notes:
            log_note(self.get_logger(), note, WAITING_LOG_PERIOD_S)
        for tick in step.published:
            if tick == self.last_tick:
                # The findings as of the end go out before the tick that ends the run: the
                # monitor writes its summary once that tick's records are in.
                self.watch.final_check()
            msg = Clock()
            msg.clock = tick_stamp(tick, self.h, self.clock_tag)
            if self.auth_pub is not None:
                # First: the nodes tick on it; /clock is for ROS tools.
                self.auth_pub.publish(encode_header(
                    msg.clock.sec * NANOSECONDS_PER_SECOND + msg.clock.nanosec,
                    self.clock_frame, self.channels[TOPIC_CLOCK_AUTH]))
            self.pub.publish(msg)

    def _tick_of(self, msg: bytes, topic: str):
        """
        Return ``(tick, frame)`` of a serialized message starting with a Header (None: refused).

        The frame without the run's id; a message without it is refused and reported.
        """
        try:
            stamp_ns, frame = peek_header(msg, self.channels[topic])
        except DecodeError as err:
            self.rejected += 1
            if err.reason == BAD_MAC:
                self.watch.saw(topic, seen_kind(err.reason))
            return None, None
        frame = base_frame(frame, self.run_id)
        if frame is None:
            self.rejected += 1
            self.watch.saw(topic, SEEN_WITHOUT_RUN_ID)
            return None, None
        tick = (stamp_ns + self.h_ns // 2) // self.h_ns
        if abs(stamp_ns - tick * self.h_ns) > 1:
            self.rejected += 1  # not on the tick grid
            return None, None
        return tick, frame

    def on_leader(self, msg: bytes) -> None:
        """Note the leader's newest tick; advance if all are in."""
        tick, frame = self._tick_of(msg, TOPIC_LEADER_STATE)
        if tick is None:
            return
        if frame != LEADER_FRAME:
            self.rejected += 1  # not the leader's
            return
        self._apply(self.barrier.on_leader(tick, self._wall()))

    def on_done(self, msg: bytes) -> None:
        """Note a follower process's completed tick for each of its agents."""
        tick, frame = self._tick_of(msg, TOPIC_TICK_DONE)
        if tick is None:
            return
        ids = self.done_frames.get(frame)
        if ids is None:
            try:
                ids = parse_done_frame(frame, self.n_agents)
            except ValueError:
                self.rejected += 1
                return
            if len(self.done_frames) < MAX_DONE_FRAMES:
                self.done_frames[frame] = ids
        step = self.barrier.on_done(frame, ids, tick, self._wall())
        if step.conflict is not None:
            # Another writer reports this agent (a foreign run, a stray process).
            self.rejected += 1
            self.watch.saw(TOPIC_TICK_DONE, SEEN_CONFLICT)
            self.get_logger().warning(
                f'{TOPIC_TICK_DONE}: {frame!r} reports agent {step.conflict[1]}, which '
                f'{step.conflict[2]!r} reports ({self.barrier.foreign_claims} refused so far)',
                throttle_duration_sec=WAITING_LOG_PERIOD_S)
        self._apply(step)

    def on_check(self) -> None:
        """Start-up barrier, lockstep timeouts, realtime ticking, and exit at the horizon."""
        now = self._wall()
        if self.refused_wall is not None:
            # Up until every node of the run has been heard (then it has the refusal too),
            # so that none started later waits for a clock that is gone.
            heard_all = (self.barrier.config.must_be_ready <= self.config.heard
                         and now - self.config.last_new_wall > REFUSAL_GRACE_S)
            if (heard_all or now - self.refused_wall > REFUSAL_LINGER_S) \
                    and not self.finished.done():
                self.finished.set_result(-1)
            return
        barrier = self.barrier
        if barrier.tick < 0 and now - self.graph_wall >= GRAPH_CHECK_PERIOD_S:
            self.graph_wall = now
            if self._gone_before_start(now):
                return
        if barrier.done:
            if now - barrier.tick_wall > HORIZON_LINGER_S and not self.finished.done():
                wall = barrier.tick_wall - barrier.origin_wall
                self.get_logger().info(
                    f'horizon reached at tick {barrier.tick}: {wall:.3f} s wall from t = 0 '
                    f'(real-time factor {barrier.tick * self.h / max(wall, 1e-9):.3f}); '
                    f'{self.rejected} samples rejected')
                self.finished.set_result(barrier.tick)
            return
        step = barrier.on_timer(now, self.get_parameter('tick_timeout').value)
        if step.check_start:
            self._apply(step)
            step = self._start_or_refuse(now)
        self._apply(step)

    def _gone_before_start(self, now: float) -> bool:
        """Refuse the run if a node it needs has left the graph before the start."""
        present = {f'{ns.rstrip("/")}/{name}'
                   for name, ns in self.get_node_names_and_namespaces()}
        gone = self.barrier.on_graph(present, now, GONE_CONFIRM_S)
        if not gone:
            return False
        failed = self.config.failed.get(gone[0])
        self.config.refuse_run(
            f'refusing to start: {gone[0]} has gone before the start '
            + (f'({failed})' if failed else '(its process ended; its output says why)')
            + ('' if len(gone) == 1 else f', and {len(gone) - 1} more ({gone[1:4]})')
            + '; the run cannot go on without it', NODE_EXIT_REFUSED)
        return True

    def _start_or_refuse(self, now: float) -> BarrierStep:
        """Tick 0, unless the run's topics have writers that are not the run's."""
        # The run's follower processes are writing completions by now (each reported its
        # writer matched): any further writer is foreign.
        self.watch.expected[TOPIC_TICK_DONE] = self.count_publishers(TOPIC_TICK_DONE)
        self.watch.expected[TOPIC_READY] = self.count_publishers(TOPIC_READY)
        foreign = self.watch.check()
        if not foreign:
            return self.barrier.start(now)
        # Two runs on one domain corrupt each other silently: refuse to start.
        self.get_logger().fatal(
            f'refusing to start: {len(foreign)} topics of this run have writers that '
            f"are not the run's (e.g. {next(iter(foreign))}: "
            f'{next(iter(foreign.values()))}); another run or a stray node is on '
            'this ROS_DOMAIN_ID: choose another one')
        self.exit_code = NODE_EXIT_REFUSED
        self.barrier.stop()
        self.finished.set_result(-1)
        return BarrierStep()


def main(args=None) -> None:
    """Run the clock (``ros2 run mas_sync_ros clock --ros-args -p mode:=lockstep``)."""
    run_node(ClockNode, 'clock', args, tells_clock=False)


if __name__ == '__main__':
    main()
