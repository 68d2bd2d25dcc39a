"""
Scenario files (YAML) -> frozen, validated configuration.

A scenario names a plant, the healthy graph, the link process, the control law and the
simulation settings.  Every error names the offending key.  See ``docs/scenarios.md`` for
the format; the packaged scenarios live in ``mas_sync_ros/scenarios/``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
import difflib
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .errors import ScenarioError
from .faults import FaultConfig
from .graph import arcs_from_pairs, clustered_arcs, has_spanning_tree, Topology
from .links import (CyclicLinks, ExponentialLinks, graphs_to_masks, LinkProcess, LinkSchedule,
                    ScriptedLinks, stream, STREAM_INITIAL_STATES)
from .params import RUN_PARAMETERS
from .plants import Plant
from .safe_input import load_yaml, MAX_SCENARIO_BYTES, read_text_limited, YamlLimitError
from .schema import (DEFAULT_CONTROL_PERIOD_S, DEFAULT_INITIAL_SPREAD,  # noqa: F401
                     DEFAULT_RECORD_PERIOD_S, DEFAULT_SUBSTEPS, KEYS, MAX_AGENTS,
                     MAX_DELAY_TICKS_LIMIT, MAX_HORIZON_S, MAX_NUMBER, MAX_SUBSTEPS, SHORT_KEYS,
                     validate)
from .userplants import plant_from_spec

#: ``--set`` short names -> dotted scenario keys: the node parameters' names for the keys
#: they override (core/params.py), the schema's shorthands for the others.
OVERRIDE_ALIASES = {**SHORT_KEYS, **{p.name: p.key for p in RUN_PARAMETERS
                                     if p.key is not None and p.key != p.name}}
#: How close a key must be to be suggested for a misspelt ``--set`` key (difflib's ratio).
SUGGEST_CUTOFF = 0.6


@dataclass(frozen=True)
class ControlConfig:
    """
    Control law settings.

    ``gain_cap``: ``'auto'`` (the zero-order-hold cap in sampled mode, none in continuous
    mode), ``'none'``, or a number.  ``max_hops``: longest path the reachability
    announcements accept (default ``N``, which never misses a reachable agent).
    """

    protocol: str = 'ntm'
    gain: str = 'adaptive'
    kappa: float = 5.0
    gamma0: float = 1.0
    k_star: float = 2.0
    gain_cap: Union[str, float] = 'auto'
    max_hops: Optional[int] = None


@dataclass(frozen=True)
class SimulationConfig:
    """
    Simulation settings (times in seconds).

    ``max_delay_ticks``: the oldest neighbour or leader sample, in control periods behind the
    current tick, that a follower may use (older ones count as absent); the zero-order-hold
    gain cap is computed for an input delay of this many periods.  0 (only current samples)
    is what a lockstep run sees; a realtime run, where samples arrive late, needs 1 or more.
    """

    mode: str = 'sampled'
    horizon: float = 30.0
    control_period: float = DEFAULT_CONTROL_PERIOD_S
    substeps: int = DEFAULT_SUBSTEPS
    record_period: float = DEFAULT_RECORD_PERIOD_S
    rtol: float = 1e-8
    atol: float = 1e-10
    max_delay_ticks: int = 0


@dataclass(frozen=True, eq=False)
class InitialConfig:
    """Initial states: the leader's, and the followers' as explicit rows or a random spread."""

    leader: np.ndarray
    spread: float = DEFAULT_INITIAL_SPREAD
    followers: Optional[np.ndarray] = None

    def follower_states(self, n_agents: int, seed: int) -> np.ndarray:
        """Followers' initial states, shape (N, n): explicit, or leader + spread U(-1, 1)."""
        if self.followers is not None:
            return np.array(self.followers, dtype=float)
        rng = stream(seed, STREAM_INITIAL_STATES)
        offsets = rng.uniform(-1.0, 1.0, size=(n_agents, self.leader.shape[0]))
        return self.leader[None, :] + self.spread * offsets


@dataclass(frozen=True, eq=False)
class Scenario:
    """A complete, validated scenario."""

    name: str
    description: str
    plant: Plant
    topology: Topology
    links: LinkProcess
    control: ControlConfig
    simulation: SimulationConfig
    initial: InitialConfig
    source: str = ''
    raw: Mapping[str, Any] = field(default_factory=dict)
    #: Output matrix C of a distributed-observer scenario (Sec. 5.2), None for followers.
    observer_c: Optional[np.ndarray] = None
    #: Message loss and delay at the receivers (core/faults.py); off by default.
    faults: FaultConfig = FaultConfig()

    @property
    def n_agents(self) -> int:
        """Return the number of followers."""
        return self.topology.n_agents

    def max_hops(self) -> int:
        """Longest path the announcements accept."""
        return self.control.max_hops or self.n_agents

    def link_schedule(self, seed: int, horizon: Optional[float] = None) -> LinkSchedule:
        """Return the link schedule of this scenario for ``seed`` up to ``horizon``."""
        return self.links.schedule(self.topology, seed,
                                   self.simulation.horizon if horizon is None else horizon)

    def with_links(self, schedule: LinkSchedule) -> 'Scenario':
        """Return a copy that replays a fixed schedule."""
        return replace(self, links=ScriptedLinks(schedule))


# --- loading --------------------------------------------------------------------------------

#: Where the packaged scenarios are (package data, in a pip and in a colcon install alike;
#: not ``importlib.resources``, which imports ``tempfile`` and ``random`` into every node:
#: ~0.9 MB resident).
PACKAGED_DIR = Path(__file__).resolve().parent.parent / 'scenarios'


def packaged_scenarios() -> List[str]:
    """Names of the scenarios shipped with the package."""
    folder = PACKAGED_DIR
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith('.yaml'))


def _read_source(name_or_path: str) -> Tuple[Dict[str, Any], str]:
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        text = read_text_limited(path, MAX_SCENARIO_BYTES, 'scenario')
        source = str(path)
    else:
        res = PACKAGED_DIR / f'{name_or_path}.yaml'
        if not res.is_file():
            raise ScenarioError(f'scenario: {name_or_path!r} is neither a file nor a packaged '
                                f'scenario ({", ".join(packaged_scenarios())})')
        text = res.read_text(encoding='utf-8')
        source = f'packaged:{name_or_path}'
    data = load_yaml(text, f'scenario: {source}')
    if not isinstance(data, dict):
        raise ScenarioError(f'scenario: {source} must hold a mapping at the top level')
    return data, source


def unknown_override(given: str, key: str) -> Optional[str]:
    """
    Return why ``--set GIVEN=...`` names no scenario key (one line, with the nearest), or None.

    ``key`` is ``given`` with its shorthand expanded.  A key is known when the schema has
    it, or lies inside one of its values (a matrix, a plant's parameters).  The nearest of
    the shorthands and the dotted keys is suggested (difflib's closest match).
    """
    paths = {k.path: k.kind for k in KEYS}
    parts = key.split('.')
    if key in paths or any(paths.get('.'.join(parts[:n])) not in (None, 'section')
                           for n in range(1, len(parts))):
        return None
    names = sorted(set(OVERRIDE_ALIASES) | set(paths))
    near = difflib.get_close_matches(given, names, n=1, cutoff=SUGGEST_CUTOFF)
    if near:
        return (f'--set {given}: no such scenario key; did you mean {near[0]}? (the keys: '
                'docs/scenarios.md)')
    return (f'--set {given}: no such scenario key; the shorthands are '
            f'{", ".join(sorted(OVERRIDE_ALIASES))}, or give a dotted key such as '
            'links.failure_rate (docs/scenarios.md)')


def apply_overrides(data: Dict[str, Any], overrides: Sequence[str]) -> Dict[str, Any]:
    """Apply ``key=value`` overrides (short names or dotted keys) to a raw scenario dict."""
    out = copy.deepcopy(data)
    for item in overrides:
        if '=' not in item:
            raise ScenarioError(f'--set {item!r}: expected key=value')
        key, value = item.split('=', 1)
        given = key.strip()
        key = OVERRIDE_ALIASES.get(given, given)
        unknown = unknown_override(given, key)
        if unknown:
            raise ScenarioError(unknown)
        try:
            parsed = load_yaml(value, f'--set {key}')
        except YamlLimitError:
            raise
        except ScenarioError:
            parsed = value  # not YAML: the text itself
        node = out
        parts = key.split('.')
        for part in parts[:-1]:
            if not isinstance(node.get(part, {}), dict):
                raise ScenarioError(f'--set {key}: {part} is not a mapping')
            node = node.setdefault(part, {})
        node[parts[-1]] = parsed
    return out


def load_scenario(name_or_path: str, overrides: Sequence[str] = ()) -> Scenario:
    """Load a packaged scenario by name, or a YAML file by path, and validate it."""
    data, source = _read_source(name_or_path)
    data = apply_overrides(data, overrides)
    return scenario_from_dict(data, source=source)


def _topology(data: Mapping[str, Any]) -> Topology:
    n = data['agents']
    if 'generate' in data:
        if 'arcs' in data or data['pins']:
            raise ScenarioError('generate: give either generate or pins/arcs, not both')
        return Topology(n, clustered_arcs(n, data['generate']['cluster_size']))
    pairs: List[Tuple[int, int]] = []
    for k, p in enumerate(data['pins']):
        if not 1 <= p <= n:
            raise ScenarioError(f'pins[{k}]: agent id {p!r} is outside 1..{n}')
        pairs.append((0, p))
    arcs = data.get('arcs')
    if arcs is None and data['links']['model'] == 'cyclic':  # the union of the graphs
        arcs = [a for a in dict.fromkeys(tuple(a) for g in data['links']['graphs'] for a in g)
                if a not in pairs]
    if arcs is None:
        raise ScenarioError('arcs: required (a list of [src, dst] pairs)')
    for k, a in enumerate(arcs):
        if not 0 <= a[0] <= n or not 1 <= a[1] <= n:
            raise ScenarioError(f'arcs[{k}]: {list(a)} has an agent id outside 1..{n} '
                                '(0, the leader, may only be a source)')
        pairs.append((int(a[0]), int(a[1])))
    topo = Topology(n, arcs_from_pairs(pairs))
    if not has_spanning_tree(topo):
        raise ScenarioError('arcs: the healthy (union) graph has no spanning tree rooted at the '
                            'leader, so some agent can never be reached (Assumption 1)')
    return topo


def _links(section: Mapping[str, Any], topo: Topology, source: str) -> LinkProcess:
    model = section['model']
    if model == 'exponential':
        return ExponentialLinks(**{k: v for k, v in section.items() if k != 'model'})
    if model == 'cyclic':
        masks = graphs_to_masks(topo, section['graphs'])
        if not any(mask.any() for mask in masks):
            raise ScenarioError('links.graphs: no graph has an arc, so no agent is ever reached')
        return CyclicLinks(graphs=masks, dwell=section['dwell'])
    if 'file' in section:
        path = Path(section['file'])
        if not path.is_absolute() and not source.startswith('packaged:'):
            path = Path(source).parent / path
        return ScriptedLinks(LinkSchedule.load(path, topo))
    if 'events' not in section:
        raise ScenarioError('links (scripted): give "file" or "events"')
    data = {'events': section['events'], 'known_until': section['known_until']}
    if 'initial_up' in section:
        data['arcs'] = topo.arcs.tolist()
        data['initial_up'] = section['initial_up']
    return ScriptedLinks(LinkSchedule.from_dict(data, topo))


def _simulation(section: Mapping[str, Any]) -> SimulationConfig:
    sim = SimulationConfig(**section)
    ratio = sim.record_period / sim.control_period
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError('simulation.record_period: must be a whole multiple of '
                            f'control_period ({sim.control_period} s)')
    if sim.control_period > sim.horizon:
        raise ScenarioError('simulation.control_period: longer than the horizon')
    if sim.record_period > sim.horizon:
        raise ScenarioError(f'simulation.record_period: {sim.record_period:g} s is longer than '
                            f'the horizon ({sim.horizon:g} s): the run would record only its '
                            'initial state')
    return sim


def _faults(section: Mapping[str, Any], sim: SimulationConfig) -> FaultConfig:
    if section['delay_ticks'] > sim.max_delay_ticks:
        raise ScenarioError(
            f'faults.delay_ticks: {section["delay_ticks"]} is more than '
            f'simulation.max_delay_ticks ({sim.max_delay_ticks}), so every delayed sample '
            f'would be too old to use; set max_delay_ticks to {section["delay_ticks"]} or more')
    return FaultConfig(**section)


def _initial(section: Mapping[str, Any], n_state: int, n_agents: int) -> InitialConfig:
    leader = np.array(section.get('leader', [0.0] * n_state), dtype=float)
    if leader.shape != (n_state,):
        raise ScenarioError(f'initial.leader: need {n_state} numbers, got {len(leader)}')
    followers = section.get('followers')
    if followers is not None:
        followers = np.array(followers, dtype=float)
        if followers.shape != (n_agents, n_state):
            raise ScenarioError(f'initial.followers: need {n_agents} rows of {n_state} numbers')
    return InitialConfig(leader=leader, followers=followers, spread=section['spread'])


def _observer(section: Mapping[str, Any], plant: Plant) -> np.ndarray:
    observer_c = np.array(section['C'], dtype=float)
    if observer_c.shape[1] != plant.n:
        raise ScenarioError(f'observer.C: needs {plant.n} columns, got {observer_c.shape}')
    from .gains import observability_matrix
    if np.linalg.matrix_rank(observability_matrix(plant.A, observer_c)) < plant.n:
        raise ScenarioError('observer.C: (C, A) is not observable; measure more of the state')
    return observer_c


def scenario_from_dict(data: Mapping[str, Any], source: str = '<dict>') -> Scenario:
    """Validate a raw scenario mapping (:func:`~.schema.validate`), build the :class:`Scenario`."""
    raw = dict(data) if isinstance(data, Mapping) else data
    data = validate(data)
    plant = plant_from_spec(data['plant'])
    topo = _topology(data)
    simulation = _simulation(data['simulation'])
    return Scenario(name=data.get('name') or Path(source).stem,
                    description=data['description'].strip(), plant=plant,
                    topology=topo, links=_links(data['links'], topo, source),
                    control=ControlConfig(**data['control']), simulation=simulation,
                    initial=_initial(data['initial'], plant.n, topo.n_agents), source=source,
                    raw=raw, faults=_faults(data['faults'], simulation),
                    observer_c=_observer(data['observer'], plant) if 'observer' in data
                    else None)
