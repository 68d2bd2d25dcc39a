"""
Leader node: integrates the reference ``x0' = A x0 + f(x0)`` and publishes each tick.

Followers that track it: the state on ``/leader/state``, which the pinned agents hear.  In an
observer scenario (Sec. 5.2) the leader is the external system: it publishes its output
``y0 = C x0`` on ``/agent_XX/measurement`` of each measuring (pinned) agent only, and its
true state on ``/leader/state`` for the monitor and the clock, which no agent hears.
"""

from __future__ import annotations

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import check_configuration, ClockReader
from .lifecycle import run_node, RunEnd, RunNode
from .parameters import declare_run_parameters
from .readiness import ReadyReporter
from .writers import seen_kind, WriterWatch
from ..core.agent import LeaderCore, Sample
from ..core.params import LEADER, leader_lead_ticks
from ..core.stepping import ClockGuard
from ..ros.codec import SampleCodec
from ..ros.headers import LEADER_FRAME, run_frame
from ..ros.messages import DecodeError, output_labels
from ..ros.topics import (agent_measurement_topic, CHANNEL_MEASUREMENT, STATE_QOS, TOPIC_CLOCK,
                          TOPIC_LEADER_STATE)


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
                                   + [(pub, 2) for pub in self.measurement_pubs], self.run_id,
                                   run_key=self.run_key)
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
        tick = min(clock_tick + self.lead, self.last_tick)
        while self.core.tick <= tick:
            k = self.core.tick
            if self.measurement_pubs:
                # Measurements first: the clock advances on /leader/state.
                measured = self.output_encoder.encode(
                    Sample(tick=k, x=self.core.output(), stamp=k * self.h, hops=-1), k * self.h)
                for pub in self.measurement_pubs:
                    pub.publish(measured)
            sample = Sample(tick=k, x=self.core.x, stamp=k * self.h, hops=-1)
            self.pub.publish(self.encoder.encode(sample, k * self.h))
            if k == self.last_tick:
                self.core.tick += 1
                self.run_end.begin('published the final sample')
                break
            self.core.step()


def main(args=None) -> None:
    """Run the leader (``ros2 run mas_sync_ros leader``)."""
    run_node(Leader, 'leader', args)


if __name__ == '__main__':
    main()
