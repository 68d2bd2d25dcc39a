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

from typing import Dict, List

from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

from .common import (declare_scenario_parameters, describe, MAX_LEAD_TICKS, run_node,
                     SEEN_CONFLICT, SEEN_WITHOUT_RUN_ID, WriterWatch)
from .configcheck import ConfigAuthority
from ..ros.codec import parse_done_frame, peek_header
from ..ros.headers import base_frame, clock_tag, LEADER_FRAME, NANOSECONDS_PER_SECOND, tick_stamp
from ..ros.topics import (agent_namespace, agent_state_topic, CLOCK_QOS, READY_READER_QOS,
                          STATE_QOS, TICK_DONE_READER_QOS, TOPIC_CLOCK, TOPIC_LEADER_STATE,
                          TOPIC_LINKS, TOPIC_READY, TOPIC_TICK_DONE)

#: Exit status of a clock that refused to start because the run's topics have foreign writers.
EXIT_FOREIGN_WRITERS = 1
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
#: Distinct completion frames remembered (a hostile writer cannot grow the cache further).
MAX_DONE_FRAMES = 4096


class ClockNode(Node):
    """Publishes ``/clock`` in lockstep with the agents, or at a fixed real-time factor."""

    def __init__(self, **kwargs) -> None:
        super().__init__('clock', **kwargs)
        self.declare_parameter('real_time_factor', 1.0, describe(
            'sim seconds per wall second in realtime mode', float_range=(1e-3, 1e3)))
        self.declare_parameter('tick_timeout', 3.0, describe(
            'lockstep: wall seconds to wait for a silent agent (the followers wait for its '
            'samples as long, then their sample_timeout) [s]', read_only=False,
            float_range=(0.01, 600.0)))
        self.declare_parameter('start_timeout', 300.0, describe(
            'wall seconds to wait for every node to appear before starting anyway [s]',
            float_range=(0.0, 3600.0)))
        self.declare_parameter('settle_time', 1.0, describe(
            'wall seconds between discovery complete and t = 0 [s]',
            float_range=(0.0, 60.0)))
        scenario = declare_scenario_parameters(self)
        self.mode = self.get_parameter('mode').value
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        self.n_agents = scenario.n_agents
        self.run_id = self.get_parameter('run_id').value
        self.clock_tag = clock_tag(self.run_id)
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.pub = self.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
        self.tick = -1
        self.done = False
        self.finished = Future()
        self.started_wall = self._wall()
        self.discovered_wall = None
        self.tick_wall = 0.0
        self.last_seen: Dict[int, int] = {}
        self.last_heard_wall: Dict[int, float] = {}
        self.skipped: Dict[int, bool] = {}
        self.future_samples = 0
        self.exit_code = 0
        self.refused_wall = None
        self.watch = WriterWatch(self, {
            TOPIC_CLOCK: 1, TOPIC_LINKS: 1, TOPIC_LEADER_STATE: 1,
            **{agent_state_topic(i): 1 for i in range(1, self.n_agents + 1)}}, self.run_id)
        self.rejected = 0
        # The leader's samples arrive serialized (raw): the clock needs a sample's sender
        # and tick only, which the header holds (frame id; stamp = tick x h).
        self.create_subscription(JointState, TOPIC_LEADER_STATE,
                                 self.on_leader, STATE_QOS, raw=True)
        self.create_subscription(Header, TOPIC_TICK_DONE, self.on_done, TICK_DONE_READER_QOS,
                                 raw=True)
        self.h_ns = int(round(self.h * NANOSECONDS_PER_SECOND))
        # Completion frames seen (frame -> agent ids) and which frame reports each agent: the
        # first frame to claim an agent owns it, a different one claiming it is refused.
        self.done_frames: Dict[str, tuple] = {}
        self.owner: Dict[int, str] = {}
        self.foreign_claims = 0
        # Participants whose sample of the current tick has not come (lockstep barrier).
        self.awaited = set()
        # Every node reports on /ready when its own endpoints have matched (ReadyReporter).
        self.expected_ready = {'/leader', '/fault_injector', '/monitor'} | {
            f'{agent_namespace(i)}/follower' for i in range(1, self.n_agents + 1)}
        self.ready_nodes = set()
        self.create_subscription(String, TOPIC_READY, self.on_ready, READY_READER_QOS)
        # Realtime: check at least twice per tick, so that ticks go out one by one.
        period = CHECK_PERIOD_S if self.mode == 'lockstep' else min(CHECK_PERIOD_S, self.h / 2)
        self.create_timer(period, self.on_check, clock=self.steady)
        # Every node of the run compares its configuration with this one (configcheck.py).
        self.config = ConfigAuthority(self, scenario, self.get_parameter('seed').value,
                                      self.mode, started=lambda: self.tick >= 0,
                                      on_refused=self._refuse, run_id=self.run_id)
        self.get_logger().info(f'{self.mode} clock for {scenario.name}: {self.n_agents} agents,'
                               f' h = {self.h} s, {self.last_tick} ticks')

    def _refuse(self, status: int, why: str) -> None:
        """End without starting: a node of the run has another configuration."""
        self.exit_code = status
        self.done = True
        # The refusal is announced (latched): a moment for it to reach every node.
        self.refused_wall = self._wall()

    def _wall(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _topics_ready(self) -> List[str]:
        """Return what the start waits for: the nodes that have not reported on /ready."""
        not_ready = self.expected_ready - self.ready_nodes
        if not not_ready:
            return []
        return [f'{TOPIC_READY} ({len(not_ready)} nodes not matched yet, e.g. '
                f'{sorted(not_ready)[:3]})']

    def on_ready(self, msg: String) -> None:
        """Note a node whose endpoints have all matched."""
        name = base_frame(msg.data, self.run_id)
        if name is None:
            self.rejected += 1
            self.watch.saw(TOPIC_READY, SEEN_WITHOUT_RUN_ID)
            return
        self.ready_nodes.add(name)

    def _publish(self, tick: int) -> None:
        self.tick = tick
        self.tick_wall = self._wall()
        self.awaited = {s for s in range(self.n_agents + 1)
                        if self.last_seen.get(s, -1) < tick and not self.skipped.get(s)}
        if tick == self.last_tick:
            # The findings as of the end go out before the tick that ends the run: the
            # monitor writes its summary once that tick's records are in.
            self.watch.final_check()
        msg = Clock()
        msg.clock = tick_stamp(tick, self.h, self.clock_tag)
        self.pub.publish(msg)
        if tick == self.last_tick:
            self.done = True

    def _tick_of(self, msg: bytes, topic: str):
        """
        Return ``(tick, frame)`` of a serialized message starting with a Header (None: refused).

        The frame without the run's id; a message without it is refused and reported.
        """
        try:
            stamp_ns, frame = peek_header(msg)
        except ValueError:
            self.rejected += 1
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
        self._note(0, tick)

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
        for a in ids:
            owner = self.owner.setdefault(a, frame)
            if owner != frame:
                # Another writer reports this agent (a foreign run, a stray process).
                self.foreign_claims += 1
                self.rejected += 1
                self.watch.saw(TOPIC_TICK_DONE, SEEN_CONFLICT)
                self.get_logger().warning(
                    f'{TOPIC_TICK_DONE}: {frame!r} reports agent {a}, which {owner!r} reports '
                    f'({self.foreign_claims} refused so far)',
                    throttle_duration_sec=WAITING_LOG_PERIOD_S)
                return
        for a in ids:
            self._note(a, tick)

    def _note(self, src: int, tick: int) -> None:
        """Participant ``src`` (0: the leader) has published ``tick``; advance if all are in."""
        if tick > self.tick + 1 + MAX_LEAD_TICKS:
            # No participant can be further ahead than the leader's lead: a tick from the
            # future would make the clock stop waiting for this participant for good.
            self.future_samples += 1
            self.get_logger().warning(
                f'participant {src}: ignored a sample of tick {tick} at clock tick '
                f'{self.tick} ({self.future_samples} so far)',
                throttle_duration_sec=WAITING_LOG_PERIOD_S)
            return
        self.last_seen[src] = max(self.last_seen.get(src, -1), tick)
        if tick >= self.tick:
            self.awaited.discard(src)
        # A skipped participant is back once it is current, not when an old sample of the
        # ticks it missed turns up (a process resumed after a stop publishes those first).
        if self.skipped.get(src) and tick >= self.tick:
            del self.skipped[src]
            self.get_logger().info(f'participant {src} is back at tick {tick}')
        if self.mode == 'lockstep' and not self.awaited:
            self._try_advance()

    def _try_advance(self) -> None:
        if self.tick < 0 or self.done:
            return
        if self.awaited:
            if self._wall() - self.tick_wall <= self.get_parameter('tick_timeout').value:
                return
            waiting = sorted(self.awaited)
            for s in waiting:
                self.skipped[s] = True
            self.get_logger().warning(f'tick {self.tick}: no sample from {waiting}; going on '
                                      'without them until they publish again')
        self._publish(self.tick + 1)

    def on_check(self) -> None:
        """Start-up barrier, lockstep timeouts, realtime ticking, and exit at the horizon."""
        now = self._wall()
        if self.refused_wall is not None:
            # Up until every node of the run has been heard (then it has the refusal too),
            # so that none started later waits for a clock that is gone.
            heard_all = (self.expected_ready <= self.config.heard
                         and now - self.config.last_new_wall > REFUSAL_GRACE_S)
            if (heard_all or now - self.refused_wall > REFUSAL_LINGER_S) \
                    and not self.finished.done():
                self.finished.set_result(-1)
            return
        if self.done:
            if now - self.tick_wall > 0.5:
                if not self.finished.done():
                    wall = self.tick_wall - self.realtime_origin
                    self.get_logger().info(
                        f'horizon reached at tick {self.tick}: {wall:.3f} s wall from t = 0 '
                        f'(real-time factor {self.tick * self.h / max(wall, 1e-9):.3f}); '
                        f'{self.rejected} samples rejected')
                    self.finished.set_result(self.tick)
            return
        if self.tick < 0:
            missing = self._topics_ready()
            if missing and now - self.started_wall < self.get_parameter('start_timeout').value:
                self.get_logger().info(f'start-up: waiting for {len(missing)}: {missing[:4]}',
                                       throttle_duration_sec=WAITING_LOG_PERIOD_S)
                return
            if self.discovered_wall is None:
                self.discovered_wall = now
                if missing:
                    self.get_logger().warning(
                        f'starting after {now - self.started_wall:.2f} s without {missing}')
                else:
                    self.get_logger().info(f'all nodes discovered after '
                                           f'{now - self.started_wall:.2f} s')
            if now - self.discovered_wall < self.get_parameter('settle_time').value or \
                    now - self.started_wall < FOREIGN_WINDOW_S:
                return
            # The run's follower processes are writing completions by now (each reported its
            # writer matched): any further writer is foreign.
            self.watch.expected[TOPIC_TICK_DONE] = self.count_publishers(TOPIC_TICK_DONE)
            self.watch.expected[TOPIC_READY] = self.count_publishers(TOPIC_READY)
            foreign = self.watch.check()
            if foreign:
                # Two runs on one domain corrupt each other silently: refuse to start.
                self.get_logger().fatal(
                    f'refusing to start: {len(foreign)} topics of this run have writers that '
                    f"are not the run's (e.g. {next(iter(foreign))}: "
                    f'{next(iter(foreign.values()))}); another run or a stray node is on '
                    'this ROS_DOMAIN_ID: choose another one')
                self.exit_code = EXIT_FOREIGN_WRITERS
                self.done = True
                self.finished.set_result(-1)
                return
            self.realtime_origin = now
            self._publish(0)
            return
        if self.mode == 'lockstep':
            self._try_advance()
        else:
            factor = self.get_parameter('real_time_factor').value
            due = int((now - self.realtime_origin) * factor / self.h)
            if due > self.tick:
                self._publish(min(due, self.last_tick))


def main(args=None) -> None:
    """Run the clock (``ros2 run mas_sync_ros clock --ros-args -p mode:=lockstep``)."""
    run_node(ClockNode, 'clock', args)


if __name__ == '__main__':
    main()
