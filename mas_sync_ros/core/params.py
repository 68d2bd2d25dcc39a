"""
The run's parameters: one table, from which the nodes, the spawner and the digest take them.

Each :class:`RunParameter` of :data:`RUN_PARAMETERS` says once what a parameter is: its
name, type, range and description, the nodes that declare it, the scenario key it
overrides (none: a node-only parameter) and the spawner's flag for it (none: the spawner
has no option for it).  From the table come

* the nodes' declarations, each with its ParameterDescriptor (``nodes/parameters.py``);
* the scenario overrides a node's parameters make (:func:`scenario_sets`), so the digest of
  the run's configuration (:mod:`.configdigest`) covers them as the scenario's own keys;
* the spawner's options and their one-line range errors (``spawner/cli.py``), the fields of its
  ``RunConfig`` and every node's ``-p name:=value`` arguments (``spawner/plan.py``);
* the table of docs/architecture.md (:func:`markdown_table`, checked by a test).

Adding a parameter is adding one entry.  A scenario key reaches a node by one channel: a
parameter with a spawner flag as ``-p`` (the flag), one without through the scenario file the
spawner writes (``--set key=value``), which the node loads.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Iterable, List, Mapping, Optional, Tuple

from .codes import LOOPBACK_ADDRESS, MAX_SEED, REAL_TIME_FACTOR_RANGE
from .control import GAIN_LAWS, PROTOCOLS
from .errors import ScenarioError
from .schema import MAX_AGENTS, MAX_CONTROL_PERIOD_S, MAX_DELAY_TICKS_LIMIT, MAX_HORIZON_S

#: How the clock advances sim time: in lockstep with the agents, or with the wall clock.
RUN_MODES = ('lockstep', 'realtime')
DEFAULT_RUN_MODE = 'lockstep'
#: The scenario of a run given none.
DEFAULT_SCENARIO = 'paper_manipulators_30'
#: The seed of a run given none (link schedule, initial states).
DEFAULT_SEED = 1
#: How far ahead of the clock the leader may publish, [ticks]; followers accept leader
#: samples up to this many ticks beyond the next one.
MAX_LEAD_TICKS = 1
#: Input delay, [control periods], a realtime run's gain cap is computed for (the nodes'
#: ``max_delay_ticks`` default in realtime mode): samples arrive up to a tick late there.
REALTIME_MAX_DELAY_TICKS = 1

#: The nodes of a run, as ``nodes`` of an entry names them.
CLOCK, LEADER, INJECTOR, MONITOR = 'clock', 'leader', 'fault_injector', 'monitor'
FOLLOWER, FOLLOWER_GROUP = 'follower', 'follower_group'
#: The project's plant node (``--plant nodes``): it loads the run's scenario as every node does.
PLANT = 'plant'
EVERY_NODE = (CLOCK, LEADER, INJECTOR, MONITOR, FOLLOWER, FOLLOWER_GROUP, PLANT)
FOLLOWERS = (FOLLOWER, FOLLOWER_GROUP)
#: A follower's ``plant``: integrated by itself, or another node's over ros2_control's topics.
PLANT_INTERNAL, PLANT_EXTERNAL = 'internal', 'external'
PLANT_CHOICES = (PLANT_INTERNAL, PLANT_EXTERNAL)
#: An external plant's topics, relative to the agent's namespace: what
#: ``joint_state_broadcaster`` and a ``JointGroupEffortController`` named
#: ``effort_controller`` use (ros/topics.py has them too, for the nodes).
JOINT_STATES, EFFORT_COMMANDS = 'joint_states', 'effort_controller/commands'
#: Age beyond which a state an external plant sent is counted late, [control periods].
DEFAULT_LATE_TICKS = 2
#: Wall time without a state after which an external plant is silent, [s].
DEFAULT_PLANT_TIMEOUT_S = 1.0
#: How the table shows an entry without a scenario key.
NODE_ONLY = 'node only'


@dataclass(frozen=True)
class RunParameter:
    """
    One node parameter of a run: what it is, who declares it, what sets it.

    ``default`` is the node's value when it is given none; for a parameter with a scenario
    ``key`` it is the value that keeps the scenario's (0, -1, empty), and the node's declared
    range includes it.  ``low`` .. ``high`` is the range of the values that mean something
    (``above``: ``low`` itself excluded), in ``unit``; the spawner's flag accepts these only.
    ``always``: the spawner gives it to every node even at its default (the run's identity:
    scenario, seed, mode).
    """

    name: str
    kind: type
    default: Any
    text: str
    nodes: Tuple[str, ...] = EVERY_NODE
    low: Optional[float] = None
    high: Optional[float] = None
    above: bool = False
    unit: str = ''
    choices: Tuple[str, ...] = ()
    key: Optional[str] = None
    flag: Optional[str] = None
    flag_text: str = ''
    always: bool = False
    writable: bool = False

    def declared_range(self) -> Optional[Tuple[float, float]]:
        """Return the range a node declares (the meaningful one and the keep value)."""
        if self.low is None:
            return None
        low = self.low if self.key is None else min(self.low, self.default)
        return low, self.high

    def legal(self) -> str:
        """Return the flag's legal values as the range error says them (``1..10000``)."""
        def num(x: float) -> str:
            return str(int(x)) if self.kind is int else f'{x:g}'
        unit = f' {self.unit}' if self.unit else ''
        if self.above:
            return f'above {num(self.low)} and at most {num(self.high)}{unit}'
        return f'{num(self.low)}..{num(self.high)}{unit}'

    def range_error(self, value: Any) -> Optional[str]:
        """Return ``--flag: V is out of range: give L`` for a value outside, else None."""
        if value is None or self.low is None:
            return None
        inside = (math.isfinite(value) and self.low <= value <= self.high
                  and not (self.above and value == self.low))
        if inside:
            return None
        shown = value if isinstance(value, int) else f'{value:g}'
        return f'{self.flag or self.name}: {shown} is out of range: give {self.legal()}'

    def render(self, value: Any) -> str:
        """Return ``value`` as ``-p name:=TEXT`` gives it (a float as a float: ``3.0``)."""
        if self.kind is float:
            return str(float(value))
        if self.kind is bool:
            return 'true' if value else 'false'
        return str(value)


#: Every parameter of every node of a run, in the order the spawner renders them.
RUN_PARAMETERS: Tuple[RunParameter, ...] = (
    RunParameter('scenario', str, DEFAULT_SCENARIO,
                 'packaged scenario name or path of a scenario YAML', flag='--scenario',
                 always=True),
    RunParameter('seed', int, DEFAULT_SEED, 'seed of the link process and initial states',
                 low=0, high=MAX_SEED, flag='--seed', always=True,
                 flag_text=f'seed of the link process and initial states (default '
                 f'{DEFAULT_SEED}; required with --nodes other than all)'),
    RunParameter('mode', str, DEFAULT_RUN_MODE,
                 f"how the clock advances: one of {', '.join(RUN_MODES)} (the same on every "
                 'node: the defaults of lead_ticks, max_lag_ticks and max_delay_ticks follow '
                 'it)', choices=RUN_MODES, flag='--mode', always=True),
    RunParameter('real_time_factor', float, 1.0, 'sim seconds per wall second in realtime mode',
                 nodes=(CLOCK, PLANT), low=REAL_TIME_FACTOR_RANGE[0],
                 high=REAL_TIME_FACTOR_RANGE[1],
                 flag='--real-time-factor',
                 flag_text='realtime mode: sim seconds per wall second (default 1; about 0.2 '
                 'suits 30 processes on 2 cores)'),
    RunParameter('horizon', float, 0.0, 'run length [s]; 0 keeps the scenario value', low=0.0,
                 high=MAX_HORIZON_S, above=True, unit='s', key='simulation.horizon',
                 flag='--horizon', flag_text="sim seconds to run (default: the scenario's)"),
    RunParameter('protocol', str, '', "the followers' protocol; empty keeps the scenario value",
                 choices=PROTOCOLS, key='control.protocol', flag='--protocol',
                 flag_text="the followers' protocol (default: the scenario's)"),
    RunParameter('max_delay_ticks', int, -1,
                 'oldest usable sample in control periods behind the current tick; the gain '
                 'cap is computed for this input delay; -1: the scenario value in lockstep, 1 '
                 'in realtime', low=0, high=MAX_DELAY_TICKS_LIMIT,
                 key='simulation.max_delay_ticks', flag='--max-delay-ticks'),
    RunParameter('agents', int, 0,
                 'number of agents of a generated-graph scenario; 0 keeps the scenario value',
                 low=1, high=MAX_AGENTS, key='agents', flag='--agents',
                 flag_text="number of followers (default: the scenario's)"),
    RunParameter('gain', str, '', 'the gain law; empty keeps the scenario value',
                 choices=GAIN_LAWS, key='control.gain'),
    RunParameter('control_period', float, 0.0, 'control period [s]; 0 keeps the scenario value',
                 low=0.0, high=MAX_CONTROL_PERIOD_S, above=True, unit='s',
                 key='simulation.control_period'),
    RunParameter('run_id', str, '',
                 "this run's identity, carried by every link state, clock tick and sample: "
                 'the same on every node (the spawner draws one); a message without it is '
                 'dropped and counted; empty: no run id, the check is off', flag='--run-id',
                 flag_text="the run's identity that every message carries (default: drawn at "
                 'random for a whole run; a split run: give every host the same one, or none '
                 'checks it)'),
    RunParameter('run_key_file', str, '',
                 "path of the run's key file (at least 32 random bytes, mode 0600, the same "
                 'file on every node): every control message then carries a MAC of it, and '
                 "one without a valid MAC is dropped and counted; only the key's fingerprint "
                 'is shown; empty: no key, the run id check alone', flag='--run-key',
                 flag_text="the run's key file (at least 32 random bytes, mode 0600): every "
                 'control message carries its MAC (default: a new OUT/run.key for a whole '
                 'run; a split run: give every host the same file, or none has one)'),
    # The clock's.
    RunParameter('tick_timeout', float, 3.0,
                 'lockstep: wall seconds to wait for a silent agent (the followers wait for '
                 'its samples as long, then their sample_timeout) [s]', nodes=(CLOCK,),
                 low=0.01, high=600.0, unit='s', writable=True),
    RunParameter('start_timeout', float, 300.0,
                 'wall seconds to wait for every node to appear before starting anyway [s]',
                 nodes=(CLOCK,), low=0.0, high=3600.0, unit='s'),
    RunParameter('settle_time', float, 1.0,
                 'wall seconds between discovery complete and t = 0 [s]', nodes=(CLOCK,),
                 low=0.0, high=60.0, unit='s'),
    # The leader's.
    RunParameter('lead_ticks', int, -1,
                 'publish this many ticks ahead of the clock (0 or 1): in lockstep the '
                 "reference's next sample is then waiting when the clock ticks, which saves "
                 'one message hop per tick; agents still use a sample only at its own tick; '
                 '-1: 1 in lockstep, 0 in realtime', nodes=(LEADER,), low=-1,
                 high=MAX_LEAD_TICKS),
    # The fault injector's.
    RunParameter('lookahead', float, 1.0, 'publish link changes this far ahead of the clock [s]',
                 nodes=(INJECTOR,), low=0.0, high=60.0, unit='s'),
    RunParameter('schedule_file', str, '',
                 'replay this links.json instead of drawing the link process',
                 nodes=(INJECTOR,)),
    RunParameter('run_dir', str, '', 'where links.json is saved', nodes=(INJECTOR,)),
    RunParameter('run_dir', str, '',
                 "the run's directory: with plant:=external the leader's plant counts go to "
                 'run_dir/agents/leader.json (empty: none)', nodes=(LEADER,)),
    # The monitor's.
    RunParameter('run_dir', str, 'runs/distributed', 'directory for trace.csv and summary.json',
                 nodes=(MONITOR,)),
    RunParameter('mode_label', str, 'distributed', 'value of "mode" in summary.json',
                 nodes=(MONITOR,)),
    RunParameter('record_bag', bool, True,
                 'record what the monitor hears and publishes into run_dir/bag (rosbag2, MCAP)',
                 nodes=(MONITOR,)),
    RunParameter('record_plants', bool, False,
                 "record every agent's external plant into the bag: /agent_XX/joint_states and "
                 '/agent_XX/effort_controller/commands (the spawner sets it with --plant nodes|'
                 'external)', nodes=(MONITOR,)),
    RunParameter('record_leader_plant', bool, False,
                 "record the leader's external plant into the bag: /leader/joint_states and "
                 '/leader/effort_controller/commands (the spawner sets it with --leader-plant '
                 'nodes|external)', nodes=(MONITOR,)),
    RunParameter('diagnostics_period', float, 1.0,
                 'wall seconds between statuses on /diagnostics (0: none)', nodes=(MONITOR,),
                 low=0.0, high=3600.0, unit='s'),
    RunParameter('live_port', int, 0,
                 'port of the live view (Foxglove WebSocket protocol); 0: no live view',
                 nodes=(MONITOR,), low=0, high=65535),
    RunParameter('live_address', str, LOOPBACK_ADDRESS,
                 'address the live view listens on (loopback unless a split run needs another)',
                 nodes=(MONITOR,)),
    # The followers'.
    RunParameter('agent_id', int, 1,
                 "this agent's id (1..N); it names the namespace /agent_XX when none is given",
                 nodes=(FOLLOWER,), low=1, high=MAX_AGENTS),
    RunParameter('first_agent', int, 1, 'first agent id hosted here', nodes=(FOLLOWER_GROUP,),
                 low=1, high=MAX_AGENTS),
    RunParameter('last_agent', int, 1, 'last agent id hosted here', nodes=(FOLLOWER_GROUP,),
                 low=1, high=MAX_AGENTS),
    RunParameter('sample_timeout', float, 1.0,
                 "wall time to wait for a tick's samples before going on without them [s]; "
                 'in lockstep counted from the moment the clock has moved past the tick',
                 nodes=FOLLOWERS, low=0.001, high=600.0, unit='s', writable=True),
    RunParameter('max_lag_ticks', int, -1,
                 'go on without waiting for samples once the clock is this many ticks ahead; 0 '
                 'waits (lockstep), 1 or more suits a realtime clock; -1: 0 in lockstep, 1 in '
                 'realtime', nodes=FOLLOWERS, low=-1, high=1000),
    RunParameter('run_dir', str, '',
                 "the run's directory: the hosted agents' statistics go to run_dir/agents/ "
                 '(empty: none)', nodes=FOLLOWERS),
    RunParameter('restarted', bool, False,
                 'this process restarts a follower process of the run (spawn '
                 '--restart-followers): its statistics in run_dir/agents/ replace those of the '
                 'process it restarts; otherwise statistics already there are refused at the '
                 'start', nodes=FOLLOWERS),
    RunParameter('profile_callbacks', bool, False,
                 "time each callback's thread CPU and write it to the statistics files "
                 '(scripts/bench/profile_followers.py)', nodes=FOLLOWERS),
    # A follower's plant (docs/distributed.md, external plants).
    RunParameter('plant', str, PLANT_INTERNAL,
                 f'{PLANT_INTERNAL}: the follower integrates its plant itself; '
                 f'{PLANT_EXTERNAL}: it drives a plant it does not own (a robot, a simulator, '
                 'the plant node) over state_topic (sensor_msgs/JointState) and command_topic '
                 '(std_msgs/Float64MultiArray); the spawner sets it with --plant nodes|external '
                 '(the leader: with --leader-plant, its reference from /leader/joint_states)',
                 nodes=FOLLOWERS + (LEADER,), choices=PLANT_CHOICES),
    RunParameter('state_topic', str, JOINT_STATES,
                 "an external plant's joint states, relative to the agent's namespace (the "
                 "leader's: /leader)", nodes=FOLLOWERS + (LEADER, PLANT)),
    RunParameter('command_topic', str, EFFORT_COMMANDS,
                 "an external plant's commands (u in B's column order), relative to the agent's "
                 "namespace (the leader's: /leader, each command empty)",
                 nodes=FOLLOWERS + (LEADER, PLANT)),
    RunParameter('state_late_ticks', int, DEFAULT_LATE_TICKS,
                 'realtime: an external state older than this many control periods when used is '
                 'counted late', nodes=FOLLOWERS + (LEADER,), low=0, high=100000),
    RunParameter('plant_timeout', float, DEFAULT_PLANT_TIMEOUT_S,
                 'wall seconds without a joint state after which an external plant is silent: '
                 'zero command (the safe hold; the leader: its newest state stands), one '
                 'warning, a degraded run [s]', nodes=FOLLOWERS + (LEADER,), low=0.001,
                 high=600.0, unit='s'),
    RunParameter('command_saturation', float, 0.0,
                 'largest |u_j| a command to an external plant carries, larger values are '
                 'clipped; 0: no limit', nodes=FOLLOWERS, low=0.0, high=1e12),
    # The plant node's.
    RunParameter('agent_id', int, 1,
                 'the agent whose plant this is (1..N; it names the namespace /agent_XX), or 0: '
                 "the leader's plant (/leader)", nodes=(PLANT,), low=0, high=MAX_AGENTS),
    RunParameter('first_agent', int, 0,
                 'first agent of several plants in this process (0: one plant, agent_id)',
                 nodes=(PLANT,), low=0, high=MAX_AGENTS),
    RunParameter('last_agent', int, 0, 'last agent of several plants in this process',
                 nodes=(PLANT,), low=0, high=MAX_AGENTS),
)


def node_parameters(node: str) -> List[RunParameter]:
    """Return the entries ``node`` (a name of :data:`EVERY_NODE`) declares, in table order."""
    if node not in EVERY_NODE:
        raise ValueError(f'{node!r} is not a node of a run ({", ".join(EVERY_NODE)})')
    return [p for p in RUN_PARAMETERS if node in p.nodes]


def run_wide() -> List[RunParameter]:
    """Return the entries every node declares (its scenario and the run's identity)."""
    return [p for p in RUN_PARAMETERS if p.nodes == EVERY_NODE]


def flagged() -> List[RunParameter]:
    """Return the entries the spawner has an option for, in table order."""
    return [p for p in RUN_PARAMETERS if p.flag is not None]


def entry(name: str) -> RunParameter:
    """Return the run-wide or flagged entry called ``name`` (KeyError if none)."""
    for p in RUN_PARAMETERS:
        if p.name == name and (p.nodes == EVERY_NODE or p.flag is not None):
            return p
    raise KeyError(name)


def check_run_mode(mode: str) -> str:
    """Return ``mode`` if it is one of :data:`RUN_MODES` (ScenarioError otherwise)."""
    if mode not in RUN_MODES:
        raise ScenarioError(f'mode: {mode!r} is not one of {RUN_MODES}')
    return mode


def leader_lead_ticks(mode: str) -> int:
    """Ticks the leader publishes ahead of the clock: 1 in lockstep (a hop less per tick)."""
    return 1 if check_run_mode(mode) == 'lockstep' else 0


def follower_max_lag_ticks(mode: str) -> int:
    """Clock lead, [ticks], beyond which followers stop waiting: 0 waits (lockstep)."""
    return 0 if check_run_mode(mode) == 'lockstep' else 1


def mode_max_delay_ticks(mode: str, given: int) -> Optional[int]:
    """
    Return a run's ``max_delay_ticks`` override: ``given`` when >= 0, else the mode's.

    Returns None where the scenario's own value stands (lockstep, nothing given).
    """
    if given >= 0:
        return given
    return REALTIME_MAX_DELAY_TICKS if check_run_mode(mode) == 'realtime' else None


def scenario_sets(params: Mapping[str, Any], mode: str) -> List[str]:
    """
    Return the scenario overrides (``key=value``) that a node's parameters make.

    Parameters
    ----------
    params : mapping
        Values of the entries with a scenario key (typed, or as the text of
        ``-p name:=value``); a missing one, or one at its default, keeps the scenario's.
    mode : str
        The run's mode: ``max_delay_ticks`` -1 means 1 in realtime.

    """
    sets = []
    for p in RUN_PARAMETERS:
        if p.key is None:
            continue
        value = p.kind(params[p.name]) if p.name in params else p.default
        if p.name == 'max_delay_ticks':
            value = mode_max_delay_ticks(mode, value)
            value = p.default if value is None else value
        if value != p.default:
            sets.append(f'{p.key}={value}')
    return sets


def _cell(text: Any) -> str:
    return str(text).replace('|', '\\|')


def markdown_table(entries: Iterable[RunParameter] = RUN_PARAMETERS) -> str:
    """Return the table as docs/architecture.md shows it (one row per entry)."""
    rows = ['| name | type | range | default | scenario key | spawner flag | nodes | '
            'description |', '|---|---|---|---|---|---|---|---|']
    for p in entries:
        if p.choices:
            legal = ', '.join(p.choices)
        elif p.low is not None:
            legal = p.legal()
        else:
            legal = ''
        default = repr(p.default) if p.kind is str else p.render(p.default)
        if p.key is not None:
            default = f"{default} (the scenario's)"
        nodes = 'all' if p.nodes == EVERY_NODE else ', '.join(p.nodes)
        rows.append('| ' + ' | '.join(_cell(c) for c in (
            f'`{p.name}`', p.kind.__name__, legal, default, p.key or NODE_ONLY,
            p.flag or '', nodes, p.text)) + ' |')
    return '\n'.join(rows) + '\n'


#: The lines around the table in docs/architecture.md (:func:`with_table` writes between).
TABLE_BEGIN = '<!-- run parameters: generated from mas_sync_ros/core/params.py -->'
TABLE_END = '<!-- end of run parameters -->'


def with_table(document: str) -> str:
    """Return ``document`` with the text between its table markers made :func:`markdown_table`."""
    head, begin, rest = document.partition(TABLE_BEGIN)
    _old, end, tail = rest.partition(TABLE_END)
    if not begin or not end:
        raise ValueError(f'the document has no {TABLE_BEGIN} ... {TABLE_END} lines')
    return f'{head}{TABLE_BEGIN}\n{markdown_table()}{TABLE_END}{tail}'
