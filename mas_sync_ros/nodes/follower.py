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

from typing import Optional, Sequence

from rclpy.publisher import Publisher
from sensor_msgs.msg import JointState

from .common import check_configuration
from .lifecycle import run_node
from .parameters import agent_namespace_of, declare_run_parameters
from .readiness import ReadyReporter
from .stepper_node import StepperNode
from .writers import WriterWatch
from ..core.errors import ScenarioError
from ..core.params import FOLLOWER
from ..ros.topics import (agent_namespace, agent_state_topic, LINKS_QOS, STATE_QOS,
                          STATE_READER_QOS, TOPIC_CLOCK, TOPIC_LEADER_STATE, TOPIC_LINKS,
                          TOPIC_MEASUREMENT, TOPIC_RECORD, TOPIC_STATE)


class Follower(StepperNode):
    """One agent: plant, reachability announcements and control law over topics."""

    def __init__(self, global_args: Optional[Sequence[str]] = None, **kwargs) -> None:
        # Started in '/' with -p agent_id:=3, a follower takes /agent_03 (REP 135).
        chosen = agent_namespace_of(kwargs, 'follower', global_args)
        if chosen is not None:
            kwargs['namespace'] = chosen
        super().__init__('follower', **kwargs)
        scenario = declare_run_parameters(self, FOLLOWER)
        agent_id = self.get_parameter('agent_id').value
        if agent_id > scenario.n_agents:
            raise ScenarioError(f'agent_id: {agent_id} is outside 1..{scenario.n_agents} of '
                                f'scenario {scenario.name}')
        self.agent_id = agent_id
        if chosen is not None:
            self.get_logger().warning(
                f'started in the global namespace: running in {chosen}, the namespace of '
                f'agent {agent_id} (REP 135)')
        elif self.get_namespace() != agent_namespace(agent_id):
            self.get_logger().warning(
                f'namespace {self.get_namespace()} is not {agent_namespace(agent_id)}: the '
                f"run's other nodes hear agent {agent_id} on {agent_state_topic(agent_id)} "
                'and wait for its report as that namespace')
        # One agent is the case M = 1 of the grouped core; the stepper is the per-tick state
        # machine (core/stepping.py): this node only moves messages and timer events into it.
        self.setup_stepper(scenario, [agent_id])
        self.pub = self.create_publisher(JointState, TOPIC_STATE, STATE_QOS)
        self.record_pub = self.create_publisher(JointState, TOPIC_RECORD, STATE_QOS)
        subs = [self.clock_reader.subscription,
                self.create_subscription(JointState, TOPIC_LINKS, self.on_links, LINKS_QOS,
                                         raw=True)]
        if self.spec.pinned_ids:
            # An observer measures y0 on its own topic; a follower hears the leader state.
            subs.append(self.create_subscription(
                JointState, TOPIC_MEASUREMENT if self.spec.is_observer else TOPIC_LEADER_STATE,
                self.on_leader, STATE_READER_QOS, raw=True))
        for src in self.spec.outside_sources:
            subs.append(self.create_subscription(
                JointState, agent_state_topic(src),
                lambda msg, s=src: self.on_neighbour(s, msg), STATE_READER_QOS, raw=True))
        # Ready when every input has a writer, the own samples reach the out-neighbours and
        # (those of recorded ticks) the monitor, and the tick completions the clock.
        self.ready = ReadyReporter(self, [(sub, 1) for sub in subs] + [
            (self.pub, scenario.topology.out_degree(agent_id)), (self.record_pub, 1),
            (self.done_pub, 1)] + self.plant_needs(agent_id), self.run_id,
            run_key=self.run_key)
        # /clock too: with a key the ticks come on /clock/auth, and a writer on /clock is
        # still another's.
        self.watch = WriterWatch(self, {TOPIC_CLOCK: 1, **{
            e.topic_name: 1 for e in subs + [self.pub, self.record_pub]}},
            self.run_id, self.run_key)
        self.config_check = check_configuration(self, scenario)
        hears = sorted({int(s) for s in self.spec.arc_src})
        self.get_logger().info(
            f'{"observer" if self.spec.is_observer else "agent"} {agent_id} of '
            f'{scenario.name}: hears {hears}, protocol={self.spec.protocol}, '
            f'gain={self.spec.gain_law}, h={self.h} s')

    def publisher_of(self, agent_id: int) -> Publisher:
        """Return the agent's own publisher (this node hosts one agent)."""
        return self.pub

    def record_publisher_of(self, agent_id: int) -> Publisher:
        """Return the agent's publisher of recorded ticks."""
        return self.record_pub


def main(args=None) -> None:
    """Run one follower (``ros2 run mas_sync_ros follower --ros-args -p agent_id:=3``)."""
    run_node(lambda: Follower(global_args=args), 'follower', args)


if __name__ == '__main__':
    main()
