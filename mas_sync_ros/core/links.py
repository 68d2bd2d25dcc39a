"""
Link up/down processes and the schedules they produce.

A :class:`LinkSchedule` is a value: the topology's arcs, which are up at ``t = 0``, and the
time-ordered up/down events up to ``known_until``.  It can be saved, loaded and replayed;
the simulator, the fault-injector node and the followers all read link states from one.

Processes (:class:`ExponentialLinks`, :class:`CyclicLinks`) generate schedules for any
horizon.  They are *prefix-stable*: the schedule to ``T`` is the start of the schedule to
any ``T' > T``, because every arc draws from its own random stream
(``SeedSequence(seed, spawn_key=(stream, arc))``) in time order.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from .errors import ScenarioError
from .graph import has_spanning_tree, Topology
from .reachability import TIME_TOLERANCE_S
from .safe_input import load_yaml, MAX_LINKS_FILE_BYTES, read_text_limited

#: Random-stream identifiers under a scenario seed (never change them: they fix results).
STREAM_INITIAL_BREAKS = 1
STREAM_ARC_TIMES = 2
STREAM_INITIAL_STATES = 3
#: How many random draws of the initially broken set are tried before giving up.
MAX_INITIAL_BREAK_DRAWS = 10000


def stream(seed: int, *key: int) -> np.random.Generator:
    """Independent generator for ``(seed, key...)``."""
    return np.random.default_rng(np.random.SeedSequence(entropy=int(seed), spawn_key=key))


def _is_number(v: Any) -> bool:
    """Whether ``v`` is a real number (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_pair(a: Any) -> bool:
    """Whether ``a`` is ``[src, dst]`` with two integer agent ids (not bools)."""
    return isinstance(a, (list, tuple)) and len(a) == 2 and all(
        isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**31 for v in a)


def _is_flag(v: Any) -> bool:
    """Whether ``v`` is a link state: true/false or 1/0 (a string such as "no" is not)."""
    return isinstance(v, bool) or (isinstance(v, int) and v in (0, 1))


@dataclass(frozen=True, eq=False)
class LinkSchedule:
    """
    Link states over time.

    Parameters
    ----------
    arcs : ndarray of int, shape (E, 2)
        ``(src, dst)`` of each arc, in the topology's order.
    initial_up : ndarray of bool, shape (E,)
    times : ndarray of float, shape (K,)
        Event times, non-decreasing, [s].
    arc : ndarray of int, shape (K,)
        Arc index of each event.
    up : ndarray of bool, shape (K,)
        New state of that arc.
    known_until : float
        Events are complete up to this time, [s]; later states are not known.

    """

    arcs: np.ndarray
    initial_up: np.ndarray
    times: np.ndarray
    arc: np.ndarray
    up: np.ndarray
    known_until: float

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float)
        if np.any(np.diff(times) < 0):
            raise ScenarioError('links.events: times must be non-decreasing')
        if times.size and times[0] < 0:
            raise ScenarioError('links.events: times must be >= 0')
        arc = np.asarray(self.arc, dtype=np.int64)
        n_arcs = np.asarray(self.arcs).reshape(-1, 2).shape[0]
        if arc.size and (arc.min() < 0 or arc.max() >= n_arcs):
            raise ScenarioError('links.events: an event names an arc outside the topology')
        object.__setattr__(self, 'arcs', np.asarray(self.arcs, dtype=np.int64).reshape(-1, 2))
        object.__setattr__(self, 'initial_up', np.asarray(self.initial_up, dtype=bool))
        object.__setattr__(self, 'times', times)
        object.__setattr__(self, 'arc', arc)
        object.__setattr__(self, 'up', np.asarray(self.up, dtype=bool))

    @property
    def n_arcs(self) -> int:
        """Return the number of arcs."""
        return self.arcs.shape[0]

    def state_at(self, t: float) -> np.ndarray:
        """Which arcs are up at time ``t``: all events with time ``<= t`` applied."""
        live = self.initial_up.copy()
        k = int(np.searchsorted(self.times, t + TIME_TOLERANCE_S, side='right'))
        live[self.arc[:k]] = self.up[:k]  # later events overwrite earlier ones
        return live

    def next_event_after(self, t: float) -> float:
        """Return the time of the first event after ``t`` [s] (none at ``t`` itself), or inf."""
        k = int(np.searchsorted(self.times, t + TIME_TOLERANCE_S, side='right'))
        return float(self.times[k]) if k < len(self.times) else math.inf

    def segments(self, horizon: float) -> Iterator[Tuple[float, float, np.ndarray]]:
        """Yield ``(t_start, t_end, live)`` over ``[0, horizon]`` with links constant inside."""
        live = self.initial_up.copy()
        t0 = 0.0
        k = 0
        n_ev = len(self.times)
        while k < n_ev and self.times[k] <= TIME_TOLERANCE_S:
            live[self.arc[k]] = self.up[k]
            k += 1
        while t0 < horizon:
            t1 = float(self.times[k]) if k < n_ev else horizon
            t1 = min(t1, horizon)
            if t1 > t0:
                yield t0, t1, live.copy()
            t0 = t1
            while k < n_ev and self.times[k] <= t0 + TIME_TOLERANCE_S:
                live[self.arc[k]] = self.up[k]
                k += 1
            if k >= n_ev and t0 >= horizon:
                break

    def to_dict(self) -> dict:
        """JSON-ready representation (arcs named by endpoints, so files are readable)."""
        return {
            'arcs': self.arcs.tolist(),
            'initial_up': [bool(v) for v in self.initial_up],
            'known_until': float(self.known_until),
            'events': [[t, s, d, u] for t, (s, d), u in zip(
                np.asarray(self.times, dtype=float).tolist(),
                np.asarray(self.arcs)[np.asarray(self.arc, dtype=np.int64)].tolist(),
                np.asarray(self.up, dtype=bool).tolist())],
        }

    def save(self, path: Union[str, Path]) -> None:
        """Write the schedule as JSON, one key and one event per line."""
        # json's C encoder (no indent) once for the events, then a line break between events:
        # json.dumps(indent=1) runs the pure-Python encoder, 20 s for the 10,000-agent run's
        # million events.
        data = self.to_dict()
        events = json.dumps(data.pop('events'))[1:-1].replace('], [', '],\n  [')
        head = ''.join(f' {json.dumps(key)}: {json.dumps(value)},\n'
                       for key, value in data.items())
        Path(path).write_text('{\n' + head + ' "events": [\n  ' + events + '\n ]\n}\n')

    @staticmethod
    def from_dict(data: dict, topology: Optional[Topology] = None) -> 'LinkSchedule':
        """
        Inverse of :meth:`to_dict`; with a ``topology``, arcs are matched to its order.

        ``initial_up`` may be omitted (all up) and ``known_until`` too (last event time, or
        infinity for a file of scripted events, whose links then stay as last set).
        """
        if not isinstance(data, dict) or not isinstance(data.get('events'), list):
            raise ScenarioError('links: a schedule needs an "events" list')
        if topology is not None:
            arcs = topology.arcs
        else:
            if 'arcs' not in data:
                raise ScenarioError('links: a schedule without a topology needs "arcs"')
            if not isinstance(data['arcs'], list) or not all(
                    _is_pair(a) for a in data['arcs']):
                raise ScenarioError('links.arcs: must be a list of [src, dst] agent ids')
            arcs = np.array(data['arcs'], dtype=np.int64).reshape(-1, 2)
        index = {(int(s), int(d)): k for k, (s, d) in enumerate(arcs)}
        initial = data.get('initial_up')
        if initial is None:
            initial_up = np.ones(len(arcs), dtype=bool)
        elif (isinstance(initial, list) and len(initial) == len(arcs) and 'arcs' in data
              and isinstance(data['arcs'], list) and all(_is_pair(a) for a in data['arcs'])
              and all(_is_flag(v) for v in initial)):
            file_arcs = [tuple(int(v) for v in a) for a in data['arcs']]
            initial_up = np.ones(len(arcs), dtype=bool)
            for a, flag in zip(file_arcs, initial):
                if a not in index:
                    raise ScenarioError(f'links.initial_up: arc {a} is not in the topology')
                initial_up[index[a]] = bool(flag)
        else:
            raise ScenarioError('links.initial_up: must list one flag (true/false or 1/0) per '
                                'arc of "arcs"')
        times, arc_ids, ups = [], [], []
        for k, ev in enumerate(data['events']):
            if not (isinstance(ev, list) and len(ev) == 4 and _is_pair(ev[1:3])
                    and _is_number(ev[0]) and _is_flag(ev[3])):
                raise ScenarioError(f'links.events[{k}]: must be [time, src, dst, up] with '
                                    f'integer ids and up true/false or 1/0, got {ev!r:.60}')
            t, s, d, u = ev
            key = (int(s), int(d))
            t = float(t)
            if key not in index:
                raise ScenarioError(f'links.events[{k}]: arc {key} is not in the topology')
            if not np.isfinite(t):
                raise ScenarioError(f'links.events[{k}]: time must be finite')
            times.append(t)
            arc_ids.append(index[key])
            ups.append(bool(u))
        order = np.argsort(np.asarray(times, dtype=float), kind='stable')
        known = data.get('known_until', float('inf'))
        if not _is_number(known) or np.isnan(known):
            raise ScenarioError(f'links.known_until: must be a time [s] (or .inf), got {known!r}')
        return LinkSchedule(arcs=arcs, initial_up=initial_up,
                            times=np.asarray(times, dtype=float)[order],
                            arc=np.asarray(arc_ids, dtype=np.int64)[order],
                            up=np.asarray(ups, dtype=bool)[order], known_until=float(known))

    @staticmethod
    def load(path: Union[str, Path], topology: Optional[Topology] = None) -> 'LinkSchedule':
        """Read a schedule saved by :meth:`save` (or written by hand, JSON or YAML)."""
        path = Path(path)
        text = read_text_limited(path, MAX_LINKS_FILE_BYTES, 'links.file')
        if path.suffix in ('.yaml', '.yml'):
            data = load_yaml(text, f'links.file: {path}')
        else:
            try:
                data = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ScenarioError(f'links.file: {path} is not valid JSON: {exc}') from None
            except RecursionError:
                raise ScenarioError(f'links.file: {path} is nested too deeply to parse; '
                                    'refusing to load it') from None
        try:
            return LinkSchedule.from_dict(data, topology)
        except ScenarioError as exc:  # name the file, not only the key inside it
            raise ScenarioError(f'links.file: {path}: {exc}') from None


@dataclass(frozen=True)
class LinkChange:
    """A link state to publish: its effective time, the full state, the events it applies."""

    #: Effective time, [s].
    t: float
    #: Which arcs are up from ``t`` on, (E,).
    live: np.ndarray
    #: ``(arc index, up)`` of each event at ``t``.
    events: Tuple[Tuple[int, bool], ...]
    #: The state holds before this time: the schedule's next event, inf after the last, [s].
    until: float = math.inf


class LinkFeed:
    """
    The link states a fault injector publishes: ahead of the clock, but never too many.

    The changes of a schedule up to each tick are one full state, effective from the last of
    them (followers sample the links at ticks only), published ``lookahead`` seconds ahead of
    the clock so that every follower holds the state of a tick before it needs it.  The
    states travel on a transient-local topic whose writer keeps only its newest ``history``
    states for the readers that match later (every follower
    does: the clock starts once all have matched).  So at most ``max_ahead`` states (keep it
    below ``history``) are ever out beyond the clock's time: a reader that matches, or a
    restarted one, finds the state in effect at the clock's tick and every later one in that
    history.  Unbounded, 150 agents' first second (226 states, published at once at start-up)
    overflowed a history of 200, and followers ran their first 0.178 s on the state of
    ``t = 0``.  The states of the clock's next tick always go out, beyond ``max_ahead`` too.
    Each state says until when it holds (:attr:`LinkChange.until`, the next event's time), so
    a follower knows when the next one is due and waits for it instead of computing a tick
    with the state before it (:class:`~mas_sync_ros.core.stepping.LinkTable`).

    Parameters
    ----------
    schedule : LinkSchedule
        What to publish.
    lookahead : float
        Publish changes up to this far ahead of the clock, [s].
    max_ahead : int
        Most states out beyond the clock's time (the next tick's excepted).
    control_period : float
        Period of a tick, [s].

    """

    def __init__(self, schedule: LinkSchedule, lookahead: float, max_ahead: int,
                 control_period: float) -> None:
        if max_ahead < 1:
            raise ValueError('max_ahead must be >= 1')
        self.schedule = schedule
        self.lookahead = float(lookahead)
        self.max_ahead = int(max_ahead)
        self.control_period = float(control_period)
        self._next = 0
        self._live = schedule.initial_up.copy()
        # Effective times of the published states beyond the clock, oldest first.
        self._ahead: List[float] = []

    @property
    def ahead(self) -> int:
        """Return how many published states lie beyond the clock's time given last."""
        return len(self._ahead)

    @property
    def done(self) -> bool:
        """Whether every change of the schedule has been handed out."""
        return self._next >= len(self.schedule.times)

    def due(self, now: float) -> List[LinkChange]:
        """
        Return the states to publish now that the clock is at ``now`` [s], in time order.

        Those up to ``now + lookahead`` while fewer than ``max_ahead`` are beyond ``now``, and
        those up to the next tick (``now + control_period``) in any case.
        """
        tol = TIME_TOLERANCE_S
        self._ahead = [t for t in self._ahead if t > now + tol]
        times, arcs, ups = self.schedule.times, self.schedule.arc, self.schedule.up
        h = self.control_period
        out = []
        while self._next < len(times):
            t = float(times[self._next])
            if t > now + self.lookahead + tol:
                break
            if t > now + h + tol and len(self._ahead) >= self.max_ahead:
                break
            # Every event up to the first tick at or after t, as one state effective from
            # the last of them: a follower samples the links at ticks only, so the states
            # between two ticks are never used, and at 1000 agents (1375 arcs, about 10
            # events per tick, 25 kB per state) sending each one made the injector fall
            # behind the clock and the receivers' UDP buffers overflow (770 of 3168 states
            # came after the tick that needed them in every follower process).
            tick_time = math.ceil((t - tol) / h) * h
            end = min(tick_time, now + self.lookahead)
            events = []
            while self._next < len(times) and times[self._next] <= end + tol:
                a, up = int(arcs[self._next]), bool(ups[self._next])
                self._live[a] = up
                events.append((a, up))
                t = float(times[self._next])
                self._next += 1
            until = float(times[self._next]) if self._next < len(times) else math.inf
            out.append(LinkChange(t, self._live.copy(), tuple(events), until))
            if t > now + tol:
                self._ahead.append(t)
        return out


@dataclass(frozen=True)
class ExponentialLinks:
    """
    Every arc alternates up/down with exponential up-times and down-times (Assumption 1).

    Parameters
    ----------
    failure_rate : float
        ``lambda``: rate of an up arc failing, [1/s] (mean up-time ``1 / lambda``).
    repair_rate : float
        ``mu``: rate of a down arc being repaired, [1/s].
    initially_broken : int
        Arcs down at ``t = 0``, drawn at random so that the initial graph has no spanning
        tree rooted at the leader (paper Sec. 6.1: 10).
    require_no_spanning_tree : bool
        Redraw the initially broken arcs until the initial graph has no spanning tree
        (only when ``initially_broken > 0``).

    """

    failure_rate: float
    repair_rate: float
    initially_broken: int = 0
    require_no_spanning_tree: bool = True

    def initial_up(self, topology: Topology, seed: int) -> np.ndarray:
        """Draw which arcs are up at ``t = 0``."""
        e = topology.n_arcs
        k = self.initially_broken
        if not 0 <= k <= e:
            raise ScenarioError(f'links.initially_broken: must be in 0..{e}, got {k}')
        if k == 0:
            return np.ones(e, dtype=bool)
        rng = stream(seed, STREAM_INITIAL_BREAKS)
        for _ in range(MAX_INITIAL_BREAK_DRAWS):
            up = np.ones(e, dtype=bool)
            up[rng.choice(e, size=k, replace=False)] = False
            if not self.require_no_spanning_tree or not has_spanning_tree(topology, up):
                return up
        raise ScenarioError(
            f'links.initially_broken: no draw of {k} broken arcs out of '
            f'{MAX_INITIAL_BREAK_DRAWS} leaves the graph without a spanning tree; '
            'break more arcs or set require_no_spanning_tree: false')

    def schedule(self, topology: Topology, seed: int, horizon: float) -> LinkSchedule:
        """Realize the process on ``[0, horizon]``."""
        up0 = self.initial_up(topology, seed)
        times: List[float] = []
        arcs: List[int] = []
        ups: List[bool] = []
        mean_up, mean_down = 1.0 / self.failure_rate, 1.0 / self.repair_rate
        for a in range(topology.n_arcs):
            rng = stream(seed, STREAM_ARC_TIMES, a)
            t, state = 0.0, bool(up0[a])
            while True:
                t += rng.exponential(mean_up if state else mean_down)
                if t > horizon:
                    break
                state = not state
                times.append(t)
                arcs.append(a)
                ups.append(state)
        order = np.argsort(np.asarray(times), kind='stable')
        return LinkSchedule(arcs=topology.arcs, initial_up=up0,
                            times=np.asarray(times, dtype=float)[order],
                            arc=np.asarray(arcs, dtype=np.int64)[order],
                            up=np.asarray(ups, dtype=bool)[order], known_until=float(horizon))


@dataclass(frozen=True, eq=False)
class CyclicLinks:
    """
    A fixed sequence of graphs, each held for ``dwell`` seconds, repeated (Sec. 5.1).

    Parameters
    ----------
    graphs : ndarray of bool, shape (G, E)
        Which arcs of the topology are up in each graph.
    dwell : float
        Time each graph is held, [s].

    """

    graphs: np.ndarray
    dwell: float

    def initial_up(self, topology: Topology, seed: int) -> np.ndarray:
        """Return the first graph's arcs."""
        return np.asarray(self.graphs[0], dtype=bool).copy()

    def schedule(self, topology: Topology, seed: int, horizon: float) -> LinkSchedule:
        """Switch events at every multiple of ``dwell`` up to ``horizon``."""
        graphs = np.asarray(self.graphs, dtype=bool)
        times: List[float] = []
        arcs: List[int] = []
        ups: List[bool] = []
        prev = graphs[0]
        m = 1
        while m * self.dwell <= horizon + TIME_TOLERANCE_S:
            cur = graphs[m % len(graphs)]
            for a in np.nonzero(cur != prev)[0]:
                times.append(m * self.dwell)
                arcs.append(int(a))
                ups.append(bool(cur[a]))
            prev = cur
            m += 1
        return LinkSchedule(arcs=topology.arcs, initial_up=graphs[0].copy(),
                            times=np.asarray(times, dtype=float),
                            arc=np.asarray(arcs, dtype=np.int64),
                            up=np.asarray(ups, dtype=bool), known_until=float(horizon))


@dataclass(frozen=True, eq=False)
class ScriptedLinks:
    """A schedule given in advance (a file of timed events, or a saved run's schedule)."""

    recorded: LinkSchedule

    def initial_up(self, topology: Topology, seed: int) -> np.ndarray:
        """Return the recorded initial state."""
        return self.recorded.initial_up.copy()

    def schedule(self, topology: Topology, seed: int, horizon: float) -> LinkSchedule:
        """Return the recorded schedule; an error if it stops before ``horizon``."""
        if self.recorded.known_until + TIME_TOLERANCE_S < horizon:
            raise ScenarioError(
                f'links: the scripted schedule is known until {self.recorded.known_until} s, '
                f'shorter than the horizon {horizon} s')
        return self.recorded


LinkProcess = Union[ExponentialLinks, CyclicLinks, ScriptedLinks]


def graphs_to_masks(topology: Topology, graphs: Sequence[Sequence[Sequence[int]]],
                    where: str = 'links.graphs') -> np.ndarray:
    """Convert lists of ``(src, dst)`` arcs into boolean masks over the topology's arcs."""
    masks = np.zeros((len(graphs), topology.n_arcs), dtype=bool)
    index = {(int(s), int(d)): k for k, (s, d) in enumerate(topology.arcs)}
    for g, arcs in enumerate(graphs):
        for a in arcs:
            try:
                key = (int(a[0]), int(a[1]))
            except (TypeError, ValueError, IndexError):
                raise ScenarioError(f'{where}[{g}]: {a!r} is not an arc [src, dst]') from None
            if key not in index:
                raise ScenarioError(f'{where}[{g}]: arc {key} is not in the topology')
            masks[g, index[key]] = True
    return masks
