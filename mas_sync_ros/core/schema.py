"""
The scenario schema: every key of a scenario file once, with its type, range and meaning.

:data:`KEYS` is one table; :func:`validate` checks a raw scenario mapping against it and
returns it with every default filled in, so the loader (:mod:`.scenario`) builds its frozen
configuration from checked values and keeps only the checks that relate keys to each other
(shapes against the plant's state dimension, agent ids against ``agents``, ...).  An error
is one line naming the key path and the rule, e.g. ``links.failure_rate: must be a finite
number > 0, got 'abc'``.  ``docs/scenarios.md``'s key table is :func:`markdown_table`
(a test checks it); the ``--set`` shorthand names are the entries' ``short``.

A table of our own rather than pydantic: every node process loads its scenario, and pydantic
with models of this size costs each process about 16 MB resident and 80 ms at start-up on
this machine (the whole loader today: 3 MB, 20 ms), against the 7 MB that issue 22 took out
of each of 100 processes.  The rules here are few (numbers, integers, choices, flags, lists
of them), and the table is also what the documentation is made of.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from .control import GAIN_LAWS, PROTOCOLS
from .errors import ScenarioError
from .plants import BUILTIN_PLANTS, MOTOR_DAMPING_CONVENTIONS, MOTOR_PARAMS

#: Largest magnitude of any number in a scenario: beyond it a YAML integer no longer fits a
#: float64 nor an int64 (the nodes' parameters), and no key has a use for it.
MAX_NUMBER = 1e15
#: Most followers a scenario may have (the simulator's benchmarks go to 1000).
MAX_AGENTS = 10_000
#: Longest horizon, [s] (the distributed run's ``horizon`` parameter has the same bound).
MAX_HORIZON_S = 1e6
#: Most RK4 substeps per control period: beyond, the step is far below what the plants need.
MAX_SUBSTEPS = 1000
#: Largest ``simulation.max_delay_ticks`` accepted: beyond a few ticks the delay-aware gain
#: cap is so low that coupling is pointless.
MAX_DELAY_TICKS_LIMIT = 20
#: Longest control period, [s] (the nodes' ``control_period`` parameter has the same bound).
MAX_CONTROL_PERIOD_S = 10.0
#: Default control period of sampled runs, [s].
DEFAULT_CONTROL_PERIOD_S = 0.01
#: Default fixed-step RK4 substeps per control period.
DEFAULT_SUBSTEPS = 2
#: Default period of the recorded trace, [s].
DEFAULT_RECORD_PERIOD_S = 0.05
#: Default spread of the followers' initial states around the leader's.
DEFAULT_INITIAL_SPREAD = 1.0
#: Tightest relative tolerance of the continuous mode's solver (scipy's floor is 100 eps).
MIN_RTOL = 1e-12
#: Range of the design constant k*: the Riccati-type design is ill-conditioned beyond.
K_STAR_RANGE = (1e-3, 1e6)

MODES = ('continuous', 'sampled')
LINK_MODELS = ('exponential', 'cyclic', 'scripted')
GENERATORS = ('clustered',)
#: A key without a default must be given.
REQUIRED = object()


def _get(data: Mapping[str, Any], path: str) -> Any:
    """Return the raw value at a dotted ``path`` (None where a level is not a mapping)."""
    node: Any = data
    for part in path.split('.'):
        if not isinstance(node, Mapping):
            return None
        node = node.get(part)
    return node


def _is(path: str, *values: str) -> Callable[[Mapping[str, Any]], bool]:
    return lambda data: _get(data, path) in values


def _user_plant(data: Mapping[str, Any]) -> bool:
    return 'A' in (_get(data, 'plant') or {})


def _builtin_plant(data: Mapping[str, Any]) -> bool:
    return not _user_plant(data)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + '...'


def _fail(path: str, rule: str, value: Any) -> ScenarioError:
    return ScenarioError(f'{path}: must be {rule}, got {_show(value)}')


def _real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Key:
    """
    One scenario key: its dotted path, its type and range, its default, what it means.

    ``kind``: ``number``, ``integer``, ``choice``, ``flag``, ``text``, ``cap`` (``auto``,
    ``none`` or a number > 0), ``section`` (a mapping of further keys), ``mapping`` (checked
    by the loader), ``numbers`` (a list of numbers), ``matrix`` (rows of numbers), ``ids``
    (agent ids), ``arcs`` (``[src, dst]`` pairs), ``graphs`` (lists of arcs), ``events``
    (``[t, src, dst, up]``), ``flags`` (true/false), ``labels`` (strings), ``f`` (the plant's
    nonlinearity).  ``low``/``high``: the range (``above``/``below``: the bound itself
    excluded; ``infinite``: ``.inf`` allowed).  ``when``: in which scenarios the key exists
    (``when_text`` says it in the table).  ``short``: its ``--set`` shorthand.
    """

    path: str
    kind: str
    text: str
    default: Any = None
    low: Optional[float] = None
    high: Optional[float] = None
    above: bool = False
    below: bool = False
    infinite: bool = False
    choices: Tuple[str, ...] = ()
    unit: str = ''
    short: Optional[str] = None
    when: Optional[Callable[[Mapping[str, Any]], bool]] = None
    when_text: str = ''

    @property
    def section(self) -> str:
        """Return the path of the mapping the key is in ('' for the top level)."""
        return self.path.rpartition('.')[0]

    @property
    def name(self) -> str:
        """Return the key's name in its section."""
        return self.path.rpartition('.')[2]

    def rule(self) -> str:
        """Return what a value must be, as the error messages and the table say it."""
        if self.kind in ('number', 'integer', 'cap'):
            what = {'number': 'a finite number', 'integer': 'an integer',
                    'cap': 'auto, none or a finite number'}[self.kind]
            if self.infinite:
                what = 'a number (or .inf)'
            bounds = []
            if self.low is not None:
                bounds.append(f'{">" if self.above else ">="} {self.low:g}')
            if self.high is not None:
                bounds.append(f'{"<" if self.below else "<="} {self.high:g}')
            return what + (' ' + ' and '.join(bounds) if bounds else '')
        if self.kind == 'choice':
            return 'one of ' + ', '.join(self.choices)
        return {'flag': 'true or false', 'text': 'a string', 'section': 'a mapping',
                'mapping': 'a mapping', 'numbers': 'a list of finite numbers',
                'matrix': 'a matrix (a list of rows of finite numbers)',
                'ids': 'a list of agent ids (integers)',
                'arcs': 'a list of [src, dst] agent ids',
                'graphs': 'a list of graphs, each a list of [src, dst] agent ids',
                'events': 'a list of [time, src, dst, up] (up true/false or 1/0)',
                'flags': 'a list of true/false', 'labels': 'a list of strings',
                'joints': 'a list of {name, position, velocity} mappings',
                'f': "a list of expressions in x[k], or 'module:function'"}[self.kind]

    def check(self, value: Any) -> Any:
        """Return ``value`` checked (numbers as float, integers as int); else ScenarioError."""
        kind = self.kind
        if kind in ('number', 'integer') or (kind == 'cap' and not isinstance(value, str)):
            return self._number(value)
        if kind == 'cap':
            if value not in ('auto', 'none'):
                raise _fail(self.path, self.rule(), value)
            return value
        if kind == 'choice':
            if not isinstance(value, str) or value not in self.choices:
                raise _fail(self.path, self.rule(), value)
            return value
        ok = _SHAPES[kind](value)
        if not ok:
            raise _fail(self.path, self.rule(), value)
        return value

    def _number(self, value: Any) -> Any:
        if not _real(value) or math.isnan(value) or (
                math.isinf(value) and not (self.infinite and value > 0)):
            raise _fail(self.path, self.rule(), value)
        if self.kind == 'integer' and (math.isinf(value) or int(value) != value):
            raise _fail(self.path, self.rule(), value)
        if math.isfinite(value) and abs(value) > MAX_NUMBER:
            raise ScenarioError(f'{self.path}: {value:.6g} is out of range (at most '
                                f'{MAX_NUMBER:g} in magnitude)')
        low, high = self.low, self.high
        if (low is not None and (value < low or (self.above and value == low))) or (
                high is not None and (value > high or (self.below and value == high))):
            raise _fail(self.path, self.rule(), value)
        return int(value) if self.kind == 'integer' else float(value)


def _is_id(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_AGENTS


def _is_arc(a: Any) -> bool:
    return isinstance(a, list) and len(a) == 2 and all(_is_id(v) for v in a)


def _is_flag(v: Any) -> bool:
    return isinstance(v, bool) or (isinstance(v, int) and v in (0, 1))


def _finite(v: Any) -> bool:
    return _real(v) and math.isfinite(v) and abs(v) <= MAX_NUMBER


def _is_list(check: Callable[[Any], bool]) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, list) and all(check(x) for x in v)


def _is_matrix(v: Any) -> bool:
    return (isinstance(v, list) and len(v) > 0 and all(isinstance(r, list) and r for r in v)
            and len({len(r) for r in v}) == 1 and all(_finite(x) for r in v for x in r))


def _is_f(v: Any) -> bool:
    if isinstance(v, str):
        return ':' in v
    return isinstance(v, list) and all(isinstance(x, str) or _finite(x) for x in v)


def _is_event(e: Any) -> bool:
    return (isinstance(e, list) and len(e) == 4 and _real(e[0]) and math.isfinite(e[0])
            and _is_arc(e[1:3]) and _is_flag(e[3]))


_SHAPES: Dict[str, Callable[[Any], bool]] = {
    'flag': lambda v: isinstance(v, bool),
    'text': lambda v: isinstance(v, str),
    'section': lambda v: isinstance(v, Mapping),
    'mapping': lambda v: isinstance(v, Mapping),
    'numbers': _is_list(_finite),
    'matrix': _is_matrix,
    'ids': _is_list(_is_id),
    'arcs': _is_list(_is_arc),
    'graphs': lambda v: (isinstance(v, list) and len(v) > 0
                         and all(_is_list(_is_arc)(g) for g in v)),
    'events': _is_list(_is_event),
    'flags': _is_list(_is_flag),
    'labels': _is_list(lambda x: isinstance(x, str)),
    'joints': _is_list(lambda x: isinstance(x, Mapping)),
    'f': _is_f,
}

_EXPONENTIAL = _is('links.model', 'exponential')
_CYCLIC = _is('links.model', 'cyclic')
_SCRIPTED = _is('links.model', 'scripted')
_MOTOR = _is('plant.name', 'motor')
_POSITIVE = {'low': 0.0, 'above': True}

#: Every key of a scenario, section by section (a section before its keys).
KEYS: Tuple[Key, ...] = (
    Key('name', 'text', 'name of the scenario (default: the file name)'),
    Key('description', 'text', 'free text', default=''),
    Key('plant', 'section', "the agents' model: a built-in name (manipulator, motor), "
        'or a mapping', default=REQUIRED),
    Key('plant.name', 'choice', 'built-in plant', choices=tuple(sorted(BUILTIN_PLANTS)),
        default=REQUIRED, when=_builtin_plant, when_text='a built-in plant'),
    Key('plant.params', 'section', 'parameters of the built-in plant (the manipulator has '
        'none)', default={}, when=_builtin_plant, when_text='a built-in plant'),
    Key('plant.params.damping', 'choice', "sign of the motor's damping A[1, 1]: -D/M as in "
        'its equation, or +D/M as printed (docs/claims.md)', choices=MOTOR_DAMPING_CONVENTIONS,
        default='equation', when=_MOTOR, when_text='motor'),
    *(Key(f'plant.params.{p}', 'number', f'motor parameter {p} (Sec. 6.2)', default=v,
          when=_MOTOR, when_text='motor', **(_POSITIVE if p in ('M', 'varrho') else {}))
      for p, v in MOTOR_PARAMS.items()),
    Key('plant.name', 'text', 'name of a user plant', default='user', when=_user_plant,
        when_text='a user plant'),
    Key('plant.A', 'matrix', 'system matrix, n x n (n at most 64)', default=REQUIRED,
        when=_user_plant, when_text='a user plant'),
    Key('plant.B', 'matrix', 'input matrix, n x m', default=REQUIRED, when=_user_plant,
        when_text='a user plant'),
    Key('plant.f', 'f', 'nonlinearity: one expression per state in x[0] .. x[n-1], or '
        "'module:function' (your code, imported and run with your rights)", default=REQUIRED,
        when=_user_plant, when_text='a user plant'),
    Key('plant.state_labels', 'labels', 'one label per state, its unit after an underscore, '
        'no /; default x1 .. xn', when=_user_plant, when_text='a user plant'),
    Key('plant.joints', 'joints', "which states are which joint's position and velocity "
        '(state labels), for a robot driven over ros2_control; default one joint per state, '
        'position only', when=_user_plant, when_text='a user plant'),
    Key('plant.lipschitz', 'number', 'a global Lipschitz constant of f (mas-sync design)',
        low=0.0, when=_user_plant, when_text='a user plant'),
    Key('plant.description', 'text', 'free text', default='user-defined plant',
        when=_user_plant, when_text='a user plant'),
    Key('agents', 'integer', 'number of followers 1..N (the leader is 0)', default=REQUIRED,
        low=1, high=MAX_AGENTS, short='agents'),
    Key('pins', 'ids', 'agents with a leader arc (0 -> pin)', default=[]),
    Key('arcs', 'arcs', '[src, dst]: dst hears src (default for cyclic links: the union of '
        'the graphs)'),
    Key('generate', 'section', 'instead of pins and arcs: a generated graph'),
    Key('generate.kind', 'choice', 'generator (core.graph.clustered_arcs)',
        choices=GENERATORS, default='clustered'),
    Key('generate.cluster_size', 'integer', 'agents per cluster', default=8, low=1,
        high=MAX_AGENTS),
    Key('links', 'section', 'the link process', default=REQUIRED),
    Key('links.model', 'choice', 'exponential (Assumption 1), cyclic (jointly connected) or '
        'scripted (replayed)', choices=LINK_MODELS, default=REQUIRED),
    Key('links.failure_rate', 'number', 'lambda: an up link fails after Exp(lambda)',
        default=REQUIRED, unit='1/s', short='failure_rate', when=_EXPONENTIAL,
        when_text='exponential', **_POSITIVE),
    Key('links.repair_rate', 'number', 'mu: a down link is repaired after Exp(mu)',
        default=REQUIRED, unit='1/s', short='repair_rate', when=_EXPONENTIAL,
        when_text='exponential', **_POSITIVE),
    Key('links.initially_broken', 'integer', 'arcs down at t = 0, drawn so that the graph '
        'then has no spanning tree', default=0, low=0, short='initially_broken',
        when=_EXPONENTIAL, when_text='exponential'),
    Key('links.require_no_spanning_tree', 'flag', 'whether the initially broken arcs must '
        'leave no spanning tree', default=True, when=_EXPONENTIAL, when_text='exponential'),
    Key('links.graphs', 'graphs', 'graphs held in turn, each a list of [src, dst] arcs',
        default=REQUIRED, when=_CYCLIC, when_text='cyclic'),
    Key('links.dwell', 'number', 'how long each graph is held', default=REQUIRED, unit='s',
        short='dwell', when=_CYCLIC, when_text='cyclic', **_POSITIVE),
    Key('links.file', 'text', 'a links.json (as a run writes it), relative to the scenario '
        'file', when=_SCRIPTED, when_text='scripted'),
    Key('links.events', 'events', 'inline events [t, src, dst, up]', when=_SCRIPTED,
        when_text='scripted'),
    Key('links.initial_up', 'flags', 'one flag per arc at t = 0, in the order pins, then arcs '
        '(default all up)', when=_SCRIPTED, when_text='scripted'),
    Key('links.known_until', 'number', 'events are complete up to this time', default=math.inf,
        low=0.0, infinite=True, unit='s', when=_SCRIPTED, when_text='scripted'),
    Key('control', 'section', 'the control law', default={}),
    Key('control.protocol', 'choice', 'ntm (the mapping), plain (beta = alpha) or hybrid (the '
        'mapping for reachable agents, plain among unreachable ones)', choices=PROTOCOLS,
        default='ntm'),
    Key('control.gain', 'choice', 'fixed (u1) or adaptive (u2-u3)', choices=GAIN_LAWS,
        default='adaptive'),
    Key('control.kappa', 'number', 'fixed coupling gain', default=5.0, short='kappa',
        **_POSITIVE),
    Key('control.gamma0', 'number', 'initial adaptive gain gamma_i(0)', default=1.0, low=0.0,
        short='gamma0'),
    Key('control.k_star', 'number', 'design constant k* (> 1 for Theorem 3)', default=2.0,
        low=K_STAR_RANGE[0], high=K_STAR_RANGE[1], short='k_star'),
    Key('control.gain_cap', 'cap', 'cap on gamma + omega per agent: auto (the zero-order-hold '
        'cap in sampled mode, none in continuous mode), none, or a number', default='auto',
        short='gain_cap', **_POSITIVE),
    Key('control.max_hops', 'integer', 'longest path the reachability announcements accept '
        '(default N, which never misses a reachable agent)', low=1, high=MAX_AGENTS,
        short='max_hops'),
    Key('simulation', 'section', 'simulation settings', default={}),
    Key('simulation.mode', 'choice', 'sampled (zero-order hold, as the nodes) or continuous',
        choices=MODES, default='sampled', short='mode'),
    Key('simulation.horizon', 'number', 'run length', default=30.0, high=MAX_HORIZON_S,
        unit='s', **_POSITIVE),
    Key('simulation.control_period', 'number', 'control period h (sampled mode)',
        default=DEFAULT_CONTROL_PERIOD_S, high=MAX_CONTROL_PERIOD_S, unit='s', **_POSITIVE),
    Key('simulation.substeps', 'integer', 'RK4 steps per control period',
        default=DEFAULT_SUBSTEPS, low=1, high=MAX_SUBSTEPS, short='substeps'),
    Key('simulation.record_period', 'number', 'period of the recorded trace, a multiple of '
        'control_period', default=DEFAULT_RECORD_PERIOD_S, unit='s', short='record_period',
        **_POSITIVE),
    Key('simulation.rtol', 'number', "relative tolerance of the continuous mode's solver",
        default=1e-8, low=MIN_RTOL, high=0.1),
    Key('simulation.atol', 'number', "absolute tolerance of the continuous mode's solver",
        default=1e-10, high=1.0, **_POSITIVE),
    Key('simulation.max_delay_ticks', 'integer', 'oldest sample a follower may use, in '
        'control periods behind the current tick (the gain cap allows for it)', default=0,
        low=0, high=MAX_DELAY_TICKS_LIMIT),
    Key('initial', 'section', 'initial states', default={}),
    Key('initial.leader', 'numbers', "the leader's state (default 0)"),
    Key('initial.spread', 'number', 'followers start at leader + spread U(-1, 1) (seeded)',
        default=DEFAULT_INITIAL_SPREAD, low=0.0),
    Key('initial.followers', 'matrix', 'or explicit rows, one per agent'),
    Key('observer', 'section', 'run as a distributed observer (Sec. 5.2)'),
    Key('observer.C', 'matrix', 'y0 = C x0, measured by the pinned agents; (C, A) observable',
        default=REQUIRED),
    Key('faults', 'section', 'message loss and delay at the receivers (sampled mode)',
        default={}),
    Key('faults.loss', 'number', 'each sample dropped on each arc with this probability',
        default=0.0, low=0.0, high=1.0, short='loss'),
    Key('faults.delay_ticks', 'integer', 'the others usable this many ticks late (at most '
        'simulation.max_delay_ticks)', default=0, low=0, high=MAX_DELAY_TICKS_LIMIT,
        short='delay_ticks'),
)

#: ``--set`` shorthand -> dotted key, of the keys that are no node parameter (the others'
#: shorthands are the node parameters' names, ``core/params.py``; :mod:`.scenario` joins both).
SHORT_KEYS: Dict[str, str] = {k.short: k.path for k in KEYS if k.short and k.short != k.path}


def _keys_of(section: str, data: Mapping[str, Any]) -> List[Key]:
    return [k for k in KEYS if k.section == section and (k.when is None or k.when(data))]


def validate(data: Any) -> Dict[str, Any]:
    """
    Check a raw scenario mapping against :data:`KEYS`; return it with its defaults.

    A built-in plant given by name becomes ``{name: NAME}``; an absent optional section is
    left out, a present one gets the defaults of its keys.

    Raises
    ------
    ScenarioError
        One line: the first unknown key, missing required key or value that breaks its rule.

    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f'scenario: must be a mapping, got {_show(data)}')
    data = dict(data)
    if isinstance(data.get('plant'), str):
        data['plant'] = {'name': data['plant']}
    return _section(data, '', data)


def validate_plant(spec: Any) -> Dict[str, Any]:
    """Check a scenario's ``plant`` entry alone (:func:`validate`); return it with defaults."""
    if isinstance(spec, str):
        spec = {'name': spec}
    if not isinstance(spec, Mapping):
        raise _fail('plant', 'a built-in plant name or a mapping', spec)
    return _section(spec, 'plant', {'plant': spec})


def _section(raw: Mapping[str, Any], section: str, root: Mapping[str, Any]) -> Dict[str, Any]:
    keys = _keys_of(section, root)
    out: Dict[str, Any] = {}
    for key in keys:
        if key.name not in raw or raw[key.name] is None and key.kind == 'section':
            if key.default is REQUIRED:
                raise ScenarioError(f'{key.path}: required')
            if key.default is not None:
                out[key.name] = (_section({}, key.path, root) if key.kind == 'section'
                                 else key.default)
            continue
        value = key.check(raw[key.name])
        out[key.name] = _section(value, key.path, root) if key.kind == 'section' else value
    allowed = {k.name for k in keys}
    unknown = [str(k) for k in raw if k not in allowed]
    if unknown:  # after the keys it has: a wrong links.model is named as such
        raise ScenarioError(f'{section or "scenario"}: unknown key(s) {sorted(unknown)}; '
                            f'allowed: {sorted(allowed)}')
    return out


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def markdown_table(shorts: Mapping[str, str], keys: Sequence[Key] = KEYS) -> str:
    """
    Return the key table of ``docs/scenarios.md``: key, value, default, when, meaning.

    ``shorts``: the ``--set`` shorthands (shorthand -> dotted key).
    """
    short_of = {path: short for short, path in shorts.items()}
    lines = ['| key | value | default | what |', '|---|---|---|---|']
    for key in keys:
        default = key.default
        if default is REQUIRED:
            shown = 'required'
        elif default is None or default == {} or default == []:
            shown = ''
        elif isinstance(default, float):
            shown = 'inf' if math.isinf(default) else f'{default:g}'
        else:
            shown = str(default).lower() if isinstance(default, bool) else str(default)
        unit = f' [{key.unit}]' if key.unit else ''
        where = f' ({key.when_text})' if key.when_text else ''
        short = f' `--set {short_of[key.path]}=`' if key.path in short_of else ''
        lines.append(f'| `{key.path}`{where}{short} | {_cell(key.rule())}{unit} | '
                     f'{_cell(shown)} | {_cell(key.text)} |')
    return '\n'.join(lines) + '\n'


#: The generated table sits between these lines of docs/scenarios.md.
TABLE_BEGIN = '<!-- keys: generated from mas_sync_ros/core/schema.py; do not edit -->'
TABLE_END = '<!-- end of keys -->'


def with_table(document: str, shorts: Mapping[str, str]) -> str:
    """Return ``document`` with the text between the table markers replaced by the table."""
    head, begin, rest = document.partition(TABLE_BEGIN)
    _old, end, tail = rest.partition(TABLE_END)
    if not begin or not end:
        raise ValueError(f'the document has no {TABLE_BEGIN!r} ... {TABLE_END!r} block')
    return head + begin + '\n\n' + markdown_table(shorts) + '\n' + end + tail
