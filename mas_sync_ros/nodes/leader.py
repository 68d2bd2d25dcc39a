"""Leader node: integrates the reference ``x0' = A x0 + f(x0)`` and publishes each tick."""

from __future__ import annotations

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import declare_scenario_parameters, run_node
from ..core.agent import LeaderCore, Sample
from ..ros.interfaces import (CLOCK_QOS, from_time, LEADER_FRAME, sample_to_msg, STATE_QOS,
                              TOPIC_CLOCK, TOPIC_LEADER_STATE)


class Leader(Node):
    """The virtual leader (reference system) on the shared tick grid."""

    def __init__(self, **kwargs) -> None:
        super().__init__('leader', **kwargs)
        scenario = declare_scenario_parameters(self)
        sim = scenario.simulation
        self.h = sim.control_period
        self.last_tick = int(round(sim.horizon / self.h))
        self.labels = scenario.plant.state_labels
        self.core = LeaderCore(scenario.plant, scenario.initial.leader, self.h, sim.substeps)
        self.pub = self.create_publisher(JointState, TOPIC_LEADER_STATE, STATE_QOS)
        self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock, CLOCK_QOS)
        self.get_logger().info(f'leader of {scenario.name}: x0(0) = {self.core.x.tolist()}')

    def on_clock(self, msg: Clock) -> None:
        """Publish every tick up to the clock's, integrating in between."""
        tick = min(int(round(from_time(msg.clock) / self.h)), self.last_tick)
        while self.core.tick <= tick:
            k = self.core.tick
            sample = Sample(tick=k, x=self.core.x, stamp=k * self.h, hops=-1)
            self.pub.publish(sample_to_msg(LEADER_FRAME, sample, k * self.h, self.labels))
            if k == self.last_tick:
                self.core.tick += 1
                break
            self.core.step()


def main(args=None) -> None:
    """Run the leader (``ros2 run mas_sync_ros leader``)."""
    run_node(Leader, 'leader', args)


if __name__ == '__main__':
    main()
