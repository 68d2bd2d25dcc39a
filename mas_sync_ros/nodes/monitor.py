"""
Monitor node: records a distributed run in the simulator's trace format.

Subscribes to the leader, every agent's samples of the recorded ticks (``/agent_XX/record``:
one tick in ``record_period / control_period``, the only ones a trace row needs; set
``record_period`` to the control period to record every tick) and the link state (and, in an
observer scenario, the measurements y0 sent to the measuring agents, recorded into the bag);
for every recorded tick it writes the leader's row and one row per agent that reported (a
missing agent leaves a gap, counted in the summary) to ``run_dir/trace.csv``, flushing each
block, and rewrites ``run_dir/summary.json`` every few seconds and at exit, so Ctrl-C or a
kill loses nothing already received.  It logs a progress line every few seconds, and publishes
the run's and every agent's status on ``/diagnostics`` every ``diagnostics_period`` (1 s) and
once more at exit (``status.run_diagnostics``: the summary's figures).  With ``live_port``
set it also serves each record and status to Foxglove clients (``ros.live``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String, UInt32

from .common import check_configuration
from .configcheck import SEEN_BAD_MAC
from .lifecycle import run_node, RunEnd, RunNode
from .parameters import declare_run_parameters
from .readiness import ReadyReporter
from .writers import (ForeignReports, REPORT_MALFORMED, SEEN_CONFLICT, SEEN_WITHOUT_RUN_ID,
                      WriterWatch)
from ..core.diagnostics import RateWindow, run_diagnostics
from ..core.files import replace_json
from ..core.graph import LEADER as LEADER_ID, reachable
from ..core.metrics import RunRecords, summarize_records
from ..core.params import MONITOR
from ..core.recording import Assembled, RecordAssembler, RecordingConfig
from ..core.rundir import forget_unstarted, MONITOR_FILES, refuse_existing
from ..core.scenario import Scenario
from ..core.stamps import clock_seconds
from ..core.stepping import LinkTable
from ..core.tells import ConflictTell
from ..core.tracefile import SUMMARY_FILE, TRACE_FILE, TraceRecord, TraceWriter
from ..ros.bag import open_recorder
from ..ros.cdr import peek_header, verify_header_mac
from ..ros.codec import LinkStateCodec, SampleCodec
from ..ros.headers import agent_id_of, base_frame, LEADER_FRAME, run_frame, to_time
from ..ros.live import open_live_view
from ..ros.messages import BAD_MAC, DecodeError, diagnostics_to_msg, link_names, RUN_ID
from ..ros.topics import (agent_measurement_topic, agent_namespace, agent_record_topic,
                          agent_state_topic, CHANNEL_MEASUREMENT, DIAGNOSTICS_QOS,
                          FOREIGN_READER_QOS, LEADER_NAMESPACE, MONITOR_LINKS_QOS,
                          MONITOR_PLANT_QOS, MONITOR_QOS, STATE_QOS, TOPIC_CLOCK,
                          TOPIC_CLOCK_AUTH, TOPIC_DIAGNOSTICS, TOPIC_EFFORT_COMMANDS,
                          TOPIC_FOREIGN_WRITERS, TOPIC_JOINT_STATES, TOPIC_LEADER_STATE,
                          TOPIC_LINKS)

#: Type of the sample topics in the bag.
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
#: Wall seconds between progress lines and summary rewrites.
PROGRESS_PERIOD_S = 3.0
#: Folder of the rosbag2 recording inside the run directory.
BAG_DIR = 'bag'
#: Per record: every agent's error norm (position), gain (velocity), believed reachability
#: (effort, 1 or 0); NaN for an agent that did not report.
TOPIC_AGENTS = '/monitor/agents'
#: Per record: how many agents cannot reach the leader (centralized answer).
TOPIC_UNREACHABLE = '/monitor/unreachable'
#: Longest stretch of sim time without a valid link state from the injector that cannot
#: have frozen the links, [s]: it republishes the full state every REPUBLISH_PERIOD_S (1 s)
#: and publishes changes its default lookahead (1 s) ahead, so a longer silence means it
#: fell further behind the clock than its lookahead (hung, or starved); 0.5 s of margin.
LINKS_SILENCE_LIMIT_S = 2.5
#: Longest wait at exit for the subscribers of /diagnostics to acknowledge the final status
#: (wall seconds): a reader that does not answer delays the end by no more than this.
DIAGNOSTICS_ACK_TIMEOUT_S = 0.5


class Monitor(RunNode):
    """Records every agent's tracking error, gain and reachability."""

    def __init__(self, **kwargs) -> None:
        super().__init__('monitor', **kwargs)
        scenario = self._setup_run()
        self._setup_recording()
        self._setup_state()
        self._setup_endpoints(scenario)
        self._setup_diagnostics(scenario)
        self._setup_live_view(scenario)
        self.get_logger().info(f'recording {scenario.name} into {self.run_dir}')

    def _setup_run(self) -> Scenario:
        """Declare the run's parameters; return its scenario (ticks and records from it)."""
        scenario = declare_run_parameters(self, MONITOR)
        self.scenario = scenario
        self.seed = self.get_parameter('seed').value
        self.n = scenario.plant.n
        self.n_agents = scenario.n_agents
        self.h = scenario.simulation.control_period
        self.every = int(round(scenario.simulation.record_period / self.h))
        last_tick = int(round(scenario.simulation.horizon / self.h))
        self.last_record = last_tick - last_tick % self.every
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        return scenario

    def _setup_recording(self) -> None:
        """Open the trace in ``run_dir`` and, with ``record_bag``, the bag."""
        self.run_dir = Path(self.get_parameter('run_dir').value)
        # Before anything is opened: a run directory with another run's trace, summary or
        # bag stays as it is (core/rundir.py).
        refuse_existing(self.run_dir, MONITOR_FILES)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.writer = TraceWriter(self.run_dir / TRACE_FILE, self.n)
        self.bag = None
        self.bag_closed = False
        if self.get_parameter('record_bag').value:
            self.bag = open_recorder(self.run_dir / BAG_DIR)
            if self.bag is None:
                self.get_logger().warning(
                    'mcap (>= 1.6) or rosbags is not installed: no bag is recorded')

    def _setup_state(self) -> None:
        """Start the link table, the record assembly and the counters empty."""
        self.links = LinkTable()
        # Sim time (newest leader record tick) when a valid link state last came, and the
        # records taken while the injector had been silent longer than it may be.
        self.links_heard_t = 0.0
        self.newest_leader_t = 0.0
        self.links_silent_records = 0
        # The records, from the samples as they come (core/recording.py): in tick order,
        # complete, or given up waiting for once the leader is GAP_RECORDS records further.
        self.records = RecordAssembler(RecordingConfig(self.n_agents, self.every,
                                                       self.last_record))
        self.rec_t: List[float] = []
        self.rec_err: List[np.ndarray] = []
        self.rec_ref: List[float] = []
        self.rec_true: List[np.ndarray] = []
        self.rec_believed: List[np.ndarray] = []
        self.rec_gain: List[np.ndarray] = []
        self.rejected = 0
        self.run_id = self.get_parameter('run_id').value
        # Two different records of one agent and tick, or link states of one time.
        self.tells = ConflictTell()
        self.steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.wall0 = self._wall()

    def _setup_endpoints(self, scenario: Scenario) -> None:
        """Create the publishers and readers, the ready report and the writer watch."""
        self.pub_agents = self.create_publisher(JointState, TOPIC_AGENTS, STATE_QOS)
        self.pub_unreachable = self.create_publisher(UInt32, TOPIC_UNREACHABLE, STATE_QOS)
        self.agent_names = [f'agent_{i}' for i in range(1, self.n_agents + 1)]
        # Samples arrive serialized (raw): they go into the bag as they are, and only those
        # of recorded ticks are parsed (one in record_period / control_period).
        # With a run key every message it takes must carry a valid MAC (core/runkey.py).
        key = self.run_key
        self.codec = SampleCodec(scenario.plant.state_labels, key, self.run_id)
        self.leader_sender = self.codec.sender(run_frame(LEADER_FRAME, self.run_id),
                                               TOPIC_LEADER_STATE)
        self.measurement_channel = (None if key is None
                                    else key.channel(CHANNEL_MEASUREMENT, self.run_id))
        # Every node's report of the foreign writers it saw.
        self.foreign_reports = ForeignReports(
            self.run_id, None if key is None else key.channel(TOPIC_FOREIGN_WRITERS, self.run_id))
        self.h_ns = int(round(self.h * 1e9))
        # Link states too: a JointState of every arc's name (1375 at 1000 agents) cost the
        # monitor a deserialization and a list of names per message; the codec reads the
        # injector's layout at fixed offsets.
        self.link_codec = LinkStateCodec(
            scenario.topology.arcs, self.run_id,
            None if key is None else key.channel(TOPIC_LINKS, self.run_id))
        subs = [self.create_subscription(JointState, TOPIC_LEADER_STATE, self.on_leader,
                                         MONITOR_QOS, raw=True),
                self.create_subscription(JointState, TOPIC_LINKS, self.on_links,
                                         MONITOR_LINKS_QOS, raw=True)]
        self.agent_topics = [agent_record_topic(i) for i in range(self.n_agents + 1)]
        # Each agent's own layout, read at fixed offsets (anything else: codec.decode).
        self.decoders = [None] + [
            self.codec.sender(run_frame(f'agent_{i}', self.run_id), agent_state_topic(i))
            for i in range(1, self.n_agents + 1)]
        for i in range(1, self.n_agents + 1):
            subs.append(self.create_subscription(JointState, agent_record_topic(i),
                                                 lambda m, i=i: self.on_agent(i, m),
                                                 MONITOR_QOS, raw=True))
        self.observer = scenario.observer_c is not None
        self.error_word = 'estimation' if self.observer else 'tracking'
        if self.observer:  # only recorded: the error is against the true state x0
            for i in scenario.topology.pins:
                topic = agent_measurement_topic(int(i))
                subs.append(self.create_subscription(
                    JointState, topic, lambda m, topic=topic: self._record_raw(
                        topic, m, self.measurement_channel), MONITOR_QOS, raw=True))
        plants = list(range(1, self.n_agents + 1)) if self.get_parameter(
            'record_plants').value else []
        if self.get_parameter('record_leader_plant').value:
            plants.insert(0, LEADER_ID)
        if plants:
            subs += self._record_plants(plants)
        # Ready (for the clock's start) once every recorded topic's writer has matched.
        self.ready = ReadyReporter(self, [(sub, 1) for sub in subs], self.run_id,
                                   run_key=key)
        self.create_subscription(String, TOPIC_FOREIGN_WRITERS, self.on_foreign_report,
                                 FOREIGN_READER_QOS)
        self.config_check = check_configuration(self, scenario)
        # The clock and the agents' sample topics too: the monitor does not read them, but a
        # foreign clock drives the agents and foreign samples reach them.
        self.watch = WriterWatch(self, {
            TOPIC_CLOCK: 1, **({} if key is None else {TOPIC_CLOCK_AUTH: 1}),
            **{agent_state_topic(i): 1 for i in range(1, self.n_agents + 1)},
            **{sub.topic_name: 1 for sub in subs}}, self.run_id, key)

    def _record_plants(self, agent_ids: List[int]) -> list:
        """Subscribe to these agents' external plants (0: the leader's); return the readers."""
        # Among the readiness needs, so that the bag has them from the start.
        self.plant_stamp_ns = [0] * (self.n_agents + 1)
        subs = []
        for i in agent_ids:
            space = LEADER_NAMESPACE if i == LEADER_ID else agent_namespace(i)
            states = f'{space}/{TOPIC_JOINT_STATES}'
            commands = f'{space}/{TOPIC_EFFORT_COMMANDS}'
            subs.append(self.create_subscription(
                JointState, states, lambda m, i=i, t=states: self._on_plant_state(i, t, m),
                MONITOR_PLANT_QOS, raw=True))
            subs.append(self.create_subscription(
                Float64MultiArray, commands, lambda m, i=i, t=commands: self._on_command(i, t, m),
                MONITOR_PLANT_QOS, raw=True))
        return subs

    def _on_plant_state(self, agent_id: int, topic: str, raw: bytes) -> None:
        try:
            stamp_ns, _ = peek_header(raw)
        except ValueError:
            return  # the follower refuses and counts it; the bag keeps what it can place
        if stamp_ns >= 0 and self.bag is not None:
            self.plant_stamp_ns[agent_id] = stamp_ns
            self.bag.write_raw(topic, JOINT_STATE, raw, stamp_ns)

    def _on_command(self, agent_id: int, topic: str, raw: bytes) -> None:
        # A command has no header: it is logged at the time of the state it answers.
        if self.bag is not None:
            self.bag.write_raw(topic, FLOAT64_MULTI_ARRAY, raw, self.plant_stamp_ns[agent_id])

    def _setup_diagnostics(self, scenario: Scenario) -> None:
        """Start the progress timer and the statuses on /diagnostics."""
        self.create_timer(PROGRESS_PERIOD_S, self.on_progress, clock=self.steady)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS,
                                                     DIAGNOSTICS_QOS)
        self.rate = RateWindow()
        self.hardware_id = f'{scenario.name} seed {int(self.seed)}'
        period = float(self.get_parameter('diagnostics_period').value)
        if period > 0:
            self.create_timer(period, self.on_diagnostics, clock=self.steady)

    def _setup_live_view(self, scenario: Scenario) -> None:
        """Serve the live view on ``live_port`` (0: none)."""
        self.live = None
        port = int(self.get_parameter('live_port').value)
        if port:
            address = str(self.get_parameter('live_address').value)
            self.live = open_live_view(address, port, self.n_agents, scenario.topology.arcs,
                                       scenario.plant.state_labels,
                                       link_names(scenario.topology.arcs),
                                       self.get_logger().warning)
            if self.live is not None:
                self.get_logger().info(f'live view: ws://{address}:{self.live.port}')

    def _wall(self) -> float:
        return clock_seconds(self.steady)

    def _record(self, topic: str, msg: object, msgtype: str = JOINT_STATE,
                stamp_ns: Optional[int] = None) -> None:
        if self.bag is None:
            return
        if stamp_ns is None:
            stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp_ns < 0:
            # A forged message stamped before 1970: MCAP stores unsigned times, and one such
            # record made the bag writer raise at the next chunk and the monitor die.
            return
        self.bag.write(topic, msgtype, msg, stamp_ns)

    def _authentic(self, topic: str, raw: bytes, channel) -> bool:
        """Whether ``raw`` has a valid MAC on ``channel`` (True without a key); else counted."""
        if channel is None:
            return True
        try:
            verify_header_mac(raw, channel)
        except DecodeError:
            self.rejected += 1
            self.watch.saw(topic, SEEN_BAD_MAC)
            return False
        return True

    def _record_raw(self, topic: str, raw: bytes, channel=None) -> Optional[int]:
        """
        Record a serialized sample into the bag; return its tick (None if malformed).

        With ``channel`` (a run key's) only a message whose MAC verifies on it.
        """
        if not self._authentic(topic, raw, channel):
            return None
        try:
            stamp_ns, _ = peek_header(raw)
        except ValueError:
            self.rejected += 1
            return None
        if self.bag is not None:
            self.bag.write_raw(topic, JOINT_STATE, raw, stamp_ns)
        return (stamp_ns + self.h_ns // 2) // self.h_ns

    def on_links(self, msg: bytes) -> None:
        """Keep the link states (for the true reachability column)."""
        if not self._authentic(TOPIC_LINKS, msg, self.link_codec.channel):
            return
        try:
            stamp_ns, _ = peek_header(msg)
        except ValueError:
            stamp_ns = None
        if stamp_ns is not None and self.bag is not None:
            self.bag.write_raw(TOPIC_LINKS, JOINT_STATE, msg, stamp_ns)
        try:
            t, live = self.link_codec.decode(msg)
        except DecodeError as err:
            self.rejected += 1
            if err.reason in (RUN_ID, BAD_MAC):
                self.watch.saw(TOPIC_LINKS, SEEN_WITHOUT_RUN_ID if err.reason == RUN_ID
                               else SEEN_BAD_MAC)
            return
        if self.tells.offer(-1, stamp_ns, live.tobytes()):
            self.watch.saw(TOPIC_LINKS, SEEN_CONFLICT)
        self.links.add(t, live)
        self.links_heard_t = self.newest_leader_t

    def on_leader(self, msg: bytes) -> None:
        """Store a leader sample and write what is complete."""
        tick = self._record_raw(TOPIC_LEADER_STATE, msg, self.leader_sender.channel)
        if tick is None or not self.records.wants(tick):
            return
        try:
            frame, _, sample, _, _ = self.codec.decode(msg, self.leader_sender)
        except DecodeError:
            self.rejected += 1
            return
        base = base_frame(frame, self.run_id)
        if base is None:
            self.watch.saw(TOPIC_LEADER_STATE, SEEN_WITHOUT_RUN_ID)
        if base != LEADER_FRAME or not np.all(np.isfinite(sample.x)):
            self.rejected += 1
            return
        if self.tells.offer(0, sample.tick, bytes(msg)):
            self.watch.saw(TOPIC_LEADER_STATE, SEEN_CONFLICT)
        if self.records.wants(sample.tick):
            t = sample.tick * self.h
            if t > self.newest_leader_t:
                self.newest_leader_t = t
                if t - self.links_heard_t > LINKS_SILENCE_LIMIT_S:
                    self.links_silent_records += 1
        if sample.tick >= self.last_record:
            # The agents' final samples follow the leader's within a tick or so.
            self.run_end.begin("the leader's final sample is in")
        self._write_all(self.records.add_leader(sample.tick, sample.x))

    def on_agent(self, agent_id: int, msg: bytes) -> None:
        """Store an agent's sample (recorded ticks only) and write what is complete."""
        if not self._authentic(self.agent_topics[agent_id], msg,
                               self.decoders[agent_id].channel):
            return
        try:
            fast = self.decoders[agent_id].match(msg)
        except DecodeError:
            fast = None  # out of range: the general path below refuses it with its reason
        if fast is None:
            self._on_agent_parsed(agent_id, msg)
            return
        # The agent's own layout: its frame (run id included) matched byte for byte.
        _, stamp_ns, sample, gain, late = fast
        if self.bag is not None:
            self.bag.write_raw(self.agent_topics[agent_id], JOINT_STATE, msg, stamp_ns)
        tick = (stamp_ns + self.h_ns // 2) // self.h_ns
        if not self.records.wants(tick):
            return
        self._store(agent_id, msg, sample, gain, late)

    def _on_agent_parsed(self, agent_id: int, msg: bytes) -> None:
        """:meth:`on_agent` for a message of another layout: parsed and checked in full."""
        tick = self._record_raw(self.agent_topics[agent_id], msg)
        if tick is None or not self.records.wants(tick):
            return
        try:
            frame, _, sample, gain, late = self.codec.decode(msg, self.decoders[agent_id])
        except DecodeError:
            self.rejected += 1
            return
        base = base_frame(frame, self.run_id)
        if base is None:
            self.watch.saw(self.agent_topics[agent_id], SEEN_WITHOUT_RUN_ID)
        if base is None or agent_id_of(base) != agent_id or not np.all(np.isfinite(sample.x)):
            self.rejected += 1
            return
        self._store(agent_id, msg, sample, gain, late)

    def _store(self, agent_id: int, msg: bytes, sample, gain: float, late: int) -> None:
        """Keep an accepted sample of a recorded tick and write what is complete."""
        if self.tells.offer(agent_id, sample.tick, bytes(msg)):
            self.watch.saw(self.agent_topics[agent_id], SEEN_CONFLICT)
        if self.records.wants(sample.tick):
            # Still working off what the readers hold: not the end yet (RunEnd).
            self.run_end.progressed()
        self._write_all(self.records.add_agent(
            agent_id, sample.tick, (sample.x, gain, math.isfinite(sample.stamp)), late))

    def _write_all(self, ready: List[Assembled]) -> None:
        for rec in ready:
            self._write(rec.tick, rec.x0, rec.reports)
            if rec.tick >= self.last_record and rec.complete:
                # Nothing more to record: a spawner waiting for this exit may stop the rest.
                self.run_end.end_now('the final record is complete')

    def _write(self, k: int, x0: np.ndarray, got: Dict[int, tuple]) -> None:
        t = k * self.h
        live = self.links.state_at(t)
        true = (reachable(self.scenario.topology, live) if live is not None
                else np.zeros(self.n_agents, dtype=bool))
        record = TraceRecord.from_states(t, x0, got, true)
        self.writer.write(record)
        err, gains, believed = record.error_norm, record.gain, record.believed
        ref = float(np.linalg.norm(x0))
        out = JointState()
        out.header.stamp = to_time(t)
        out.header.frame_id = 'monitor'
        out.name = self.agent_names
        out.position = [float(v) for v in err]
        out.velocity = [float(v) for v in gains]
        out.effort = [1.0 if b else 0.0 for b in believed]
        unreachable = UInt32(data=int(self.n_agents - true.sum()))
        if self.context.ok():  # not while closing after shutdown
            self.pub_agents.publish(out)
            self.pub_unreachable.publish(unreachable)
        self._record(TOPIC_AGENTS, out)
        self._record(TOPIC_UNREACHABLE, unreachable, 'std_msgs/msg/UInt32',
                     int(round(t * 1e9)))
        self.rec_t.append(t)
        self.rec_err.append(err)
        self.rec_ref.append(ref)
        self.rec_true.append(true)
        self.rec_believed.append(believed)
        self.rec_gain.append(gains)
        if self.live is not None:
            self.live.record(t, x0, err, gains, believed, true, live,
                             self.records.late_fraction(), int(self.records.missing.sum()))

    def summary(self) -> Optional[dict]:
        """Summary of what was recorded so far (``core.metrics.summarize_records``)."""
        if not self.rec_t:
            return None
        records = RunRecords(t=np.array(self.rec_t), error_norm=np.array(self.rec_err),
                             leader_norm=np.array(self.rec_ref), gain=np.array(self.rec_gain),
                             believed=np.array(self.rec_believed), true=np.array(self.rec_true))
        return summarize_records(
            self.scenario, records, seed=int(self.seed),
            mode=self.get_parameter('mode_label').value, control_period_s=self.h,
            wall_time_s=self._wall() - self.wall0,
            distributed={
                'missing_records': [int(v) for v in self.records.missing],
                'rejected_messages': int(self.rejected),
                'lateness': self.lateness(),
                # Every node's foreign writers (graph names, unattributed data tells).
                **self.foreign_writers(),
                'links_silent_s': self.links_silent_records * self.every * self.h,
                # False until the bag is finalized at exit: after a kill, `mas-sync
                # bag-recover`.
                'bag_complete': self.bag_closed if self.bag is not None else None,
            })

    def on_foreign_report(self, msg: String) -> None:
        """Keep a node's report of the foreign writers it saw (WriterWatch.publish)."""
        refused = self.foreign_reports.take(msg.data)
        if refused is not None:
            self.rejected += 1
            if refused != REPORT_MALFORMED:  # its writer is itself a foreign writer
                self.watch.saw(TOPIC_FOREIGN_WRITERS, refused)

    def foreign_writers(self) -> dict:
        """Return the union of every node's foreign writers (this one's too) for the summary."""
        return {**self.foreign_reports.union(self.get_fully_qualified_name(), self.watch),
                'run_id_check': bool(self.run_id),
                # Only the key's fingerprint: the key is never written anywhere.
                'run_key': None if self.run_key is None else self.run_key.fingerprint}

    def lateness(self) -> dict:
        """
        How late the run was: agent-ticks at which a live input was late or absent.

        From the counts the agents publish with their samples (skipped ticks included), so
        it needs no file from another host.  Over the ticks each agent got through.
        """
        return self.records.lateness()

    def write_summary(self) -> Optional[dict]:
        """Rewrite summary.json atomically (write then rename); return what it wrote."""
        s = self.summary()
        if s is None:
            return None
        replace_json(self.run_dir / SUMMARY_FILE, s)
        return s

    def on_diagnostics(self) -> None:
        """Publish the run's and each agent's status on /diagnostics."""
        self.publish_diagnostics(self.summary(), finished=False)

    def publish_diagnostics(self, summary: Optional[dict], finished: bool) -> None:
        """Publish ``status.run_diagnostics`` of ``summary`` and the last record."""
        if summary is not None:
            self.rate.add(self._wall(), summary['simulated_s'])
        last = bool(self.rec_t)
        statuses = run_diagnostics(
            summary, hardware_id=self.hardware_id, finished=finished, rtf=self.rate.rate(),
            error_norm=self.rec_err[-1] if last else (),
            believed=self.rec_believed[-1] if last else (),
            true=self.rec_true[-1] if last else ())
        if self.context.ok():  # not while closing after shutdown
            self.pub_diagnostics.publish(
                diagnostics_to_msg(statuses, self.get_clock().now().to_msg()))
        if self.live is not None:
            self.live.diagnostics(self.rec_t[-1] if last else 0.0, statuses)

    def on_progress(self) -> None:
        """Log sim time, real-time factor, max error and unreachable count; save summary."""
        if not self.rec_t:
            self.get_logger().info('waiting for the first samples')
            return
        t = self.rec_t[-1]
        wall = self._wall() - self.wall0
        self.get_logger().info(
            f't = {t:7.2f} s  rtf {t / wall:5.2f}  max {self.error_word} error '
            f'{np.nanmax(self.rec_err[-1]):.3g}'
            f'  unreachable {int(self.n_agents - self.rec_true[-1].sum())}'
            f'  missing {int(self.records.missing.sum())}'
            f'  late {100 * (self.records.late_fraction() or 0.0):.2f} %')
        self.write_summary()
        if self.bag is not None:
            self.bag.flush()  # so that a kill loses at most this period's messages

    def on_exit(self) -> None:
        """Write what is still buffered and the final summary."""
        # It may end the moment its final record is complete: the writers as of now.
        self.watch.final_check()
        for rec in self.records.drain():
            self._write(rec.tick, rec.x0, rec.reports)
        self.writer.close()
        if self.bag is not None:
            self.bag.close()
            self.bag_closed = True
        if not self.rec_t:
            # No record: the run never started here (refused, or ended before tick 0).  What
            # this process made goes, so the same run_dir takes the next try.
            forget_unstarted(self.run_dir, [TRACE_FILE, BAG_DIR])
            self.get_logger().info(f'no record: nothing kept in {self.run_dir}')
        # The final status carries the figures of the final summary.json.
        self.publish_diagnostics(self.write_summary(), finished=True)
        if self.context.ok():
            self.pub_diagnostics.wait_for_all_acked(
                Duration(nanoseconds=int(DIAGNOSTICS_ACK_TIMEOUT_S * 1e9)))
        if self.bag is not None:
            self.get_logger().info(f'bag: {sum(self.bag.counts.values())} messages on '
                                   f'{len(self.bag.counts)} topics')
        if self.live is not None:
            self.live.close()


def main(args=None) -> None:
    """Run the monitor (``ros2 run mas_sync_ros monitor --ros-args -p run_dir:=runs/x``)."""
    run_node(Monitor, 'monitor', args)


if __name__ == '__main__':
    main()
