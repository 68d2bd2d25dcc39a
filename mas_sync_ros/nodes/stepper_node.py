"""
What a follower node and a follower group share: feeding the core's state machine.

:class:`StepperNode` holds a :class:`~mas_sync_ros.core.group.GroupCore` of the hosted
agents (one for ``follower``, several for ``follower_group``) and its
:class:`~mas_sync_ros.core.stepping.GroupStepper`, and moves messages and timer events into it:
the clock (through :class:`~mas_sync_ros.core.stepping.ClockGuard`), link states, neighbour and
leader samples (decoded from CDR bytes), the deadline timer; it publishes the samples the
stepper hands over the moment they are announced (before the tick is integrated), logs the
stepper's notes and writes the hosted agents' statistics at exit.  A subclass creates
the endpoints, a :class:`~mas_sync_ros.nodes.writers.WriterWatch` as ``watch``, and says which
publishers carry an agent's samples (:meth:`publisher_of`, and :meth:`record_publisher_of`
for the samples of the recorded ticks, which the monitor hears).

Per published tick the process also sends one completion on ``/tick_done`` for all its
agents: the lockstep clock waits for those, one message per process and tick, and hears no
sample topic at all.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
import time
from typing import Optional, Sequence, Tuple

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.logging import LoggingSeverity
from rclpy.publisher import Publisher
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from .common import ClockReader, log_note
from .lifecycle import RunEnd, RunNode
from .profiling import profile_stepper_node
from .writers import SEEN_CONFLICT, seen_kind
from ..core.errors import ConfigurationError
from ..core.group import GroupCore, LEADER_ID
from ..core.joints import JointMap, MALFORMED
from ..core.params import (follower_max_lag_ticks, MAX_LEAD_TICKS, PLANT_CHOICES,
                           PLANT_EXTERNAL)
from ..core.plantlink import PlantLinkConfig, PlantLinks
from ..core.rundir import agent_file, AGENTS_DIR, refuse_existing, RESTART_HOW
from ..core.scenario import Scenario
from ..core.stamps import clock_seconds, NANOSECONDS_PER_SECOND
from ..core.stepping import ClockGuard, GroupStepper, Published, StepOutput, StepperConfig
from ..core.tells import ConflictTell
from ..ros.cdr import done_frame, encode_tick_done
from ..ros.codec import LinkStateCodec, SampleCodec
from ..ros.headers import agent_id_of, base_frame, LEADER_FRAME, run_frame
from ..ros.messages import BAD_MAC, DecodeError, joint_state_parts, output_labels, RUN_ID
from ..ros.topics import (agent_measurement_topic, agent_state_topic, CHANNEL_MEASUREMENT,
                          PLANT_QOS, TICK_DONE_QOS, TOPIC_LEADER_STATE, TOPIC_LINKS,
                          TOPIC_TICK_DONE)

#: How often deadlines are checked while inputs are awaited, [s] (wall clock).
DEADLINE_CHECK_PERIOD_S = 0.05
#: Minimum interval between two warnings about rejected input or skipped ticks, [s].
REJECT_LOG_PERIOD_S = 5.0


class StepperNode(RunNode):
    """A node that hosts agents ``agent_ids`` of a scenario in one core and steps them."""

    def setup_stepper(self, scenario: Scenario, agent_ids: Sequence[int]) -> None:
        """Build the core, the stepper and the shared state (after parameters are declared)."""
        external = self._plant_choice(scenario)
        run_dir = self.get_parameter('run_dir').value
        if run_dir and not self.get_parameter('restarted').value:
            # At the start, not at the exit: another run's statistics stay as they are.
            refuse_existing(run_dir, [agent_file(a) for a in agent_ids], RESTART_HOW)
        self.core = GroupCore.from_scenario(scenario, agent_ids,
                                            self.get_parameter('seed').value, external)
        self.spec = self.core.spec
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        # The run's identity (ros/headers.py): frames carry it, the clock its tag; with a
        # run key every message read and written carries a MAC (core/runkey.py).
        self.run_id = self.get_parameter('run_id').value
        key = self.run_key
        self.link_codec = LinkStateCodec(
            scenario.topology.arcs, self.run_id,
            None if key is None else key.channel(TOPIC_LINKS, self.run_id))
        # Two different samples for one agent and tick, or link states for one time, come
        # from two writers (core/tells.py); inputs dropped before the core, per kind.
        self.tells = ConflictTell()
        self.dropped = {}
        self._drop_logged_wall = -REJECT_LOG_PERIOD_S
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        # send looks _send up at each call, so that a profile's timed _send is the one called.
        self.stepper = GroupStepper(self.core, StepperConfig(
            last_tick=self.last_tick,
            sample_timeout_s=self.get_parameter('sample_timeout').value,
            max_lag_ticks=self._max_lag_ticks(),
            leader_lead_ticks=MAX_LEAD_TICKS), wall_time=self._wall,
            send=lambda published: self._send(published),
            plants=self._plant_links(scenario) if external else None,
            command=self._publish_commands)
        self.profile = (profile_stepper_node(self, self.stepper)
                        if self.get_parameter('profile_callbacks').value else None)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.clock_guard = ClockGuard(self.h, self.last_tick)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        labels = scenario.plant.state_labels
        # Samples travel as CDR bytes (ros/codec.py): a sender's layout is the same in every
        # message, so it is laid out once here, and what comes is compared with the layout of
        # the sender expected on the topic first.
        self.codec = SampleCodec(labels, key, self.run_id)
        self.leader_codec = SampleCodec(
            output_labels(scenario.observer_c, labels) if self.spec.is_observer else labels,
            key, self.run_id)
        self.encoders = {a: self.codec.sender(run_frame(f'agent_{a}', self.run_id),
                                              agent_state_topic(a))
                         for a in self.spec.agent_ids}
        self.sources = {s: self.codec.sender(run_frame(f'agent_{s}', self.run_id),
                                             agent_state_topic(s))
                        for s in self.spec.outside_sources}
        self.leader_sender = self.leader_codec.sender(
            run_frame(LEADER_FRAME, self.run_id),
            CHANNEL_MEASUREMENT if self.spec.is_observer else TOPIC_LEADER_STATE)
        self.record_every = int(round(scenario.simulation.record_period / self.h))
        self.h_ns = int(round(self.h * NANOSECONDS_PER_SECOND))
        self.done_pub = self.create_publisher(Header, TOPIC_TICK_DONE, TICK_DONE_QOS)
        self.done_frame = run_frame(done_frame(self.spec.agent_ids), self.run_id)
        self.done_channel = None if key is None else key.channel(TOPIC_TICK_DONE, self.run_id)
        # The clock's ticks: /clock, or with a key its authenticated companion.
        self.clock_reader = ClockReader(self, self.h, self.run_id, key, self.on_clock)
        # Hosted agents whose sample topic has had a reader (see _handle).
        self.read_agents = set()
        self.rejected_total = 0
        #: Longest wall time one tick's publishing took, [s] (see _send).
        self.longest_send_s = 0.0
        # Per-tick debug lines are formatted only when debug logging is on.
        self.debug = self.get_logger().is_enabled_for(LoggingSeverity.DEBUG)
        self.deadline_timer = self.create_timer(DEADLINE_CHECK_PERIOD_S, self.on_deadline,
                                                clock=self.steady)
        self.deadline_timer.cancel()

    def _plant_choice(self, scenario: Scenario) -> bool:
        """Return whether the plant is external; refuse what cannot be (exit 2)."""
        choice = self.get_parameter('plant').value
        if choice not in PLANT_CHOICES:
            raise ConfigurationError(
                f'plant: {choice!r} is not one of {", ".join(PLANT_CHOICES)}')
        if choice == PLANT_EXTERNAL and scenario.observer_c is not None:
            raise ConfigurationError(
                f'plant: {PLANT_EXTERNAL} is not for an observer scenario ({scenario.name}): an '
                'observer estimates, it drives nothing')
        return choice == PLANT_EXTERNAL

    def plant_topic(self, agent_id: int, name: str) -> str:
        """Return the name of plant topic ``name`` of a hosted agent (relative: as given)."""
        return name

    def _plant_links(self, scenario: Scenario) -> PlantLinks:
        """Subscribe to the hosted agents' plants, make their command publishers."""
        cap = self.get_parameter('command_saturation').value
        joints = JointMap.for_plant(scenario.plant, cap if cap > 0 else None)
        state_name = self.get_parameter('state_topic').value
        command_name = self.get_parameter('command_topic').value
        self.plant_subs, self.command_pubs = {}, []
        for i, a in enumerate(self.spec.agent_ids):
            self.plant_subs[a] = self.create_subscription(
                JointState, self.plant_topic(a, state_name),
                lambda msg, i=i: self.on_plant_state(i, msg), PLANT_QOS)
            self.command_pubs.append(self.create_publisher(
                Float64MultiArray, self.plant_topic(a, command_name), PLANT_QOS))
        topics = tuple(self.plant_subs[a].topic_name for a in self.spec.agent_ids)
        return PlantLinks(self.spec.agent_ids, PlantLinkConfig(
            joints, lockstep=self._max_lag_ticks() == 0, control_period=self.h,
            late_ticks=self.get_parameter('state_late_ticks').value,
            timeout_s=self.get_parameter('plant_timeout').value, topics=topics))

    def plant_needs(self, agent_id: int) -> list:
        """Return a hosted agent's plant endpoints for its readiness (none: internal)."""
        if self.stepper.plants is None:
            return []
        i = self.spec.agent_ids.index(agent_id)
        return [(self.plant_subs[agent_id], 1), (self.command_pubs[i], 1)]

    def _max_lag_ticks(self) -> int:
        given = self.get_parameter('max_lag_ticks').value
        return given if given >= 0 else follower_max_lag_ticks(self.get_parameter('mode').value)

    def publisher_of(self, agent_id: int) -> Publisher:
        """Return the publisher of hosted agent ``agent_id``'s samples."""
        raise NotImplementedError

    def record_publisher_of(self, agent_id: int) -> Publisher:
        """Return the publisher of hosted agent ``agent_id``'s samples of recorded ticks."""
        raise NotImplementedError

    def _wall(self) -> float:
        return clock_seconds(self.steady)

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

    def _drop(self, topic: str, kind: str, reason: str) -> None:
        """Count an input dropped before the core (``kind``: its input) as a foreign writer's."""
        key = f'{kind}.{reason}'
        self.dropped[key] = self.dropped.get(key, 0) + 1
        self.watch.saw(topic, seen_kind(reason))
        self.rejected_total += 1
        # A flood's messages come by the thousand: the line's own throttle (rclpy looks up
        # the call site on every call) would cost more than the refusal; this one is a clock.
        now = time.monotonic()
        if now - self._drop_logged_wall >= REJECT_LOG_PERIOD_S:
            self._drop_logged_wall = now
            self.get_logger().warning(
                f'dropped input from {kind}: {reason} ({self.rejected_total} dropped so far; '
                f'{sum(self.dropped.values())} without the run id or its MAC)')

    def _tell(self, topic: str, source: int, key: int, payload: bytes) -> None:
        """Report a second, different message for one key (taken as before: which is right?)."""
        if self.tells.offer(source, key, payload):
            self.watch.saw(topic, SEEN_CONFLICT)

    def on_clock(self, msg: Clock) -> None:
        """Hand the shared clock's tick to the stepper (within the run, see ClockGuard)."""
        try:
            tick = self.clock_reader.tick(msg)
        except DecodeError as err:
            self._drop(self.clock_reader.topic, 'clock', err.reason)
            return
        if not self.clock_guard.accept(tick):
            if tick > self.stepper.clock_tick:
                self._count_reject('clock_step', 'clock')
            return
        self._handle(self.stepper.on_clock(tick))

    def on_links(self, msg: bytes) -> None:
        """Hand a link state (full state, effective from its stamp) to the stepper."""
        try:
            t, live, until = self.link_codec.decode_state(msg)
        except DecodeError as err:
            if err.reason in (RUN_ID, BAD_MAC):
                self._drop(TOPIC_LINKS, 'links', err.reason)
            else:
                self._count_reject(err.reason, 'links')
            return
        self._tell(TOPIC_LINKS, -1, int(round(t * NANOSECONDS_PER_SECOND)), live.tobytes())
        self._handle(self.stepper.on_links(t, live, until=until))

    def on_neighbour(self, src: int, msg: bytes) -> None:
        """Decode an outside in-neighbour's sample and offer it."""
        try:
            frame, _, sample, _, _ = self.codec.decode(msg, self.sources.get(src),
                                                       agent_state_topic(src))
        except DecodeError as err:
            if err.reason == BAD_MAC:
                self.core.count_rejection(src, BAD_MAC)
                self._drop(agent_state_topic(src), f'agent_{src}', BAD_MAC)
            else:
                self._count_reject(self.core.count_rejection(src, err.reason), src)
            return
        base = base_frame(frame, self.run_id)
        if base is None:
            self.core.count_rejection(src, RUN_ID)
            self._drop(agent_state_topic(src), f'agent_{src}', RUN_ID)
            return
        if agent_id_of(base) != src:
            self._count_reject(self.core.count_rejection(src, 'unknown_sender'), frame)
            return
        self._tell(agent_state_topic(src), src, sample.tick, bytes(msg))
        out = self.stepper.on_sample(src, sample)
        if out.rejected:
            self._count_reject(out.rejected, src)
        self._handle(out)

    def on_leader(self, msg: bytes, agents: Optional[Sequence[int]] = None) -> None:
        """Decode a leader sample (state, or an observer's measurement) and offer it."""
        topic = TOPIC_LEADER_STATE if agents is None else agent_measurement_topic(agents[0])
        try:
            frame, _, sample, _, _ = self.leader_codec.decode(msg, self.leader_sender)
        except DecodeError as err:
            if err.reason == BAD_MAC:
                self.core.count_rejection(LEADER_ID, BAD_MAC, agents)
                self._drop(topic, 'leader', BAD_MAC)
            else:
                self._count_reject(self.core.count_rejection(LEADER_ID, err.reason, agents),
                                   'leader')
            return
        base = base_frame(frame, self.run_id)
        if base is None:
            self.core.count_rejection(LEADER_ID, RUN_ID, agents)
            self._drop(topic, 'leader', RUN_ID)
            return
        if base != LEADER_FRAME:
            self._count_reject(self.core.count_rejection(LEADER_ID, 'unknown_sender', agents),
                               'leader')
            return
        self._tell(topic, LEADER_ID, sample.tick, bytes(msg))
        out = self.stepper.on_leader(sample.tick, sample.x, agents)
        if out.rejected:
            self._count_reject(out.rejected, 'leader')
        self._handle(out)

    def on_plant_state(self, index: int, msg: JointState) -> None:
        """Offer a hosted agent's joint state from its plant (refusals counted, logged)."""
        parts = joint_state_parts(msg)
        if parts is None:
            self.stepper.plants.count_refused(index, MALFORMED)
            return
        out = self.stepper.on_plant_state(index, *parts)
        if out.rejected:
            self.get_logger().warning(
                f'refused a joint state from the plant of agent {self.spec.agent_ids[index]}: '
                f'{out.rejected} ({sum(self.stepper.plants.refused[index].values())} so far)',
                throttle_duration_sec=REJECT_LOG_PERIOD_S)
        self._handle(out)

    def _publish_commands(self, data) -> None:
        """Publish a tick's commands, one per hosted agent, to their plants."""
        for pub, d in zip(self.command_pubs, data):
            pub.publish(Float64MultiArray(data=d))

    def on_deadline(self) -> None:
        """Deadline timer: go on where a wait has timed out."""
        self._handle(self.stepper.on_deadline())

    # --- outputs --------------------------------------------------------------------------

    def _send(self, published: Sequence[Published]) -> None:
        """Publish a tick's samples and the process's tick completion, as they are announced."""
        # A publish that blocks (DDS waiting on a full socket buffer) stalls the control loop:
        # measured, so a run can tell (statistics), and a stall of a period or more is logged.
        start = time.monotonic()
        self._publish(published)
        took = time.monotonic() - start
        if took > self.longest_send_s:
            self.longest_send_s = took
        if took >= self.h and published:
            self.get_logger().warning(
                f'publishing tick {published[-1].sample.tick} took {took * 1e3:.0f} ms, '
                f'longer than a period (longest so far {self.longest_send_s * 1e3:.0f} ms)',
                throttle_duration_sec=REJECT_LOG_PERIOD_S)

    def _publish(self, published: Sequence[Published]) -> None:
        for p in published:
            # A sample is written once its topic has had a reader: a group's hosted agents
            # that only hosted agents hear (in memory) are read by no one, and writing their
            # samples anyway cost 30 agents in one process 15 % of their rate.  Once a
            # reader has matched, every sample is written (the transient-local history then
            # serves a reader that comes back after a restart).
            pub = self.publisher_of(p.agent_id)
            to_state = p.agent_id in self.read_agents or pub.get_subscription_count() > 0
            if to_state:
                self.read_agents.add(p.agent_id)
            to_record = p.sample.tick % self.record_every == 0
            if not (to_state or to_record):
                continue
            raw = self.encoders[p.agent_id].encode(p.sample, p.sample.tick * self.h, p.gain,
                                                   p.late_ticks)
            if to_state:
                pub.publish(raw)
            if to_record:
                self.record_publisher_of(p.agent_id).publish(raw)
        if published:
            # Every hosted agent is at the group's tick: the newest published tick is done.
            tick = max(p.sample.tick for p in published)
            self.done_pub.publish(encode_tick_done(self.done_frame, tick * self.h_ns,
                                                   self.done_channel))
            if tick == self.last_tick:
                self.run_end.begin('published the final samples')

    def _handle(self, out: StepOutput) -> None:
        """Log what the stepper noted, run the deadline timer while inputs are awaited."""
        log = self.get_logger()
        for note in out.notes:
            log_note(log, note, REJECT_LOG_PERIOD_S)
        if self.debug:
            for r in out.controlled:
                log.debug(f'tick {r.tick}: gains {r.gain.round(4).tolist()}, reachable '
                          f'{r.reachable.astype(int).tolist()}, pinned '
                          f'{r.pinned.astype(int).tolist()}, used {r.neighbours_used.tolist()}'
                          f', missing {r.neighbours_missing.tolist()}')
        # The deadline timer runs only while inputs are awaited: hosted agents that are
        # caught up with the clock are woken by messages alone.
        if out.waiting and self.deadline_timer.is_canceled():
            self.deadline_timer.reset()
        elif not out.waiting and not self.deadline_timer.is_canceled():
            self.deadline_timer.cancel()

    def hosted_agents(self) -> Tuple[int, ...]:
        """Return the agent ids this process hosts."""
        return tuple(self.spec.agent_ids)

    def on_exit(self) -> None:
        """Write each hosted agent's counters to ``run_dir/agents/agent_<id>.json`` (if set)."""
        run_dir = self.get_parameter('run_dir').value
        if not run_dir or self.clock_guard.tick < 0:
            return  # no run_dir, or the run never started: the same run_dir takes a new try
        self.watch.final_check()
        path = Path(run_dir) / AGENTS_DIR
        path.mkdir(parents=True, exist_ok=True)
        now = clock_seconds(self.get_clock())
        # The process's figures, the same in every hosted agent's file (agents: their count).
        profile = (None if self.profile is None
                   else {**self.profile.report(), 'agents': len(self.spec.agent_ids)})
        for i, a in enumerate(self.spec.agent_ids):
            stats = {**self.core.statistics(i), 'foreign_writers': self.watch.report(),
                     'foreign_messages': self.watch.messages, 'dropped': self.dropped,
                     'conflicts': self.tells.total, 'run_id_check': bool(self.run_id),
                     'run_key': None if self.run_key is None else self.run_key.fingerprint,
                     'longest_send_s': self.longest_send_s,
                     'late_link_states': self.stepper.late_link_states,
                     'overdue_link_ticks': self.stepper.overdue_link_ticks, 'written_at_s': now}
            if profile is not None:
                stats['profile'] = profile
            if self.stepper.plants is not None:
                stats['plant'] = self.stepper.plants.statistics(i)
            (Path(run_dir) / agent_file(a)).write_text(json.dumps(stats))
