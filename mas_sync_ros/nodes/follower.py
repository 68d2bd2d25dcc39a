"""
Follower node: one agent of the network, a thin shell around :class:`AgentCore`.

Per tick ``k`` (ticks come from ``/clock``): once the leader's tick-``k`` sample is in (if the
agent's pin link is up), it announces and publishes its sample; once every live
in-neighbour's tick-``k`` sample is in, or ``sample_timeout`` wall seconds have passed, it
computes ``u_k``, integrates one period and moves to tick ``k + 1``.  That is the sampled
contract of the simulator; with the lockstep clock the run reproduces ``mas-sync simulate``.

In an observer scenario (``observer.C``) the node is a local observer: its state is the
estimate of the external system's state, a measuring agent hears ``y0 = C x0`` on its own
``measurement`` topic instead of ``/leader/state``, and the neighbours' estimates are
compared through ``C`` (eqs. do21-do22).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Optional

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import (declare_scenario_parameters, describe, LinkTable, MAX_AGENT_ID,
                     MAX_LEAD_TICKS, ReadyReporter, run_node, WriterWatch)
from ..core.agent import AgentCore, AgentSpec
from ..core.errors import ScenarioError
from ..core.stepping import ClockGuard
from ..ros.interfaces import (agent_id_of, agent_state_topic, CLOCK_READER_QOS,
                              decode_sample, encode_names, encode_sample, from_time,
                              LEADER_FRAME, LINKS_QOS, msg_to_links, output_labels, STATE_QOS,
                              TOPIC_CLOCK, TOPIC_LEADER_STATE, TOPIC_LINKS, TOPIC_MEASUREMENT,
                              TOPIC_STATE)

#: How often deadlines are checked, [s] (wall clock).
DEADLINE_CHECK_PERIOD_S = 0.05
#: Minimum interval between two warnings about rejected input, [s].
REJECT_LOG_PERIOD_S = 5.0


class Follower(Node):
    """One agent: plant, reachability announcements and control law over topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__('follower', **kwargs)
        self.declare_parameter('agent_id', 1, describe("this agent's id (1..N)",
                                                       int_range=(1, MAX_AGENT_ID)))
        self.declare_parameter('sample_timeout', 1.0, describe(
            "wall time to wait for a tick's samples before going on without them [s]",
            read_only=False, float_range=(0.001, 600.0)))
        self.declare_parameter('max_lag_ticks', 0, describe(
            'go on without waiting for samples once the clock is this many ticks ahead; 0 '
            'waits (lockstep), 1 or more suits a realtime clock', int_range=(0, 1000)))
        self.declare_parameter('run_dir', '', describe("directory for this agent's "
                                                       'statistics file (empty: none)'))
        scenario = declare_scenario_parameters(self)
        agent_id = self.get_parameter('agent_id').value
        if agent_id > scenario.n_agents:
            raise ScenarioError(f'agent_id: {agent_id} is outside 1..{scenario.n_agents} of '
                                f'scenario {scenario.name}')
        seed = self.get_parameter('seed').value
        self.spec = AgentSpec.from_scenario(scenario, agent_id)
        x_init = scenario.initial.follower_states(scenario.n_agents, seed)[agent_id - 1]
        self.core = AgentCore(self.spec, x_init)
        self.scenario = scenario
        self.labels = scenario.plant.state_labels
        # Samples travel as CDR bytes (ros/interfaces.py): the name field is the same in
        # every message, so it is serialized once here and compared as bytes on receipt.
        self.names = encode_names(self.labels)
        self.leader_names = encode_names(
            output_labels(scenario.observer_c, self.labels) if self.spec.is_observer
            else self.labels)
        self.frame = f'agent_{agent_id}'
        self.arcs = scenario.topology.arcs
        self.in_arcs = list(self.spec.in_arcs)
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        self.links = LinkTable()
        self.clock_tick = -1
        self.clock_guard = ClockGuard(self.h, self.last_tick)
        self.announced = False
        self.announced_at = 0.0
        self.waiting_since: Optional[float] = None
        self.last_gain = float('nan')
        self.rejected_total = 0
        # Neighbours that missed a deadline: not waited for again until they publish.
        self.silent = set()
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)

        self.pub = self.create_publisher(JointState, TOPIC_STATE, STATE_QOS)
        subs = [self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock,
                                         CLOCK_READER_QOS),
                self.create_subscription(JointState, TOPIC_LINKS, self.on_links, LINKS_QOS)]
        for src in sorted(set(self.spec.in_src)):
            if src == 0:
                # An observer measures y0 on its own topic; a follower hears the leader state.
                subs.append(self.create_subscription(
                    JointState, TOPIC_MEASUREMENT if self.spec.is_observer else
                    TOPIC_LEADER_STATE, self.on_leader, STATE_QOS, raw=True))
            else:
                subs.append(self.create_subscription(
                    JointState, agent_state_topic(src),
                    lambda msg, s=src: self.on_neighbour(s, msg), STATE_QOS, raw=True))
        # Ready when every input has a writer and the own sample reaches its out-neighbours,
        # the monitor and the clock.
        listeners = scenario.topology.out_degree(agent_id) + 2
        self.ready = ReadyReporter(self, [(sub, 1) for sub in subs] + [(self.pub, listeners)])
        self.watch = WriterWatch(self, {e.topic_name: 1 for e in subs + [self.pub]})
        # Read on the hot path: kept as attributes (get_parameter costs microseconds a call);
        # sample_timeout may be changed at run time and is updated by the callback.
        self.max_lag = self.get_parameter('max_lag_ticks').value
        self.sample_timeout = self.get_parameter('sample_timeout').value
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.deadline_timer = self.create_timer(DEADLINE_CHECK_PERIOD_S, self.advance,
                                                clock=self.steady)
        # Per-tick debug lines are formatted only when debug logging is on.
        self.debug = self.get_logger().is_enabled_for(LoggingSeverity.DEBUG)
        self.get_logger().info(
            f'{"observer" if self.spec.is_observer else "agent"} {agent_id} of '
            f'{scenario.name}: hears {sorted(set(self.spec.in_src))}, '
            f'protocol={self.spec.protocol}, gain={self.spec.gain_law}, h={self.h} s')

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == 'sample_timeout':
                self.sample_timeout = float(param.value)
        return SetParametersResult(successful=True)

    # --- inputs ---------------------------------------------------------------------------

    def _count_reject(self, reason: str, src: object) -> None:
        self.rejected_total += 1
        self.get_logger().warning(
            f'dropped a sample from {src}: {reason} ({self.rejected_total} dropped so far)',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def on_clock(self, msg: Clock) -> None:
        """Track the newest tick of the shared clock."""
        tick = int(round(from_time(msg.clock) / self.h))
        if not self.clock_guard.accept(tick):
            if tick > self.clock_tick:
                self._count_reject('clock_step', 'clock')
            return
        if self.clock_tick < 0 and tick > 0:
            self.get_logger().warning(f'joining a run under way at tick {tick} '
                                      f'(t = {tick * self.h:.2f} s) with the initial state')
            self.core.join_at(tick)
        if tick > self.clock_tick:
            self.clock_tick = tick
            self.advance()

    def on_links(self, msg: JointState) -> None:
        """Store a link state (full state, effective from its stamp)."""
        try:
            t, live = msg_to_links(msg, self.arcs)
        except ValueError as exc:
            self._count_reject(str(exc), 'links')
            return
        if self.links.state_at(float('inf')) is None:
            self.get_logger().info(f'first link state received (effective {t:.3f} s)')
        self.links.add(t, live)
        self.advance()

    def on_neighbour(self, src: int, msg: bytes) -> None:
        """Validate and store a neighbour's sample."""
        try:
            frame, sample, _, _ = decode_sample(msg, self.spec.plant.n, self.names)
        except ValueError as exc:
            self.core.rejected[str(exc)] += 1
            self._count_reject(str(exc), src)
            return
        if agent_id_of(frame) != src:
            self.core.rejected['unknown_sender'] += 1
            self._count_reject('unknown_sender', frame)
            return
        reason = self.core.offer_sample(src, sample, self.clock_tick + 1)
        if reason:
            self._count_reject(reason, src)
            return
        if src in self.silent:
            self.silent.discard(src)
            self.get_logger().info(f'agent {src} is back at tick {sample.tick}')
        self.advance()

    def on_leader(self, msg: bytes) -> None:
        """Validate and store a leader sample (its state, or its output for an observer)."""
        try:
            frame, sample, _, _ = decode_sample(msg, self.spec.leader_dim, self.leader_names)
        except ValueError as exc:
            self.core.rejected[str(exc)] += 1
            self._count_reject(str(exc), 'leader')
            return
        reason = 'unknown_sender' if frame != LEADER_FRAME else \
            self.core.offer_leader(sample.tick, sample.x,
                                   self.clock_tick + 1 + MAX_LEAD_TICKS)
        if reason:
            self._count_reject(reason, 'leader')
            return
        self.advance()

    # --- the tick ---------------------------------------------------------------------------

    def _live_in(self, tick: int) -> np.ndarray:
        live = self.links.state_at(tick * self.h)
        if live is None:  # no link state yet: every link is down
            return np.zeros(len(self.in_arcs), dtype=bool)
        return live[self.in_arcs]

    def _timed_out(self) -> bool:
        lag = self.max_lag
        if lag > 0 and self.clock_tick - self.core.tick >= lag:
            return True  # realtime: the clock has moved on; use the newest samples there are
        now = self.steady.now().nanoseconds * 1e-9
        if self.waiting_since is None:
            self.waiting_since = now
        return now - self.waiting_since > self.sample_timeout

    def advance(self) -> None:
        """Do every step whose inputs are complete (or whose deadline has passed)."""
        waiting = self._steps()
        # The deadline timer runs only while inputs are awaited: a follower that is caught
        # up with the clock is woken by messages alone.
        if waiting and self.deadline_timer.is_canceled():
            self.deadline_timer.reset()
        elif not waiting and not self.deadline_timer.is_canceled():
            self.deadline_timer.cancel()

    def _catch_up(self) -> None:
        """Skip to the clock's tick when this agent is too far behind it to be of use."""
        core = self.core
        target = min(self.clock_tick, self.last_tick)
        # A short backlog is routine (the clock ticks while this agent waits for its inputs,
        # a realtime clock may step two ticks); a longer one would be replayed with inputs
        # older than the gain cap allows, and its samples would be too old for anyone.
        if target - core.tick <= self.spec.skip_lag_ticks:
            return
        start = core.tick
        skipped = core.skip_to(target)
        self.announced = False
        self.waiting_since = None
        self.get_logger().warning(
            f'{skipped} ticks behind the clock at tick {start}: skipped to tick {target} '
            f'with no input ({core.skipped_ticks} ticks skipped so far)',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def _steps(self) -> bool:
        """Advance as far as the inputs allow; return whether inputs are still awaited."""
        core = self.core
        self._catch_up()
        while core.tick <= min(self.clock_tick, self.last_tick):
            k = core.tick
            if self.links.state_at(k * self.h) is None and not self._timed_out():
                return True  # the link state of this tick has not arrived yet
            live = self._live_in(k)
            srcs = [s for s, up in zip(self.spec.in_src, live) if up]
            if not self.announced:
                if 0 in srcs and not core.has_leader_sample(k) and not self._timed_out():
                    return True
                # The announcement derives from the live in-neighbours' tick k - 1 ones.  A
                # neighbour whose arc was down at k - 1 was not waited for then, and its
                # sample may still be on the way (a lockstep run of 30 agents announced one
                # tick late at 2.4 s and drifted 7e-3 from the simulation).
                if k > 0 and not self._timed_out() and any(
                        s != 0 and s not in self.silent and not core.has_sample(s, k - 1)
                        for s in srcs):
                    return True
                sample = core.announce(live)
                self.pub.publish(encode_sample(self.frame, sample, k * self.h, self.names,
                                               self.last_gain,
                                               core.late_ticks + core.skipped_ticks))
                self.announced = True
                self.waiting_since = None
            missing = [s for s in srcs if s != 0 and not core.has_sample(s, k)]
            if k == self.last_tick:
                return False  # the final sample is published; nothing more to integrate
            if [s for s in missing if s not in self.silent] and not self._timed_out():
                return True
            late = [s for s in missing if s not in self.silent]
            if late and self.max_lag == 0:
                self.silent.update(late)
                self.get_logger().warning(f'tick {k}: no sample from {late}; going on '
                                          'without them until they publish again')
            result = core.control(live)
            self.last_gain = result.gain
            self.announced = False
            self.waiting_since = None
            if self.debug:
                self.get_logger().debug(
                    f'tick {k}: gain {result.gain:.4g}, reachable {result.reachable}, pinned '
                    f'{result.pinned}, used {result.neighbours_used}, missing '
                    f'{result.neighbours_missing}, live {live.tolist()}')
        return False

    def on_exit(self) -> None:
        """Write the agent's counters to ``run_dir/agent_<id>.json`` (if set)."""
        run_dir = self.get_parameter('run_dir').value
        if not run_dir:
            return
        path = Path(run_dir)
        path.mkdir(parents=True, exist_ok=True)
        stats: Dict[str, object] = {'agent_id': self.spec.agent_id, 'tick': self.core.tick,
                                    'rejected': dict(self.core.rejected),
                                    'diverged': self.core.diverged,
                                    'controlled_ticks': self.core.controlled_ticks,
                                    'late_ticks': self.core.late_ticks,
                                    'skipped_ticks': self.core.skipped_ticks,
                                    'max_used_age_ticks': self.core.max_used_age,
                                    'foreign_writers': self.watch.foreign,
                                    'written_at_s': self.get_clock().now().nanoseconds * 1e-9}
        (path / f'agent_{self.spec.agent_id:02d}.json').write_text(json.dumps(stats))


def main(args=None) -> None:
    """Run one follower (``ros2 run mas_sync_ros follower --ros-args -p agent_id:=3``)."""
    run_node(Follower, 'follower', args)


if __name__ == '__main__':
    main()
