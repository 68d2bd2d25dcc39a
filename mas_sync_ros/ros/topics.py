"""Topic names of a run and the QoS profiles of their writers and readers."""

from __future__ import annotations

from typing import Optional

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.params import EFFORT_COMMANDS, JOINT_STATES

#: Global topics (absolute); per-agent topics are relative to the agent's namespace.
TOPIC_CLOCK = '/clock'
#: With a run key, the clock's authenticated companion of each ``/clock`` tick
#: (std_msgs/Header: the tick's stamp, frame ``<run_id>/clock#<MAC>``), which the nodes take
#: their ticks from: rosgraph_msgs/Clock has no field a MAC could go in.
TOPIC_CLOCK_AUTH = '/clock/auth'
#: The MAC channel of every observer's measurement topic: the leader sends the same y0 to
#: each, so one MAC serves all (a measurement moved to another measuring agent's topic is
#: what that agent is sent anyway); ``/leader/state`` is another channel.
CHANNEL_MEASUREMENT = '/agent_XX/measurement'
TOPIC_LINKS = '/links'
#: The leader's namespace: its external plant's relative topics are under it.
LEADER_NAMESPACE = '/leader'
TOPIC_LEADER_STATE = f'{LEADER_NAMESPACE}/state'
TOPIC_STATE = 'state'
#: An agent's samples of the recorded ticks (every ``record_period``), for the monitor: the
#: same messages as on ``state``, so the monitor neither takes nor is sent the others.
TOPIC_RECORD = 'record'
#: Per tick and follower process, once all its agents have published their samples of the
#: tick (std_msgs/Header: stamp = the tick's time, frame_id = the agent ids, comma-separated):
#: what the lockstep clock waits for, one message per process instead of one per agent.
TOPIC_TICK_DONE = '/tick_done'
#: Observer scenarios: the leader's output ``y0 = C x0``, published only under the namespace
#: of each agent that measures it (the pinned agents); ``/leader/state`` then carries the
#: external system's true state for the monitor and the clock only.
TOPIC_MEASUREMENT = 'measurement'
#: Start-up barrier: each node publishes its fully qualified name here once its own readers
#: and writers have matched the endpoints the run needs (std_msgs/String).
TOPIC_READY = '/ready'
#: The run's configuration as the clock loaded it (std_msgs/String, JSON,
#: :func:`~mas_sync_ros.core.configdigest.encode_announcement`): every other node compares its
#: own with it and refuses to run on another one.
TOPIC_RUN_CONFIG = '/run_config'
#: Every other node's configuration, for the clock (same format).
TOPIC_NODE_CONFIG = '/run_config/nodes'
#: The monitor's statuses of the run and of each agent (diagnostic_msgs/DiagnosticArray),
#: what rqt_runtime_monitor and Foxglove's diagnostics panel read.
TOPIC_DIAGNOSTICS = '/diagnostics'
#: Nodes report the foreign writers they see here (std_msgs/String, JSON
#: ``{"node", "run_id", "foreign": {topic: [writer, ...]}, "messages": {topic: {kind: n}}}``):
#: the monitor puts the union into ``summary.json``, also for nodes on other hosts.
TOPIC_FOREIGN_WRITERS = '/foreign_writers'
#: An external plant's state (sensor_msgs/JointState), relative to the agent's namespace: what
#: ros2_control's ``joint_state_broadcaster`` publishes.
TOPIC_JOINT_STATES = JOINT_STATES
#: An external plant's input (std_msgs/Float64MultiArray, ``u`` in B's column order), relative
#: to the agent's namespace: what ``effort_controllers/JointGroupEffortController`` named
#: ``effort_controller`` takes.
TOPIC_EFFORT_COMMANDS = EFFORT_COMMANDS


def agent_namespace(agent_id: int) -> str:
    """Namespace of agent ``agent_id``: ``/agent_07`` (two digits at least)."""
    return f'/agent_{agent_id:02d}'


def agent_state_topic(agent_id: int) -> str:
    """Absolute state topic of agent ``agent_id``."""
    return f'{agent_namespace(agent_id)}/{TOPIC_STATE}'


def agent_record_topic(agent_id: int) -> str:
    """Absolute record topic of an agent (what the monitor subscribes to)."""
    return f'{agent_namespace(agent_id)}/{TOPIC_RECORD}'


def agent_measurement_topic(agent_id: int) -> str:
    """Absolute measurement topic of agent ``agent_id`` (observer scenarios)."""
    return f'{agent_namespace(agent_id)}/{TOPIC_MEASUREMENT}'


def agent_topic(agent_id: int, name: str) -> str:
    """Absolute name of relative topic ``name`` under agent ``agent_id``'s namespace."""
    return f'{agent_namespace(agent_id)}/{name}'


def _latched(depth: Optional[int]) -> QoSProfile:
    """Reliable, transient-local QoS keeping ``depth`` samples (None: all)."""
    history = HistoryPolicy.KEEP_ALL if depth is None else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=depth or 0,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _volatile(depth: int) -> QoSProfile:
    """Reliable, volatile QoS keeping the last ``depth`` samples."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


#: Samples: reliable, and transient-local with a short history so a subscriber that matches
#: a little late (start-up, restart) still gets the recent ticks.
STATE_QOS = _latched(20)
#: The followers' readers of samples: the same, and a deep history, so that a writer that
#: floods an agent's topic (a keyless topic: every writer's samples share one history) does
#: not push the agent's own sample out before it is taken (a 20-deep one lost it under a
#: 5,000 message/s flood).
STATE_READER_QOS = _latched(1000)
#: What the monitor hears: the lockstep clock does not wait for the monitor, so under load it
#: may fall many ticks behind; a deep reader history keeps every sample until it is taken.
MONITOR_QOS = _latched(2000)
#: Readiness: one message per node, kept by its writer for a clock that matches late.
READY_QOS = _latched(1)
#: The clock's reader of readiness: every node's message must be kept until taken (a
#: depth-1 reader of a keyless topic keeps one sample for *all* writers and lost 25 of 34).
READY_READER_QOS = _latched(None)
#: Configurations: the clock's announcement is kept for nodes that start later; the clock's
#: reader of the nodes' keeps every node's (one keyless topic, many writers).
RUN_CONFIG_QOS = _latched(1)
NODE_CONFIG_READER_QOS = _latched(None)
#: Link states kept by the writer (and each reader) of ``/links``.
LINKS_DEPTH = 200
#: Link states are published ahead of their effective time; late joiners need the recent
#: and the announced future ones (the injector keeps fewer than LINKS_DEPTH ahead).
LINKS_QOS = _latched(LINKS_DEPTH)
#: The monitor's reader of ``/links``: the lockstep clock does not wait for the monitor, so
#: under load it takes the link states long after they came, and a reader keeping 200
#: overwrote those it had not taken yet: at 1000 agents (about 1000 states per sim second, the
#: monitor 1.9 s of sim time behind at most) its true-reachability column differed from the
#: simulation's at 25 of 41 records.  Link states it holds unread cost their size (25 kB
#: each at 1375 arcs) only while it lags.
MONITOR_LINKS_QOS = _latched(10_000)
#: The clock: reliable, and transient-local so that a subscriber matching just after a tick
#: was published (start-up, a restarted follower) still gets the current time.
CLOCK_QOS = _latched(1)
#: Readers of the clock keep more than one tick: with depth 1 a second message arriving before
#: the first is taken replaces it, and a stray writer's rejected tick then ate a real one
#: (a follower waited 3 s for a lockstep tick it had lost).
CLOCK_READER_QOS = _latched(10)
#: Diagnostics: reliable and volatile, a short history, as ``diagnostic_updater`` publishes
#: (a reliable writer also serves best-effort readers).
DIAGNOSTICS_QOS = _volatile(10)
#: Tick completions: reliable; volatile, since only the current tick's matter.  One keyless
#: topic written by every follower process: the reader's history holds the samples of all
#: writers together, so it is deep.
TICK_DONE_QOS = _volatile(10)
TICK_DONE_READER_QOS = _volatile(1000)
#: An external plant's state and command topics: ros2_control's system default QoS
#: (reliable, volatile, keep last 10), so that a follower matches a plain
#: ``joint_state_broadcaster`` and ``JointGroupEffortController`` (a transient-local reader
#: would not match their volatile writers).
PLANT_QOS = _volatile(10)
#: The monitor's readers of the plant topics: the same, and deep, since the lockstep clock does
#: not wait for the monitor (a depth-10 reader lost 5 of an agent's 50 commands under load).
MONITOR_PLANT_QOS = _volatile(2000)
#: Each node's report on ``/foreign_writers`` is kept by its writer (a monitor that matches
#: late gets it); the monitor's reader keeps every node's (one keyless topic, many writers).
FOREIGN_QOS = _latched(1)
FOREIGN_READER_QOS = _latched(None)
