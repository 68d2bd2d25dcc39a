"""
Followers ``first_agent..last_agent`` in one process, as one node around one vectorized core.

``--ros-args -p first_agent:=1 -p last_agent:=10 -p scenario:=...`` (and every parameter of the
one-agent ``follower`` but ``agent_id``).  The node feeds a
:class:`~mas_sync_ros.core.stepping.GroupStepper` around a
:class:`~mas_sync_ros.core.group.GroupCore`: all hosted agents announce, control and
integrate in one vectorized step per tick, and hand their samples to each other in memory.
It subscribes once to ``/clock`` and ``/links``, once to the leader if a hosted agent is
pinned (``/leader/state``; observers: each pinned agent's ``/agent_XX/measurement``), and to
the state topic of each *outside* in-neighbour only.

What the rest of the run sees is what it sees of one-agent followers: each hosted agent's
samples on ``/agent_XX/state`` once that topic has a reader (no write for agents only hosted
agents hear) and those of recorded ticks on ``/agent_XX/record``,
published by a node ``/agent_XX/follower`` that reports that name on ``/ready`` once its
endpoints have matched, and one tick completion per tick on ``/tick_done`` for all of them.
These per-agent nodes are never spun (they publish, nothing more).  The readiness checks of
the leader, the fault injector and each outside agent count readers per topic, one per
agent that hears them (a follower's own reader of ``/links``, of the leader, of each
neighbour): where the group shares one reader of a topic among several hosted agents, the
per-agent nodes hold best-effort, depth-1 stand-ins for the others, never read, so those
counts are those of one-agent followers whatever the layout.
Hosted agents hear each other in memory: no reader, real or stand-in, is sent their samples.
"""

from __future__ import annotations

from typing import Dict, List, Tuple

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .common import check_configuration
from .lifecycle import run_node
from .parameters import declare_run_parameters
from .readiness import ReadyReporter
from .stepper_node import StepperNode
from .writers import WriterWatch
from ..core.errors import ConfigurationError, ScenarioError
from ..core.params import FOLLOWER_GROUP
from ..ros.topics import (agent_measurement_topic, agent_namespace, agent_state_topic,
                          agent_topic, LINKS_QOS, STATE_QOS,
                          STATE_READER_QOS, TOPIC_CLOCK, TOPIC_LEADER_STATE, TOPIC_LINKS,
                          TOPIC_RECORD, TOPIC_STATE)

#: The stand-ins: never read, so keep one sample and ask for no acknowledgements.
STAND_IN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)


#: Wall seconds between the group's checks of its hosted agents' matches.  A group polls, a
#: follower waits for matched events (nodes/readiness.py ReadyReporter).  With matched-event
#: handlers on the per-agent nodes' endpoints, taken by this node, a 150-agent group's run
#: never started: the injector's /links writer matched 150 of its 151 readers
#: (test_many_agents_per_process[150-150-41]; the cause is not found).  A run has few group
#: processes, so their polling costs little.
GROUP_READY_CHECK_PERIOD_S = 0.1


class FollowerGroup(StepperNode):
    """Hosted followers ``first_agent..last_agent``: one core, one node, shared inputs."""

    def __init__(self, **kwargs) -> None:
        super().__init__('follower_group', **kwargs)
        scenario = declare_run_parameters(self, FOLLOWER_GROUP)
        first = self.get_parameter('first_agent').value
        last = self.get_parameter('last_agent').value
        if last < first:
            raise ScenarioError(f'last_agent: {last} is below first_agent {first}')
        if last > scenario.n_agents:
            raise ScenarioError(f'last_agent: {last} is outside 1..{scenario.n_agents} of '
                                f'scenario {scenario.name}')
        self.setup_stepper(scenario, range(first, last + 1))
        spec = self.spec

        # One node per hosted agent, never spun: the publisher of its samples under its
        # name, its /ready report, and its stand-in readers.
        # A process-wide ``-r __ns:=`` would put every face in one namespace: they ignore
        # the command line (they have no parameters of their own).
        self.faces = {a: Node('follower', namespace=agent_namespace(a), context=self.context,
                              start_parameter_services=False, enable_rosout=False,
                              use_global_arguments=False)
                      for a in spec.agent_ids}
        self.pubs = {a: face.create_publisher(JointState, TOPIC_STATE, STATE_QOS)
                     for a, face in self.faces.items()}
        self.record_pubs = {a: face.create_publisher(JointState, TOPIC_RECORD, STATE_QOS)
                            for a, face in self.faces.items()}
        inputs = self._subscribe(spec)
        # Stand-in readers: per-topic reader counts are those of one-agent followers (the
        # clock's, leader's and injector's start-up barriers count them).
        stand_ins = self._stand_ins(spec, scenario.topology)
        topo = scenario.topology
        # Each hosted agent is ready once its inputs have writers, its samples reach its
        # outside out-neighbours (one reader each, real or stand-in; hosted ones hear it in
        # memory) and the monitor, and the group's tick completions the clock.
        hosted = set(spec.agent_ids)
        outside_out = {a: len({int(d) for d in topo.dst[topo.src == a]} - hosted)
                       for a in spec.agent_ids}
        self.reporters = {a: ReadyReporter(self.faces[a], [(sub, 1) for sub in inputs[a]] + [
            (self.pubs[a], outside_out[a]), (self.record_pubs[a], 1),
            (self.done_pub, 1)] + self.plant_needs(a), self.run_id, watch=False,
            run_key=self.run_key)
            for a in spec.agent_ids}
        self.ready_timer = self.create_timer(GROUP_READY_CHECK_PERIOD_S, self._check_ready,
                                             clock=self.steady)
        topics = {e.topic_name for subs in inputs.values() for e in subs}
        self.watch = WriterWatch(self, {TOPIC_CLOCK: 1, **dict.fromkeys(topics, 1), **{
            p.topic_name: 1 for p in [*self.pubs.values(), *self.record_pubs.values()]}},
            self.run_id, self.run_key)
        self.config_check = check_configuration(self, scenario)
        self.get_logger().info(
            f'{"observers" if spec.is_observer else "agents"} {first}..{last} of '
            f'{scenario.name} in one core: outside in-neighbours {list(spec.outside_sources)}, '
            f'pinned {list(spec.pinned_ids)}, {stand_ins} stand-in readers, '
            f'protocol={spec.protocol}, gain={spec.gain_law}, h={self.h} s')

    # --- set-up ---------------------------------------------------------------------------

    def ready_reporters(self) -> List[ReadyReporter]:
        """Return the hosted agents' readiness reports (one per agent, as a follower's)."""
        return list(self.reporters.values())

    def _subscribe(self, spec) -> Dict[int, List[object]]:
        """Create the shared subscriptions; return each hosted agent's inputs."""
        clock_sub = self.clock_reader.subscription
        links_sub = self.create_subscription(JointState, TOPIC_LINKS, self.on_links,
                                             LINKS_QOS, raw=True)
        inputs = {a: [clock_sub, links_sub] for a in spec.agent_ids}
        pinned = spec.pinned_ids
        if pinned and spec.is_observer:
            # Each measuring observer hears y0 on its own topic.
            for a in pinned:
                inputs[a].append(self.create_subscription(
                    JointState, agent_measurement_topic(a),
                    lambda msg, a=a: self.on_leader(msg, (a,)), STATE_READER_QOS, raw=True))
        elif pinned:
            sub = self.create_subscription(JointState, TOPIC_LEADER_STATE, self.on_leader,
                                           STATE_READER_QOS, raw=True)
            for a in pinned:
                inputs[a].append(sub)
        for src in spec.outside_sources:
            sub = self.create_subscription(JointState, agent_state_topic(src),
                                           lambda msg, s=src: self.on_neighbour(s, msg),
                                           STATE_READER_QOS, raw=True)
            for a in spec.receivers_of(src):
                inputs[a].append(sub)
        return inputs

    def _stand_ins(self, spec, topo) -> int:
        """Readers that one-agent followers would have and the group does not; their count."""
        wanted: List[Tuple[int, str]] = []  # (hosted agent, topic), one per missing reader
        wanted += [(a, TOPIC_LINKS) for a in spec.agent_ids[1:]]
        if not spec.is_observer:
            wanted += [(a, TOPIC_LEADER_STATE) for a in spec.pinned_ids[1:]]
        # Each outside agent's writer counts one reader per agent hearing it: the group has
        # one real reader for all its receivers.  Hosted agents' samples need no reader.
        for src in spec.outside_sources:
            wanted += [(a, agent_state_topic(src)) for a in spec.receivers_of(src)[1:]]
        self.stand_ins = [self.faces[a].create_subscription(
            JointState, topic, _never_called, STAND_IN_QOS, raw=True) for a, topic in wanted]
        return len(self.stand_ins)

    def _check_ready(self) -> None:
        """Let each hosted agent report on /ready once its own endpoints have matched."""
        for reporter in self.reporters.values():
            reporter.check()
        if all(r.ready for r in self.reporters.values()):
            self.ready_timer.cancel()

    def plant_topic(self, agent_id: int, name: str) -> str:
        """Return hosted agent ``agent_id``'s plant topic ``name`` under its namespace."""
        if name.startswith('/') or name.startswith('~'):
            raise ConfigurationError(f'state_topic / command_topic: {name!r} must be relative '
                                     'in a follower_group (each hosted agent has its own)')
        return agent_topic(agent_id, name)

    def publisher_of(self, agent_id: int) -> Publisher:
        """Return the publisher of hosted agent ``agent_id`` (held by its per-agent node)."""
        return self.pubs[agent_id]

    def record_publisher_of(self, agent_id: int) -> Publisher:
        """Return the publisher of hosted agent ``agent_id``'s samples of recorded ticks."""
        return self.record_pubs[agent_id]

    def destroy_node(self) -> None:
        """Destroy the per-agent nodes with this one."""
        for face in self.faces.values():
            face.destroy_node()
        super().destroy_node()


def _never_called(_msg: bytes) -> None:
    """Take nothing: the stand-in readers belong to nodes no executor spins."""


def main(args=None) -> None:
    """Run followers ``first_agent..last_agent`` in this process."""
    run_node(FollowerGroup, 'follower_group', args)


if __name__ == '__main__':
    main()
