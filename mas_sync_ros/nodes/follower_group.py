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
samples on ``/agent_XX/state``, published by a node ``/agent_XX/follower`` that reports that
name on ``/ready`` once its endpoints have matched.  These per-agent nodes are never spun
(they publish, nothing more).  The start-up barriers of the clock, the leader and the fault
injector count readers per topic (a follower's own reader of ``/links``, of the leader, of
each neighbour): for the readers a group does not need (hosted agents hear each other in
memory and share one reader of each topic) the per-agent nodes hold best-effort, depth-1
stand-ins, never read, so those counts are today's (:data:`GRAPH_STAND_INS`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import (declare_scenario_parameters, describe, log_note, MAX_AGENT_ID,
                     MAX_LEAD_TICKS, ReadyReporter, run_node, RunEnd, WriterWatch)
from ..core.errors import ScenarioError
from ..core.group import GroupCore, LEADER_ID
from ..core.stepping import ClockGuard, GroupStepper, StepOutput, StepperConfig
from ..ros.interfaces import (agent_id_of, agent_measurement_topic, agent_namespace,
                              agent_state_topic, CLOCK_READER_QOS, decode_sample, encode_names,
                              encode_sample, from_time, LEADER_FRAME, LINKS_QOS, msg_to_links,
                              output_labels, STATE_QOS, TOPIC_CLOCK, TOPIC_LEADER_STATE,
                              TOPIC_LINKS, TOPIC_STATE)

#: How often deadlines are checked while inputs are awaited, [s] (wall clock).
DEADLINE_CHECK_PERIOD_S = 0.05
#: How often the hosted agents' endpoint matches are checked until all are ready, [s].
READY_CHECK_PERIOD_S = 0.1
#: Minimum interval between two warnings about rejected input or skipped ticks, [s].
REJECT_LOG_PERIOD_S = 5.0
#: Hold stand-in readers so that per-topic reader counts are those of one-agent followers
#: (the clock's, leader's and injector's start-up barriers count them).
GRAPH_STAND_INS = True
#: The stand-ins: never read, so keep one sample and ask for no acknowledgements.
STAND_IN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)


class FollowerGroup(Node):
    """Hosted followers ``first_agent..last_agent``: one core, one node, shared inputs."""

    def __init__(self, **kwargs) -> None:
        super().__init__('follower_group', **kwargs)
        self.declare_parameter('first_agent', 1, describe('first agent id hosted here',
                                                          int_range=(1, MAX_AGENT_ID)))
        self.declare_parameter('last_agent', 1, describe('last agent id hosted here',
                                                         int_range=(1, MAX_AGENT_ID)))
        self.declare_parameter('sample_timeout', 1.0, describe(
            "wall time to wait for a tick's samples before going on without them [s]",
            read_only=False, float_range=(0.001, 600.0)))
        self.declare_parameter('max_lag_ticks', 0, describe(
            'go on without waiting for samples once the clock is this many ticks ahead; 0 '
            'waits (lockstep), 1 or more suits a realtime clock', int_range=(0, 1000)))
        self.declare_parameter('run_dir', '', describe("directory for the hosted agents' "
                                                       'statistics files (empty: none)'))
        scenario = declare_scenario_parameters(self)
        first = self.get_parameter('first_agent').value
        last = self.get_parameter('last_agent').value
        if last < first:
            raise ScenarioError(f'last_agent: {last} is below first_agent {first}')
        if last > scenario.n_agents:
            raise ScenarioError(f'last_agent: {last} is outside 1..{scenario.n_agents} of '
                                f'scenario {scenario.name}')
        self.core = GroupCore.from_scenario(scenario, range(first, last + 1),
                                            self.get_parameter('seed').value)
        spec = self.core.spec
        self.spec = spec
        self.h = scenario.simulation.control_period
        self.arcs = scenario.topology.arcs
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.stepper = GroupStepper(self.core, StepperConfig(
            last_tick=int(round(scenario.simulation.horizon / self.h)),
            sample_timeout_s=self.get_parameter('sample_timeout').value,
            max_lag_ticks=self.get_parameter('max_lag_ticks').value,
            leader_lead_ticks=MAX_LEAD_TICKS), wall_time=self._wall)
        self.clock_guard = ClockGuard(self.h, self.stepper.config.last_tick)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        self.add_on_set_parameters_callback(self._on_set_parameters)
        labels = scenario.plant.state_labels
        self.names = encode_names(labels)
        self.leader_names = encode_names(
            output_labels(scenario.observer_c, labels) if spec.is_observer else labels)
        self.frames = {a: f'agent_{a}' for a in spec.agent_ids}
        self.rejected_total = 0
        self.debug = self.get_logger().is_enabled_for(LoggingSeverity.DEBUG)

        # One node per hosted agent, never spun: the publisher of its samples under its
        # name, its /ready report, and its stand-in readers.
        self.faces = {a: Node('follower', namespace=agent_namespace(a), context=self.context,
                              start_parameter_services=False, enable_rosout=False)
                      for a in spec.agent_ids}
        self.pubs = {a: face.create_publisher(JointState, TOPIC_STATE, STATE_QOS)
                     for a, face in self.faces.items()}
        inputs = self._subscribe(spec)
        stand_ins = self._stand_ins(spec, scenario.topology) if GRAPH_STAND_INS else 0
        topo = scenario.topology
        self.reporters = {a: ReadyReporter(self.faces[a], [(sub, 1) for sub in inputs[a]] + [
            (self.pubs[a], topo.out_degree(a) + 2)]) for a in spec.agent_ids}
        self.ready_timer = self.create_timer(READY_CHECK_PERIOD_S, self._check_ready,
                                             clock=self.steady)
        topics = {e.topic_name for subs in inputs.values() for e in subs}
        self.watch = WriterWatch(self, {**dict.fromkeys(topics, 1),
                                        **{p.topic_name: 1 for p in self.pubs.values()}})
        self.deadline_timer = self.create_timer(DEADLINE_CHECK_PERIOD_S, self.on_deadline,
                                                clock=self.steady)
        self.deadline_timer.cancel()
        self.get_logger().info(
            f'{"observers" if spec.is_observer else "agents"} {first}..{last} of '
            f'{scenario.name} in one core: outside in-neighbours {list(spec.outside_sources)}, '
            f'pinned {list(spec.pinned_ids)}, {stand_ins} stand-in readers, '
            f'protocol={spec.protocol}, gain={spec.gain_law}, h={self.h} s')

    # --- set-up ---------------------------------------------------------------------------

    def _subscribe(self, spec) -> Dict[int, List[object]]:
        """Create the shared subscriptions; return each hosted agent's inputs."""
        clock_sub = self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock,
                                             CLOCK_READER_QOS)
        links_sub = self.create_subscription(JointState, TOPIC_LINKS, self.on_links,
                                             LINKS_QOS)
        inputs = {a: [clock_sub, links_sub] for a in spec.agent_ids}
        pinned = spec.pinned_ids
        if pinned and spec.is_observer:
            # Each measuring observer hears y0 on its own topic.
            for a in pinned:
                inputs[a].append(self.create_subscription(
                    JointState, agent_measurement_topic(a),
                    lambda msg, a=a: self.on_leader(msg, (a,)), STATE_QOS, raw=True))
        elif pinned:
            sub = self.create_subscription(JointState, TOPIC_LEADER_STATE, self.on_leader,
                                           STATE_QOS, raw=True)
            for a in pinned:
                inputs[a].append(sub)
        for src in spec.outside_sources:
            sub = self.create_subscription(JointState, agent_state_topic(src),
                                           lambda msg, s=src: self.on_neighbour(s, msg),
                                           STATE_QOS, raw=True)
            for a in spec.receivers_of(src):
                inputs[a].append(sub)
        return inputs

    def _stand_ins(self, spec, topo) -> int:
        """Readers that one-agent followers would have and the group does not; their count."""
        wanted: List[Tuple[int, str]] = []  # (hosted agent, topic), one per missing reader
        wanted += [(a, TOPIC_LINKS) for a in spec.agent_ids[1:]]
        if not spec.is_observer:
            wanted += [(a, TOPIC_LEADER_STATE) for a in spec.pinned_ids[1:]]
        hosted = set(spec.agent_ids)
        for src in sorted({int(s) for s in spec.arc_src if s != LEADER_ID}):
            receivers = spec.receivers_of(src)
            keep = receivers if src in hosted else receivers[1:]
            wanted += [(a, agent_state_topic(src)) for a in keep]
        self.stand_ins = [self.faces[a].create_subscription(
            JointState, topic, _never_called, STAND_IN_QOS, raw=True) for a, topic in wanted]
        return len(self.stand_ins)

    def _wall(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == 'sample_timeout':
                self.stepper.config = dataclasses.replace(self.stepper.config,
                                                          sample_timeout_s=float(param.value))
        return SetParametersResult(successful=True)

    def _check_ready(self) -> None:
        """Let each hosted agent report on /ready once its own endpoints have matched."""
        for reporter in self.reporters.values():
            reporter.check()
        if all(r.ready for r in self.reporters.values()):
            self.ready_timer.cancel()

    # --- inputs ---------------------------------------------------------------------------

    def _count_reject(self, reason: str, src: object) -> None:
        self.rejected_total += 1
        self.get_logger().warning(
            f'dropped a sample from {src}: {reason} ({self.rejected_total} dropped so far)',
            throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def on_clock(self, msg: Clock) -> None:
        """Hand the shared clock's tick to the stepper."""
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
        """Decode an outside in-neighbour's sample and offer it."""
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

    def on_leader(self, msg: bytes, agents: Optional[Sequence[int]] = None) -> None:
        """Decode a leader sample (state, or an observer's measurement) and offer it."""
        try:
            frame, sample, _, _ = decode_sample(msg, self.spec.leader_dim, self.leader_names)
        except ValueError as exc:
            self._count_reject(self.core.count_rejection(LEADER_ID, str(exc), agents), 'leader')
            return
        if frame != LEADER_FRAME:
            self._count_reject(self.core.count_rejection(LEADER_ID, 'unknown_sender', agents),
                               'leader')
            return
        out = self.stepper.on_leader(sample.tick, sample.x, agents)
        if out.rejected:
            self._count_reject(out.rejected, 'leader')
        self._handle(out)

    def on_deadline(self) -> None:
        """Deadline timer: go on where a wait has timed out."""
        self._handle(self.stepper.on_deadline())

    # --- outputs --------------------------------------------------------------------------

    def _handle(self, out: StepOutput) -> None:
        """Publish what the stepper produced, log its notes, run the timer while waiting."""
        h = self.h
        for p in out.published:
            self.pubs[p.agent_id].publish(encode_sample(
                self.frames[p.agent_id], p.sample, p.sample.tick * h, self.names, p.gain,
                p.late_ticks))
        if out.published and out.published[-1].sample.tick == self.stepper.config.last_tick:
            self.run_end.begin('published the final samples')
        for note in out.notes:
            log_note(self.get_logger(), note, REJECT_LOG_PERIOD_S)
        if self.debug:
            for r in out.controlled:
                self.get_logger().debug(
                    f'tick {r.tick}: gains {r.gain.round(4).tolist()}, reachable '
                    f'{r.reachable.astype(int).tolist()}, pinned {r.pinned.astype(int).tolist()}'
                    f', used {r.neighbours_used.tolist()}, missing '
                    f'{r.neighbours_missing.tolist()}')
        # The deadline timer runs only while inputs are awaited.
        if out.waiting and self.deadline_timer.is_canceled():
            self.deadline_timer.reset()
        elif not out.waiting and not self.deadline_timer.is_canceled():
            self.deadline_timer.cancel()

    def on_exit(self) -> None:
        """Write each hosted agent's counters to ``run_dir/agent_<id>.json`` (if set)."""
        run_dir = self.get_parameter('run_dir').value
        if not run_dir:
            return
        path = Path(run_dir)
        path.mkdir(parents=True, exist_ok=True)
        now = self.get_clock().now().nanoseconds * 1e-9
        for i, a in enumerate(self.spec.agent_ids):
            stats = {**self.core.statistics(i), 'written_at_s': now,
                     'foreign_writers': self.watch.foreign}
            (path / f'agent_{a:02d}.json').write_text(json.dumps(stats))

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
