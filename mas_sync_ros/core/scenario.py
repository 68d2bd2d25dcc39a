"""
Scenario files (YAML) -> frozen, validated configuration.

A scenario names a plant, the healthy graph, the link process, the control law and the
simulation settings.  Every error names the offending key.  See ``docs/scenarios.md`` for
the format; the packaged scenarios live in ``mas_sync_ros/scenarios/``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from importlib import resources
import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from .control import GAIN_LAWS, PROTOCOLS
from .errors import ScenarioError
from .faults import FaultConfig
from .graph import arcs_from_pairs, clustered_arcs, has_spanning_tree, Topology
from .links import (CyclicLinks, ExponentialLinks, graphs_to_masks, LinkProcess, LinkSchedule,
                    ScriptedLinks, stream, STREAM_INITIAL_STATES)
from .plants import Plant, plant_from_spec
from .safe_input import load_yaml, MAX_SCENARIO_BYTES, read_text_limited, YamlLimitError

MODES = ('continuous', 'sampled')
#: Default control period of sampled runs, [s].
DEFAULT_CONTROL_PERIOD_S = 0.01
#: Default fixed-step RK4 substeps per control period.
DEFAULT_SUBSTEPS = 2
#: Most RK4 substeps per control period: beyond, the step is far below what the plants need.
MAX_SUBSTEPS = 1000
#: Longest horizon, [s] (the distributed run's ``horizon`` parameter has the same bound).
MAX_HORIZON_S = 1e6
#: Default period of the recorded trace, [s].
DEFAULT_RECORD_PERIOD_S = 0.05
#: Largest ``simulation.max_delay_ticks`` accepted: beyond a few ticks the delay-aware gain
#: cap is so low that coupling is pointless.
MAX_DELAY_TICKS_LIMIT = 20
#: Most followers a scenario may have (the simulator's benchmarks go to 1000).
MAX_AGENTS = 10_000
#: Largest magnitude of any number in a scenario: beyond it a YAML integer no longer fits a
#: float64 nor an int64 (the nodes' parameters), and no key has a use for it.
MAX_NUMBER = 1e15
#: Default spread of the followers' initial states around the leader's.
DEFAULT_INITIAL_SPREAD = 1.0

#: ``--set`` short names -> dotted scenario keys.
OVERRIDE_ALIASES = {
    'mode': 'simulation.mode', 'horizon': 'simulation.horizon',
    'control_period': 'simulation.control_period', 'substeps': 'simulation.substeps',
    'record_period': 'simulation.record_period',
    'max_delay_ticks': 'simulation.max_delay_ticks',
    'protocol': 'control.protocol', 'gain': 'control.gain', 'kappa': 'control.kappa',
    'gamma0': 'control.gamma0', 'k_star': 'control.k_star', 'gain_cap': 'control.gain_cap',
    'max_hops': 'control.max_hops',
    'failure_rate': 'links.failure_rate', 'repair_rate': 'links.repair_rate',
    'initially_broken': 'links.initially_broken', 'dwell': 'links.dwell',
    'loss': 'faults.loss', 'delay_ticks': 'faults.delay_ticks',
}

TOP_KEYS = {'name', 'description', 'plant', 'agents', 'pins', 'arcs', 'generate', 'links',
            'control', 'simulation', 'initial', 'observer', 'faults'}
FAULT_KEYS = {'loss', 'delay_ticks'}
OBSERVER_KEYS = {'C'}
GENERATE_KEYS = {'kind', 'cluster_size'}
GENERATORS = ('clustered',)
CONTROL_KEYS = {'protocol', 'gain', 'kappa', 'gamma0', 'k_star', 'gain_cap', 'max_hops'}
SIMULATION_KEYS = {'mode', 'horizon', 'control_period', 'substeps', 'record_period',
                   'rtol', 'atol', 'max_delay_ticks'}
INITIAL_KEYS = {'leader', 'spread', 'followers'}
LINK_KEYS = {
    'exponential': {'model', 'failure_rate', 'repair_rate', 'initially_broken',
                    'require_no_spanning_tree'},
    'cyclic': {'model', 'graphs', 'dwell'},
    'scripted': {'model', 'file', 'events', 'initial_up', 'known_until'},
}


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

def packaged_scenarios() -> List[str]:
    """Names of the scenarios shipped with the package."""
    folder = resources.files('mas_sync_ros') / 'scenarios'
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith('.yaml'))


def _read_source(name_or_path: str) -> Tuple[Dict[str, Any], str]:
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        text = read_text_limited(path, MAX_SCENARIO_BYTES, 'scenario')
        source = str(path)
    else:
        res = resources.files('mas_sync_ros') / 'scenarios' / f'{name_or_path}.yaml'
        if not res.is_file():
            raise ScenarioError(f'scenario: {name_or_path!r} is neither a file nor a packaged '
                                f'scenario ({", ".join(packaged_scenarios())})')
        text = res.read_text(encoding='utf-8')
        source = f'packaged:{name_or_path}'
    data = load_yaml(text, f'scenario: {source}')
    if not isinstance(data, dict):
        raise ScenarioError(f'scenario: {source} must hold a mapping at the top level')
    return data, source


def apply_overrides(data: Dict[str, Any], overrides: Sequence[str]) -> Dict[str, Any]:
    """Apply ``key=value`` overrides (short names or dotted keys) to a raw scenario dict."""
    out = copy.deepcopy(data)
    for item in overrides:
        if '=' not in item:
            raise ScenarioError(f'--set {item!r}: expected key=value')
        key, value = item.split('=', 1)
        key = OVERRIDE_ALIASES.get(key.strip(), key.strip())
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


def _check_keys(section: Mapping[str, Any], allowed: set, where: str) -> None:
    unknown = set(section) - allowed
    if unknown:
        raise ScenarioError(f'{where}: unknown key(s) {sorted(unknown)}; '
                            f'allowed: {sorted(allowed)}')


def _number(section: Mapping[str, Any], key: str, where: str, default: Any = None,
            positive: bool = False, nonnegative: bool = False, integer: bool = False) -> Any:
    value = section.get(key, default)
    label = f'{where}.{key}'
    if value is None:
        raise ScenarioError(f'{label}: required')
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f'{label}: must be a number, got {value!r}')
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f'{label}: must be finite')
    if integer and int(value) != value:
        raise ScenarioError(f'{label}: must be an integer, got {value!r}')
    if abs(value) > MAX_NUMBER:
        raise ScenarioError(f'{label}: {value:.6g} is out of range (at most {MAX_NUMBER:g} '
                            'in magnitude)')
    if positive and not value > 0:
        raise ScenarioError(f'{label}: must be > 0, got {value}')
    if nonnegative and value < 0:
        raise ScenarioError(f'{label}: must be >= 0, got {value}')
    return int(value) if integer else float(value)


def _choice(section: Mapping[str, Any], key: str, options: Sequence[str], default: str,
            where: str) -> str:
    value = section.get(key, default)
    if value not in options:
        raise ScenarioError(f'{where}.{key}: {value!r} is not one of {list(options)}')
    return str(value)


def _section(data: Mapping[str, Any], key: str) -> Dict[str, Any]:
    value = data.get(key) or {}
    if not isinstance(value, dict):
        raise ScenarioError(f'{key}: must be a mapping')
    return value


def _is_arc(a: Any) -> bool:
    """Whether ``a`` is ``[src, dst]`` with two integer ids."""
    return isinstance(a, (list, tuple)) and len(a) == 2 and all(
        isinstance(v, int) and not isinstance(v, bool) for v in a)


def _topology(data: Mapping[str, Any], links: Mapping[str, Any]) -> Topology:
    n = _number(data, 'agents', 'scenario', integer=True, positive=True)
    if n > MAX_AGENTS:
        raise ScenarioError(f'agents: at most {MAX_AGENTS}, got {n}')
    if 'generate' in data:
        gen = data['generate']
        if not isinstance(gen, dict):
            raise ScenarioError('generate: must be a mapping')
        _check_keys(gen, GENERATE_KEYS, 'generate')
        if 'arcs' in data or 'pins' in data:
            raise ScenarioError('generate: give either generate or pins/arcs, not both')
        _choice(gen, 'kind', GENERATORS, 'clustered', 'generate')
        size = _number(gen, 'cluster_size', 'generate', default=8, integer=True, positive=True)
        return Topology(n, clustered_arcs(n, size))
    pairs: List[Tuple[int, int]] = []
    pins = data.get('pins') or []
    if not isinstance(pins, list):
        raise ScenarioError('pins: must be a list of agent ids')
    for k, p in enumerate(pins):
        if isinstance(p, bool) or not isinstance(p, int) or not 1 <= p <= n:
            raise ScenarioError(f'pins[{k}]: agent id {p!r} is outside 1..{n}')
        pairs.append((0, p))
    arcs = data.get('arcs')
    if arcs is None and links.get('model') == 'cyclic':
        seen: Dict[Tuple[int, int], None] = {}
        graphs = links.get('graphs') or []
        for g, graph in enumerate(graphs if isinstance(graphs, list) else []):
            for k, a in enumerate(graph if isinstance(graph, list) else [None]):
                if not _is_arc(a):
                    raise ScenarioError(f'links.graphs[{g}][{k}]: must be [src, dst] with '
                                        f'integer ids, got {a!r}')
                seen.setdefault((a[0], a[1]), None)
        arcs = [a for a in seen if a not in pairs]
    if not isinstance(arcs, list):
        raise ScenarioError('arcs: must be a list of [src, dst] pairs')
    for k, a in enumerate(arcs):
        if not _is_arc(a):
            raise ScenarioError(f'arcs[{k}]: must be [src, dst] with integer ids, got {a!r}')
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
    model = section.get('model')
    if model not in LINK_KEYS:
        raise ScenarioError(f'links.model: {model!r} is not one of {sorted(LINK_KEYS)}')
    _check_keys(section, LINK_KEYS[model], f'links ({model})')
    if model == 'exponential':
        return ExponentialLinks(
            failure_rate=_number(section, 'failure_rate', 'links', positive=True),
            repair_rate=_number(section, 'repair_rate', 'links', positive=True),
            initially_broken=_number(section, 'initially_broken', 'links', default=0,
                                     integer=True, nonnegative=True),
            require_no_spanning_tree=bool(section.get('require_no_spanning_tree', True)))
    if model == 'cyclic':
        graphs = section.get('graphs')
        if not isinstance(graphs, list) or not graphs:
            raise ScenarioError('links.graphs: need a non-empty list of graphs (lists of arcs)')
        masks = graphs_to_masks(topo, graphs)
        return CyclicLinks(graphs=masks, dwell=_number(section, 'dwell', 'links', positive=True))
    if 'file' in section:
        path = Path(str(section['file']))
        if not path.is_absolute() and not source.startswith('packaged:'):
            path = Path(source).parent / path
        return ScriptedLinks(LinkSchedule.load(path, topo))
    if 'events' not in section:
        raise ScenarioError('links (scripted): give "file" or "events"')
    data = {'events': section['events'], 'known_until': section.get('known_until', np.inf)}
    if 'initial_up' in section:
        data['arcs'] = topo.arcs.tolist()
        data['initial_up'] = section['initial_up']
    return ScriptedLinks(LinkSchedule.from_dict(data, topo))


def _control(section: Mapping[str, Any], n_agents: int) -> ControlConfig:
    _check_keys(section, CONTROL_KEYS, 'control')
    cap = section.get('gain_cap', 'auto')
    if isinstance(cap, str):
        if cap not in ('auto', 'none'):
            raise ScenarioError(f'control.gain_cap: {cap!r} is not auto, none or a number')
    else:
        cap = _number(section, 'gain_cap', 'control', positive=True)
    max_hops = section.get('max_hops')
    if max_hops is not None:
        max_hops = _number(section, 'max_hops', 'control', integer=True, positive=True)
    return ControlConfig(
        protocol=_choice(section, 'protocol', PROTOCOLS, 'ntm', 'control'),
        gain=_choice(section, 'gain', GAIN_LAWS, 'adaptive', 'control'),
        kappa=_number(section, 'kappa', 'control', default=5.0, positive=True),
        gamma0=_number(section, 'gamma0', 'control', default=1.0, nonnegative=True),
        k_star=_number(section, 'k_star', 'control', default=2.0, positive=True),
        gain_cap=cap, max_hops=max_hops)


def _simulation(section: Mapping[str, Any]) -> SimulationConfig:
    _check_keys(section, SIMULATION_KEYS, 'simulation')
    sim = SimulationConfig(
        mode=_choice(section, 'mode', MODES, 'sampled', 'simulation'),
        horizon=_number(section, 'horizon', 'simulation', default=30.0, positive=True),
        control_period=_number(section, 'control_period', 'simulation',
                               default=DEFAULT_CONTROL_PERIOD_S, positive=True),
        substeps=_number(section, 'substeps', 'simulation', default=DEFAULT_SUBSTEPS,
                         integer=True, positive=True),
        record_period=_number(section, 'record_period', 'simulation',
                              default=DEFAULT_RECORD_PERIOD_S, positive=True),
        rtol=_number(section, 'rtol', 'simulation', default=1e-8, positive=True),
        atol=_number(section, 'atol', 'simulation', default=1e-10, positive=True),
        max_delay_ticks=_number(section, 'max_delay_ticks', 'simulation', default=0,
                                integer=True, nonnegative=True))
    if sim.horizon > MAX_HORIZON_S:
        raise ScenarioError(f'simulation.horizon: must be <= {MAX_HORIZON_S:g} s, '
                            f'got {sim.horizon:g}')
    if sim.substeps > MAX_SUBSTEPS:
        raise ScenarioError(f'simulation.substeps: must be <= {MAX_SUBSTEPS}, '
                            f'got {sim.substeps}')
    if sim.max_delay_ticks > MAX_DELAY_TICKS_LIMIT:
        raise ScenarioError(f'simulation.max_delay_ticks: must be <= {MAX_DELAY_TICKS_LIMIT}, '
                            f'got {sim.max_delay_ticks}')
    ratio = sim.record_period / sim.control_period
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError('simulation.record_period: must be a whole multiple of '
                            f'control_period ({sim.control_period} s)')
    if sim.control_period > sim.horizon:
        raise ScenarioError('simulation.control_period: longer than the horizon')
    return sim


def _faults(section: Mapping[str, Any], sim: SimulationConfig) -> FaultConfig:
    _check_keys(section, FAULT_KEYS, 'faults')
    loss = _number(section, 'loss', 'faults', default=0.0, nonnegative=True)
    if loss > 1.0:
        raise ScenarioError(f'faults.loss: a probability, must be <= 1, got {loss}')
    delay = _number(section, 'delay_ticks', 'faults', default=0, integer=True,
                    nonnegative=True)
    if delay > sim.max_delay_ticks:
        raise ScenarioError(
            f'faults.delay_ticks: {delay} is more than simulation.max_delay_ticks '
            f'({sim.max_delay_ticks}), so every delayed sample would be too old to use; '
            f'set max_delay_ticks to {delay} or more')
    return FaultConfig(loss=loss, delay_ticks=delay)


def _initial(section: Mapping[str, Any], n_state: int, n_agents: int) -> InitialConfig:
    _check_keys(section, INITIAL_KEYS, 'initial')
    leader = np.array(section.get('leader', [0.0] * n_state), dtype=float)
    if leader.shape != (n_state,) or not np.all(np.isfinite(leader)):
        raise ScenarioError(f'initial.leader: need {n_state} finite numbers')
    followers = section.get('followers')
    if followers is not None:
        followers = np.array(followers, dtype=float)
        if followers.shape != (n_agents, n_state) or not np.all(np.isfinite(followers)):
            raise ScenarioError(
                f'initial.followers: need {n_agents} rows of {n_state} finite numbers')
    return InitialConfig(
        leader=leader, followers=followers,
        spread=_number(section, 'spread', 'initial', default=DEFAULT_INITIAL_SPREAD,
                       nonnegative=True))


def scenario_from_dict(data: Mapping[str, Any], source: str = '<dict>') -> Scenario:
    """Validate a raw scenario mapping and build the frozen :class:`Scenario`."""
    _check_keys(data, TOP_KEYS, 'scenario')
    if 'plant' not in data:
        raise ScenarioError('plant: required')
    plant = plant_from_spec(data['plant'])
    links_raw = _section(data, 'links')
    if not links_raw:
        raise ScenarioError('links: required')
    topo = _topology(data, links_raw)
    links = _links(links_raw, topo, source)
    control = _control(_section(data, 'control'), topo.n_agents)
    simulation = _simulation(_section(data, 'simulation'))
    initial = _initial(_section(data, 'initial'), plant.n, topo.n_agents)
    observer_c = None
    if 'observer' in data:
        obs = _section(data, 'observer')
        _check_keys(obs, OBSERVER_KEYS, 'observer')
        try:
            observer_c = np.atleast_2d(np.array(obs.get('C'), dtype=float))
        except (TypeError, ValueError):
            raise ScenarioError('observer.C: must be a numeric matrix') from None
        if observer_c.ndim != 2 or observer_c.shape[1] != plant.n:
            raise ScenarioError(f'observer.C: needs {plant.n} columns, got {observer_c.shape}')
        from .gains import observability_matrix
        if np.linalg.matrix_rank(observability_matrix(plant.A, observer_c)) < plant.n:
            raise ScenarioError('observer.C: (C, A) is not observable; measure more of the state')
    return Scenario(name=str(data.get('name') or Path(source).stem),
                    description=str(data.get('description', '')).strip(), plant=plant,
                    topology=topo, links=links, control=control, simulation=simulation,
                    initial=initial, source=source, raw=dict(data), observer_c=observer_c,
                    faults=_faults(_section(data, 'faults'), simulation))
