"""
What one spawner starts: a frozen :class:`RunConfig`, and every node's command line from it.

The command line (:mod:`mas_sync_ros.spawner.cli`) and the tests make a RunConfig; the node argv
is rendered from it (:func:`node_commands`) and never read back: the spawner's own view of
the scenario (:func:`node_scenario`) comes from the same typed fields that the ``-p``
parameters are rendered from, through :func:`~mas_sync_ros.core.params.scenario_sets`, as
each node loads it.  Those fields are the entries of the run's parameter table
(:data:`~mas_sync_ros.core.params.RUN_PARAMETERS`) that have a spawner flag.

A run can be split over several hosts: each host's spawner starts only the part that
``nodes`` names (:func:`parse_nodes`: ``infra`` = clock, leader, fault injector, monitor;
``agents:A-B`` = followers A..B), all with the same scenario, seed, mode, horizon and domain
id, on the network that :class:`Network` names.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import secrets
from typing import Any, Dict, List, NamedTuple, Optional, Tuple

import yaml

from .build import executable
from ..core.params import flagged, LOOPBACK_ADDRESS, scenario_sets
from ..core.scenario import apply_overrides, load_scenario, Scenario, scenario_from_dict
from ..ros.dds import (DEFAULT_PEER_PARTICIPANTS, DISCOVERY_MODES, DISCOVERY_SERVER,
                       discovery_server_port, DISCOVERY_SIMPLE)

#: What ``--nodes infra`` starts, in start order: the nodes of a run that are not followers.
INFRA_NODES = ('clock', 'monitor', 'fault_injector', 'leader')
#: The process of the run's discovery server (``--discovery server``), started first.
DISCOVERY_SERVER_NODE = 'discovery_server'
#: The scenario with the run's ``--set`` overrides, in the run directory (the nodes read it).
SCENARIO_FILE = 'scenario.yaml'
#: The key file the spawner makes in a run directory (mode 0600).
RUN_KEY_FILE = 'run.key'
#: Random bytes of a run id the spawner draws (hex: twice as many characters).
RUN_ID_BYTES = 8
#: First character of a drawn run id: a letter, as :func:`~..core.configdigest.check_run_id` wants.
RUN_ID_PREFIX = 'r'
#: ``--discovery auto``: the discovery server for a run of at least
#: :data:`AUTO_SERVER_PROCESSES` processes on one host, simple discovery otherwise.
DISCOVERY_AUTO = 'auto'
#: The choices of ``--discovery``.
DISCOVERY_CHOICES = (DISCOVERY_AUTO,) + DISCOVERY_MODES
#: ``--discovery`` when not given.
DEFAULT_DISCOVERY = DISCOVERY_AUTO
#: Processes of a one-host run (the server not counted) from which ``auto`` takes the server.
#: Below it simple discovery is kept, though the server starts a run faster from a few dozen
#: processes (docs/performance.md): simple start-up is short there, and with simple
#: discovery any ROS tool and any participant of the domain (an intruder the run must
#: notice) see the run without a discovery-server profile.
AUTO_SERVER_PROCESSES = 50
#: The entries of the parameter table a RunConfig carries (``scenario`` is its own field).
SPAWNED = tuple(p for p in flagged() if p.name != 'scenario')


class NodeSelection(NamedTuple):
    """The part of a run one host starts: the infrastructure and/or ranges of followers."""

    infra: bool
    #: Inclusive ``(first, last)`` agent ids, sorted, disjoint; None: every agent.
    agents: Optional[Tuple[Tuple[int, int], ...]]

    @property
    def everything(self) -> bool:
        """Return whether this is the whole run (``--nodes all``)."""
        return self.infra and self.agents is None

    def agent_ids(self, n_agents: int) -> List[int]:
        """Return the follower ids selected, in order."""
        return [i for first, last in self.ranges(n_agents) for i in range(first, last + 1)]

    def ranges(self, n_agents: int) -> List[Tuple[int, int]]:
        """Return the agent ranges, with ``all`` resolved to ``1..n_agents``."""
        return [(1, n_agents)] if self.agents is None else list(self.agents)

    def describe(self, n_agents: int) -> List[str]:
        """Return the parts as ``--nodes`` names them (``clock``, ..., ``agents:A-B``)."""
        return list(INFRA_NODES if self.infra else []) + [
            f'agents:{a}' if a == b else f'agents:{a}-{b}' for a, b in self.ranges(n_agents)]


#: The whole run on one host.
ALL_NODES = NodeSelection(True, None)


def parse_nodes(text: str, n_agents: int) -> NodeSelection:
    """
    Parse ``--nodes``: ``all``, ``infra``, ``agents:A-B`` (or ``agents:A``), comma-joined.

    Raises ValueError with one line naming the wrong part: an unknown part, an agent outside
    ``1..n_agents``, an empty or overlapping range, nothing selected.
    """
    infra, ranges = False, []
    parts = [p.strip() for p in text.split(',')]
    if not text.strip() or '' in parts:
        raise ValueError(f'--nodes: {text!r}: give all, infra, agents:A-B or a comma-joined '
                         'list of them')
    for part in parts:
        if part == 'all':
            if len(parts) > 1:
                raise ValueError('--nodes: all cannot be combined with other parts')
            return ALL_NODES
        if part == 'infra':
            infra = True
            continue
        kind, _, span = part.partition(':')
        first, _, last = span.partition('-')
        try:
            if kind != 'agents':
                raise ValueError
            a, b = int(first), int(last or first)
        except ValueError:
            raise ValueError(f'--nodes: {part!r} is not infra or agents:A-B') from None
        if not 1 <= a <= b <= n_agents:
            raise ValueError(f'--nodes: {part!r}: the scenario has agents 1..{n_agents}; give '
                             'A <= B within them')
        ranges.append((a, b))
    ranges.sort()
    for (a0, b0), (a1, b1) in zip(ranges, ranges[1:]):
        if a1 <= b0:
            raise ValueError(f'--nodes: agents {a0}-{b0} and {a1}-{b1} overlap')
    return NodeSelection(infra, tuple(ranges))


class Network(NamedTuple):
    """The network this host's DDS may use (:func:`mas_sync_ros.ros.dds.profile_xml`)."""

    #: The one local IPv4 address whitelisted; None: 127.0.0.1 (loopback only).
    interface: Optional[str] = None
    #: Other hosts' addresses for unicast discovery; empty: multicast on ``interface``.
    peers: Tuple[str, ...] = ()
    #: ``maxInitialPeersRange``: participant ids probed at each peer.
    peer_participants: int = DEFAULT_PEER_PARTICIPANTS
    #: ``simple`` or ``server`` (:data:`mas_sync_ros.ros.dds.DISCOVERY_MODES`).
    discovery: str = DISCOVERY_SIMPLE

    def describe(self, domain_id: int = 0) -> str:
        """Return one line for the log: which interface, which discovery."""
        if self.discovery == DISCOVERY_SERVER:
            here = self.interface or LOOPBACK_ADDRESS
            servers = ','.join(dict.fromkeys([here, *self.peers]))
            return (f'interface {here} only, discovery server at '
                    f'{servers} port {discovery_server_port(domain_id)}')
        if self.interface is None and not self.peers:
            return f'loopback only ({LOOPBACK_ADDRESS})'
        where = f'interface {self.interface or LOOPBACK_ADDRESS} only'
        if not self.peers:
            return f'{where}, multicast discovery'
        return (f'{where}, unicast discovery to {",".join(self.peers)} (and itself), '
                f'{self.peer_participants} participants per host')


#: The default: every socket on 127.0.0.1.
LOOPBACK = Network()
#: ``--plant``: the followers' own plants (the default), plant nodes, or the user's.
PLANT_NODES = 'nodes'
PLANT_MODES = ('internal', PLANT_NODES, 'external')


class LiveAddress(NamedTuple):
    """The monitor's live view (``--live``): where it serves the run to Foxglove."""

    port: int
    #: A normalized IPv4 address of this host.
    address: str


#: The run parameters of a RunConfig, keyword-only fields made from the table: one per
#: :data:`SPAWNED` entry, typed as the entry; None (the default but for ``seed`` and
#: ``mode``) gives the nodes none, so they keep their default (the scenario's value).
RunParameters = dataclasses.make_dataclass(
    'RunParameters', [(p.name, Optional[p.kind], dataclasses.field(
        default=p.default if p.always else None)) for p in SPAWNED],
    frozen=True, kw_only=True)
RunParameters.__doc__ = 'The run parameters the spawner gives every node (core/params.py).'


@dataclasses.dataclass(frozen=True)
class RunConfig(RunParameters):
    """
    Everything one spawner starts, and how: the single source of every node's argv.

    Its run parameters (``seed``, ``mode``, ``horizon``, ``run_id`` ...) are the fields of
    :class:`RunParameters`, given by keyword.  ``parameters`` are further ``(name, value)``
    node parameters given to every node after the run's own (tests, profiling).
    """

    #: The colcon install prefix the node executables are started from.
    prefix: Path
    #: The scenario every node loads: a packaged name, or a file (OUT/scenario.yaml).
    scenario: str
    #: Followers of the whole run (the scenario's, overrides applied).
    n_agents: int
    #: The run directory.
    out: Path
    #: ROS_DOMAIN_ID of every process of the run.
    domain_id: int
    #: Wall seconds after which the spawner stops the run; None: at the horizon.
    duration: Optional[float] = None
    parameters: Tuple[Tuple[str, str], ...] = ()
    #: Followers hosted per process.
    per_process: int = 1
    restart_followers: bool = False
    nodes: NodeSelection = ALL_NODES
    network: Network = LOOPBACK
    live: Optional[LiveAddress] = None
    #: Where the plants are (:data:`PLANT_MODES`): in the followers, plant nodes the
    #: spawner starts, or the user's (external: none started).
    plant: str = 'internal'
    #: Where the leader's reference comes from (:data:`PLANT_MODES`, ``--leader-plant``): its
    #: own integration, a plant node in ``/leader`` the spawner starts, or the user's.
    leader_plant: str = 'internal'
    #: Whether a whole run given no ``run_key_file`` gets a key made for it in its run
    #: directory (:data:`RUN_KEY_FILE`); False (``--no-run-key``): no key.
    make_run_key: bool = True
    #: The scenario as the nodes load it, when the spawner has it already
    #: (:func:`node_scenario`); None: loaded when asked for.
    loaded: Optional[Scenario] = dataclasses.field(default=None, compare=False, repr=False)

    def given(self) -> Dict[str, Any]:
        """Return the run parameters given to the nodes, typed (name -> value), in order."""
        values = {p.name: getattr(self, p.name) for p in SPAWNED}
        return {k: v for k, v in values.items() if v is not None and v != ''}

    def scenario_parameters(self) -> Dict[str, Any]:
        """Return the given parameters that override scenario keys (name -> value)."""
        keyed = {p.name for p in SPAWNED if p.key is not None}
        return {k: v for k, v in self.given().items() if k in keyed}

    def common_parameters(self) -> List[Tuple[str, str]]:
        """Return ``(name, text)`` of the parameters every node of the run gets, in order."""
        # In table order, which is that of the command lines before RunConfig
        # (test/data/spawn_argv_reference.json); a node takes those it declares.
        rendered = {p.name: p for p in SPAWNED}
        return [('scenario', self.scenario)] + [
            (name, rendered[name].render(value)) for name, value in self.given().items()
        ] + list(self.parameters)


def _arguments(pairs: List[Tuple[str, Any]]) -> List[str]:
    """Return ``-p name:=value`` for each pair, in order."""
    return [arg for name, value in pairs for arg in ('-p', f'{name}:={value}')]


def resolve_discovery(choice: str, nodes: NodeSelection, n_agents: int, per_process: int,
                      peers: Tuple[str, ...] = ()) -> str:
    """
    Return the discovery of a run: ``choice``, or for ``auto`` the one that starts it faster.

    ``auto`` is the server for a whole run on one host (no ``--nodes`` part, no ``--peers``)
    of at least :data:`AUTO_SERVER_PROCESSES` processes (its four infrastructure processes
    and its follower processes), simple discovery otherwise: every host of a split run must
    choose the same, so it chooses explicitly.
    """
    if choice != DISCOVERY_AUTO:
        return choice
    processes = len(INFRA_NODES) + -(-n_agents // max(1, per_process))
    if nodes.everything and not peers and processes >= AUTO_SERVER_PROCESSES:
        return DISCOVERY_SERVER
    return DISCOVERY_SIMPLE


def node_commands(config: RunConfig) -> List[Tuple[str, List[str]]]:
    """
    ``(name, argv)`` of the nodes of a run, in start order: all, or those ``config.nodes`` selects.

    Followers are grouped ``per_process`` at a time within each selected range (a range
    ``2-3`` at 10 per process is one process of agents 2..3).  The monitor alone gets the
    live view's parameters.
    """
    # Every node gets the same run parameters: the mode-dependent defaults (the leader's lead,
    # the followers' lag and input delay) follow ``mode`` in each node (core/configdigest.py).
    common = _arguments(config.common_parameters())
    out, prefix = config.out, config.prefix

    def argv(node: str, *own: Tuple[str, Any], tail: Tuple[Tuple[str, Any], ...] = ()):
        return [str(executable(prefix, node)), '--ros-args', *_arguments(list(own)), *common,
                *_arguments(list(tail))]

    live = (() if config.live is None else
            (('live_port', config.live.port), ('live_address', config.live.address)))
    cmds = [] if not config.nodes.infra else [
        ('clock', argv('clock')),
        ('monitor', argv('monitor', ('run_dir', out),
                         ('mode_label', f'distributed-{config.mode}'),
                         *((('record_plants', 'true'),) if config.plant != PLANT_MODES[0]
                           else ()),
                         *((('record_leader_plant', 'true'),)
                           if config.leader_plant != PLANT_MODES[0] else ()), tail=live)),
        ('fault_injector', argv('fault_injector', ('run_dir', out))),
        ('leader', argv('leader', *((('plant', 'external'), ('run_dir', out))
                                    if config.leader_plant != PLANT_MODES[0] else ()))),
    ]
    if config.nodes.infra and config.leader_plant == PLANT_NODES:
        # agent_id 0: the leader's plant, in /leader (nodes/plant.py).
        cmds.append(('leader_plant', argv('plant', ('agent_id', 0))))
    # The followers drive plants they do not own: plant nodes (started first, here) or the
    # user's robots.
    plant = () if config.plant == PLANT_MODES[0] else (('plant', 'external'),)
    if config.per_process > 1:
        for low, high in config.nodes.ranges(config.n_agents):
            for first in range(low, high + 1, config.per_process):
                last = min(first + config.per_process - 1, high)
                if config.plant == PLANT_NODES:
                    plants = argv('plant', ('first_agent', first), ('last_agent', last))
                    name = f'plants_{first:03d}_{last:03d}'
                    cmds.append((name, plants[:2] + ['-r', f'__node:={name}'] + plants[2:]))
                cmds.append((f'agents_{first:03d}_{last:03d}', argv(
                    'follower_group', ('first_agent', first), ('last_agent', last),
                    ('run_dir', out), *plant)))
        return cmds
    for i in config.nodes.agent_ids(config.n_agents):
        name = f'agent_{i:02d}'
        if config.plant == PLANT_NODES:
            plants = argv('plant', ('agent_id', i))
            cmds.append((f'plant_{i:02d}', plants[:2] + ['-r', f'__ns:=/{name}'] + plants[2:]))
        follower = argv('follower', ('agent_id', i), ('run_dir', out), *plant)
        # The namespace is a remapping, not a parameter: it goes first, as ros2 run puts it.
        cmds.append((name, follower[:2] + ['-r', f'__ns:=/{name}'] + follower[2:]))
    return cmds


def derived_scenario(sc: Scenario, overrides: List[str]) -> Scenario:
    """Return ``sc`` with further ``key=value`` overrides, from its data (no file read)."""
    return scenario_from_dict(apply_overrides(sc.raw, overrides), source=sc.source)


def node_scenario(config: RunConfig, base: Optional[Scenario] = None) -> Scenario:
    """
    Return the scenario as the nodes of the run load it (their scenario parameters).

    ``config.loaded`` if the spawner has it; else made from ``base`` (the scenario
    ``config.scenario`` names, as the spawner read it), or loaded from ``config.scenario``.
    """
    if config.loaded is not None:
        return config.loaded
    sets = scenario_sets(config.scenario_parameters(), config.mode) + ['mode=sampled']
    return load_scenario(config.scenario, sets) if base is None else derived_scenario(
        base, sets)


def warm_design_cache(config: RunConfig) -> None:
    """
    Fill the gain design cache for the scenario exactly as the nodes will load it.

    Every follower then reads its design from the cache and none imports scipy (the
    children inherit the cache directory).  Raises ScenarioError or ValueError for a
    scenario whose design fails.
    """
    from ..core.design import CACHE_ENV, cache_dir, warm_cache
    os.environ.setdefault(CACHE_ENV, str(cache_dir()))
    warm_cache(node_scenario(config))


def new_run_id() -> str:
    """
    Draw a run id: ``r`` and :data:`RUN_ID_BYTES` random bytes as hex (the nodes' ``run_id``).

    The letter keeps the id a string when a node reads it from ``-p run_id:=...`` (hex digits
    alone, ``5715286841443482``, are an integer there: the clock refused its parameter).
    """
    return RUN_ID_PREFIX + secrets.token_hex(RUN_ID_BYTES)


def write_scenario(sc: Scenario, out: Path) -> Path:
    """
    Write the scenario ``sc`` (as loaded, overrides applied) to ``out/scenario.yaml``.

    The file keeps the scenario's name, so the run reports the same one; loaded again it
    gives the same scenario (``mas-sync simulate OUT/scenario.yaml`` reproduces the run).
    """
    data = {**sc.raw, 'name': sc.name}
    links = data.get('links')
    if isinstance(links, dict) and 'file' in links and not sc.source.startswith('packaged:'):
        # A link schedule named relative to the scenario file stays the same file.
        data['links'] = {**links, 'file': str((Path(sc.source).parent / str(links['file']))
                                              .resolve())}
    out.mkdir(parents=True, exist_ok=True)
    path = (out / SCENARIO_FILE).resolve()
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
