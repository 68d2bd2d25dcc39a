"""
Leader node: integrates the reference ``x0' = A x0 + f(x0)`` and publishes each tick.

Followers that track it: the state on ``/leader/state``, which the pinned agents hear.  In an
observer scenario (Sec. 5.2) the leader is the external system: it publishes its output
``y0 = C x0`` on ``/agent_XX/measurement`` of each measuring (pinned) agent only, and its
true state on ``/leader/state`` for the monitor and the clock, which no agent hears.
"""

from __future__ import annotations

import json
from pathlib import Path
import time
from typing import Optional

from rclpy.clock import Clock as RosClock, ClockType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .common import check_configuration, ClockReader
from .lifecycle import run_node, RunEnd, RunNode
from .parameters import declare_run_parameters
from .readiness import ReadyReporter
from .writers import seen_kind, WriterWatch
from ..core.agent import LeaderCore, Sample
from ..core.errors import ConfigurationError
from ..core.joints import JointMap, MALFORMED
from ..core.leaderstep import LeaderStep, LeaderStepper, WARN
from ..core.params import (follower_max_lag_ticks, LEADER, leader_lead_ticks, PLANT_CHOICES,
                           PLANT_EXTERNAL)
from ..core.plantlink import PlantLinkConfig, PlantLinks
from ..core.rundir import LEADER_FILE, refuse_existing
from ..core.scenario import Scenario
from ..core.stepping import ClockGuard
from ..ros.codec import SampleCodec
from ..ros.headers import LEADER_FRAME, run_frame
from ..ros.messages import DecodeError, joint_state_parts, output_labels
from ..ros.topics import (agent_measurement_topic, CHANNEL_MEASUREMENT, LEADER_NAMESPACE,
                          PLANT_QOS, STATE_QOS, TOPIC_CLOCK, TOPIC_LEADER_STATE)

#: Wall period of the check for a silent external plant while a lockstep tick waits, [s].
PLANT_WAIT_CHECK_S = 0.1
#: Minimum interval between two warnings about refused joint states, [s].
REJECT_LOG_PERIOD_S = 5.0


class Leader(RunNode):
    """The virtual leader (reference system) on the shared tick grid."""

    def __init__(self, **kwargs) -> None:
        super().__init__('leader', **kwargs)
        scenario = declare_run_parameters(self, LEADER)
        self.lead = self.get_parameter('lead_ticks').value
        if self.lead < 0:
            self.lead = leader_lead_ticks(self.get_parameter('mode').value)
        sim = scenario.simulation
        self.h = sim.control_period
        self.last_tick = int(round(sim.horizon / self.h))
        self.labels = scenario.plant.state_labels
        # Samples go out as CDR bytes (ros/codec.py), laid out once.
        self.run_id = self.get_parameter('run_id').value
        frame = run_frame(LEADER_FRAME, self.run_id)
        self.encoder = SampleCodec(self.labels, self.run_key, self.run_id).sender(
            frame, TOPIC_LEADER_STATE)
        self.core = LeaderCore(scenario.plant, scenario.initial.leader, self.h, sim.substeps,
                               scenario.observer_c)
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.stepper = LeaderStepper(self.core, self.last_tick, self._external_plant(scenario))
        self.pub = self.create_publisher(JointState, TOPIC_LEADER_STATE, STATE_QOS)
        self.measurement_pubs = []
        if scenario.observer_c is not None:
            self.output_labels = output_labels(scenario.observer_c, self.labels)
            self.output_encoder = SampleCodec(self.output_labels, self.run_key,
                                              self.run_id).sender(frame, CHANNEL_MEASUREMENT)
            self.measurement_pubs = [
                self.create_publisher(JointState, agent_measurement_topic(int(i)), STATE_QOS)
                for i in scenario.topology.pins]
        self.clock_reader = ClockReader(self, self.h, self.run_id, self.run_key, self.on_clock)
        clock_sub = self.clock_reader.subscription
        # Heard by the monitor and the clock, and by the pins unless they are observers (each
        # measurement topic: its agent and the monitor).
        state_listeners = 2 + (0 if self.measurement_pubs else scenario.topology.out_degree(0))
        self.ready = ReadyReporter(self, [(clock_sub, 1), (self.pub, state_listeners)]
                                   + [(pub, 2) for pub in self.measurement_pubs]
                                   + self.plant_needs, self.run_id, run_key=self.run_key)
        self.watch = WriterWatch(self, {TOPIC_CLOCK: 1, **{e.topic_name: 1 for e in
                                        [clock_sub, self.pub] + self.measurement_pubs}},
                                 self.run_id, self.run_key)
        self.clock_tick = -1
        self.clock_guard = ClockGuard(self.h, self.last_tick)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        self.config_check = check_configuration(self, scenario)
        if self.measurement_pubs:
            self.get_logger().info(
                f'external system of {scenario.name}: x0(0) = {self.core.x.tolist()}, '
                f'{list(self.output_labels)} measured by agents '
                f'{[int(i) for i in scenario.topology.pins]}')
        else:
            self.get_logger().info(f'leader of {scenario.name}: x0(0) = {self.core.x.tolist()}')

    def on_clock(self, msg: Clock) -> None:
        """Publish every tick up to the clock's (plus the lead), integrating in between."""
        try:
            clock_tick = self.clock_reader.tick(msg)
        except DecodeError as err:
            self.watch.saw(self.clock_reader.topic, seen_kind(err.reason))  # dropped, counted
            return
        if not self.clock_guard.accept(clock_tick):
            if clock_tick > self.clock_tick:
                self.get_logger().warning(
                    f'ignored a clock step from tick {self.clock_tick} to {clock_tick} '
                    f'({self.clock_guard.refused} so far)', throttle_duration_sec=5.0)
            return
        self.clock_tick = max(self.clock_tick, clock_tick)
        self._publish(self.stepper.advance(clock_tick + self.lead, self._wall(), clock_tick))

    def _publish(self, step: LeaderStep) -> None:
        """Publish a step's samples (and its plant's commands), log its notes."""
        for severity, text in step.notes:
            # One call site per severity: rclpy refuses another severity at the same one.
            if severity == WARN:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        for k, x in step.samples:
            if self.measurement_pubs:
                # Measurements first: the clock advances on /leader/state.
                measured = self.output_encoder.encode(
                    Sample(tick=k, x=self.core.output_of(x), stamp=k * self.h, hops=-1),
                    k * self.h)
                for pub in self.measurement_pubs:
                    pub.publish(measured)
            sample = Sample(tick=k, x=x, stamp=k * self.h, hops=-1)
            self.pub.publish(self.encoder.encode(sample, k * self.h))
        for _ in range(step.commands):
            self.command_pub.publish(Float64MultiArray())
        if step.finished:
            self.run_end.begin('published the final sample')

    def _wall(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    # --- an external plant (plant:=external) ------------------------------------------------

    def _external_plant(self, scenario: Scenario) -> Optional[PlantLinks]:
        """Subscribe to the leader's plant when it is external; refuse what cannot be (exit 2)."""
        self.plant_needs = []
        choice = self.get_parameter('plant').value
        if choice not in PLANT_CHOICES:
            raise ConfigurationError(
                f'plant: {choice!r} is not one of {", ".join(PLANT_CHOICES)}')
        if choice != PLANT_EXTERNAL:
            return None
        if scenario.observer_c is not None:
            raise ConfigurationError(
                f'plant: {PLANT_EXTERNAL} is not for an observer scenario ({scenario.name}): its '
                'leader is the external system the agents estimate, integrated by the leader')
        self.run_dir = self.get_parameter('run_dir').value
        if self.run_dir:
            refuse_existing(self.run_dir, [LEADER_FILE])
        lockstep = follower_max_lag_ticks(self.get_parameter('mode').value) == 0
        self.plant_sub = self.create_subscription(
            JointState, self._plant_topic(self.get_parameter('state_topic').value),
            self.on_plant_state, PLANT_QOS)
        self.command_pub = self.create_publisher(
            Float64MultiArray, self._plant_topic(self.get_parameter('command_topic').value),
            PLANT_QOS)
        # Lockstep: the plant steps once per command, so it must hear them; a realtime
        # reference (a robot moved by hand) need not.
        self.plant_needs = [(self.plant_sub, 1)] + ([(self.command_pub, 1)] if lockstep else [])
        if lockstep:
            self.create_timer(PLANT_WAIT_CHECK_S, self.on_plant_wait, clock=self.steady)
        self.get_logger().info(f'reference from an external plant on {self.plant_sub.topic_name} '
                               f'(joints {[j.name for j in scenario.plant.joints]})')
        return PlantLinks((0,), PlantLinkConfig(
            JointMap.for_leader(scenario.plant), lockstep, self.h,
            late_ticks=self.get_parameter('state_late_ticks').value,
            timeout_s=self.get_parameter('plant_timeout').value,
            topics=(self.plant_sub.topic_name,)))

    @staticmethod
    def _plant_topic(name: str) -> str:
        if name.startswith('/') or name.startswith('~'):
            return name
        return f'{LEADER_NAMESPACE}/{name}'

    def on_plant_state(self, msg: JointState) -> None:
        """Offer a joint state of the leader's plant (refusals counted, logged)."""
        parts = joint_state_parts(msg)
        if parts is None:
            self.stepper.plant.count_refused(0, MALFORMED)
            return
        step = self.stepper.offer(*parts, self._wall())
        if step.rejected:
            self.get_logger().warning(
                f"refused a joint state from the leader's plant: {step.rejected} "
                f'({sum(self.stepper.plant.refused[0].values())} so far)',
                throttle_duration_sec=REJECT_LOG_PERIOD_S)
        self._publish(step)

    def on_plant_wait(self) -> None:
        """Lockstep: go on once a plant that the tick waits for has been silent too long."""
        if self.stepper.target >= 0 and not self.stepper.done:
            self._publish(self.stepper.advance(self.stepper.target, self._wall()))

    def on_exit(self) -> None:
        """Save the external plant's counts to run_dir/agents/leader.json."""
        if self.stepper.plant is None or not self.run_dir:
            return
        path = Path(self.run_dir) / LEADER_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({'agent_id': 0, 'plant': self.stepper.plant.statistics(0),
                                    'written_at_s': time.time()}))


def main(args=None) -> None:
    """Run the leader (``ros2 run mas_sync_ros leader``)."""
    run_node(Leader, 'leader', args)


if __name__ == '__main__':
    main()
