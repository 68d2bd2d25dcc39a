"""
Follower node: one agent of the network; it only moves messages and timer events.

The per-tick state machine is :class:`~mas_sync_ros.core.stepping.GroupStepper` around a
:class:`~mas_sync_ros.core.group.GroupCore` of one agent (the same code a ``follower_group``
runs for many).  Per tick ``k`` (ticks come from ``/clock``): once the link state of tick
``k``, the leader's tick-``k`` sample (if the agent's pin link is up) and the live
in-neighbours' tick ``k - 1`` samples are in, it announces and publishes its sample; once
every live in-neighbour's tick-``k`` sample is in, or ``sample_timeout`` wall seconds have
passed, it computes ``u_k``, integrates one period and moves to tick ``k + 1``.  That is the
sampled contract of the simulator; with the lockstep clock the run reproduces
``mas-sync simulate``.  The node ends by itself once it has published its final sample.

In an observer scenario (``observer.C``) the node is a local observer: its state is the
estimate of the external system's state, a measuring agent hears ``y0 = C x0`` on its own
``measurement`` topic instead of ``/leader/state``, and the neighbours' estimates are
compared through ``C`` (eqs. do21-do22).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Dict

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import (declare_scenario_parameters, describe, log_note, MAX_AGENT_ID,
                     MAX_LEAD_TICKS, ReadyReporter, run_node, RunEnd, WriterWatch)
from ..core.errors import ScenarioError
from ..core.group import GroupCore, LEADER_ID
from ..core.stepping import ClockGuard, GroupStepper, StepOutput, StepperConfig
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
        self.agent_id = agent_id
        # One agent is the case M = 1 of the grouped core; the stepper is the per-tick state
        # machine (core/stepping.py): this node only moves messages and timer events into it.
        self.core = GroupCore.from_scenario(scenario, [agent_id],
                                            self.get_parameter('seed').value)
        self.spec = self.core.spec
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.stepper = GroupStepper(self.core, StepperConfig(
            last_tick=self.last_tick,
            sample_timeout_s=self.get_parameter('sample_timeout').value,
            max_lag_ticks=self.get_parameter('max_lag_ticks').value,
            leader_lead_ticks=MAX_LEAD_TICKS), wall_time=self._wall)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.clock_guard = ClockGuard(self.h, self.last_tick)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        labels = scenario.plant.state_labels
        # Samples travel as CDR bytes (ros/interfaces.py): the name field is the same in
        # every message, so it is serialized once here and compared as bytes on receipt.
        self.names = encode_names(labels)
        self.leader_names = encode_names(
            output_labels(scenario.observer_c, labels) if self.spec.is_observer else labels)
        self.frame = f'agent_{agent_id}'
        self.arcs = scenario.topology.arcs
        self.rejected_total = 0

        self.pub = self.create_publisher(JointState, TOPIC_STATE, STATE_QOS)
        subs = [self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock,
                                         CLOCK_READER_QOS),
                self.create_subscription(JointState, TOPIC_LINKS, self.on_links, LINKS_QOS)]
        if self.spec.pinned_ids:
            # An observer measures y0 on its own topic; a follower hears the leader state.
            subs.append(self.create_subscription(
                JointState, TOPIC_MEASUREMENT if self.spec.is_observer else TOPIC_LEADER_STATE,
                self.on_leader, STATE_QOS, raw=True))
        for src in self.spec.outside_sources:
            subs.append(self.create_subscription(
                JointState, agent_state_topic(src),
                lambda msg, s=src: self.on_neighbour(s, msg), STATE_QOS, raw=True))
        # Ready when every input has a writer and the own sample reaches its out-neighbours,
        # the monitor and the clock.
        listeners = scenario.topology.out_degree(agent_id) + 2
        self.ready = ReadyReporter(self, [(sub, 1) for sub in subs] + [(self.pub, listeners)])
        self.watch = WriterWatch(self, {e.topic_name: 1 for e in subs + [self.pub]})
        self.deadline_timer = self.create_timer(DEADLINE_CHECK_PERIOD_S, self.on_deadline,
                                                clock=self.steady)
        self.deadline_timer.cancel()
        # Per-tick debug lines are formatted only when debug logging is on.
        self.debug = self.get_logger().is_enabled_for(LoggingSeverity.DEBUG)
        hears = sorted({int(s) for s in self.spec.arc_src})
        self.get_logger().info(
            f'{"observer" if self.spec.is_observer else "agent"} {agent_id} of '
            f'{scenario.name}: hears {hears}, protocol={self.spec.protocol}, '
            f'gain={self.spec.gain_law}, h={self.h} s')

    def _wall(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == 'sample_timeout':
                self.stepper.config = dataclasses.replace(self.stepper.config,
                                                          sample_timeout_s=float(param.value))
        return SetParametersResult(successful=True)

    # --- inputs ---------------------------------------------------------------------------

    def _count_reject(self, reason: str, src: object) -> None:
        self.rejected_total += 1
        self.get_logger().warning(
            f'dropped a sample from {src}: {reason} ({self.rejected_total} dropped so far)',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def on_clock(self, msg: Clock) -> None:
        """Hand the shared clock's tick to the stepper (within the run, see ClockGuard)."""
        tick = int(round(from_time(msg.clock) / self.h))
        if not self.clock_guard.accept(tick):
            if tick > self.stepper.clock_tick:
                self._count_reject('clock_step', 'clock')
            return
        self._handle(self.stepper.on_clock(tick))

    def on_links(self, msg: JointState) -> None:
        """Hand a link state (full state, effective from its stamp) to the stepper."""
        try:
            t, live = msg_to_links(msg, self.arcs)
        except ValueError as exc:
            self._count_reject(str(exc), 'links')
            return
        self._handle(self.stepper.on_links(t, live))

    def on_neighbour(self, src: int, msg: bytes) -> None:
        """Decode a neighbour's sample and offer it."""
        try:
            frame, sample, _, _ = decode_sample(msg, self.spec.plant.n, self.names)
        except ValueError as exc:
            self._count_reject(self.core.count_rejection(src, str(exc)), src)
            return
        if agent_id_of(frame) != src:
            self._count_reject(self.core.count_rejection(src, 'unknown_sender'), frame)
            return
        out = self.stepper.on_sample(src, sample)
        if out.rejected:
            self._count_reject(out.rejected, src)
        self._handle(out)

    def on_leader(self, msg: bytes) -> None:
        """Decode a leader sample (its state, or its output for an observer) and offer it."""
        try:
            frame, sample, _, _ = decode_sample(msg, self.spec.leader_dim, self.leader_names)
        except ValueError as exc:
            self._count_reject(self.core.count_rejection(LEADER_ID, str(exc)), 'leader')
            return
        if frame != LEADER_FRAME:
            self._count_reject(self.core.count_rejection(LEADER_ID, 'unknown_sender'),
                               'leader')
            return
        out = self.stepper.on_leader(sample.tick, sample.x)
        if out.rejected:
            self._count_reject(out.rejected, 'leader')
        self._handle(out)

    def on_deadline(self) -> None:
        """Deadline timer: go on where a wait has timed out."""
        self._handle(self.stepper.on_deadline())

    # --- outputs --------------------------------------------------------------------------

    def _handle(self, out: StepOutput) -> None:
        """Publish what the stepper produced, log its notes, run the timer while waiting."""
        for p in out.published:
            self.pub.publish(encode_sample(self.frame, p.sample, p.sample.tick * self.h,
                                           self.names, p.gain, p.late_ticks))
            if p.sample.tick == self.last_tick:
                self.run_end.begin('published the final sample')
        log = self.get_logger()
        for note in out.notes:
            log_note(log, note, REJECT_LOG_PERIOD_S)
        if self.debug:
            for r in out.controlled:
                log.debug(f'tick {r.tick}: gain {float(r.gain[0]):.4g}, reachable '
                          f'{bool(r.reachable[0])}, pinned {bool(r.pinned[0])}, used '
                          f'{int(r.neighbours_used[0])}, missing '
                          f'{int(r.neighbours_missing[0])}')
        # The deadline timer runs only while inputs are awaited: a follower that is caught
        # up with the clock is woken by messages alone.
        if out.waiting and self.deadline_timer.is_canceled():
            self.deadline_timer.reset()
        elif not out.waiting and not self.deadline_timer.is_canceled():
            self.deadline_timer.cancel()

    def on_exit(self) -> None:
        """Write the agent's counters to ``run_dir/agent_<id>.json`` (if set)."""
        run_dir = self.get_parameter('run_dir').value
        if not run_dir:
            return
        path = Path(run_dir)
        path.mkdir(parents=True, exist_ok=True)
        stats: Dict[str, object] = {
            **self.core.statistics(0), 'foreign_writers': self.watch.foreign,
            'written_at_s': self.get_clock().now().nanoseconds * 1e-9}
        (path / f'agent_{self.agent_id:02d}.json').write_text(json.dumps(stats))


def main(args=None) -> None:
    """Run one follower (``ros2 run mas_sync_ros follower --ros-args -p agent_id:=3``)."""
    run_node(Follower, 'follower', args)


if __name__ == '__main__':
    main()
