"""
The followers' side of the sampled contract, without ROS: what follower nodes run.

:class:`GroupCore` holds ``M`` agents of one scenario (any subset of its agents; one
follower is the case ``M = 1``) as arrays: states ``(M, n)``, gains ``(M,)``,
announcements ``(M,)``.  A node only moves messages: it offers every outside neighbour's and
the leader's sample it receives (:meth:`GroupCore.offer_sample`,
:meth:`GroupCore.offer_leader`, which validate and count rejections), and on each tick calls
:meth:`GroupCore.announce` (publish the result with the own samples) and, once the tick's
samples are in, :meth:`GroupCore.control` (which computes ``u``, integrates the plants over
one period and advances to the next tick).  Per tick that is one
:func:`~mas_sync_ros.core.reachability.announce` call for all ``M`` receivers and one
control step (:func:`~mas_sync_ros.core.control.coupling_error`, ``coupling_gain``,
:func:`~mas_sync_ros.core.integrate.rk4_hold` over ``(M, n)``): the simulator's arithmetic.

In an observer scenario (``observer.C``, Sec. 5.2) each agent is a local observer: ``x`` is
its estimate of the external system's state, the leader's samples are its outputs
``y0 = C x0`` (what a measuring agent gets), and the coupling compares outputs through the
design's ``output``, exactly as the simulator does.

Samples between hosted agents are handed over in memory: a hosted agent's announcement of
tick ``k - 1`` feeds its hosted out-neighbours' announcements of tick ``k``, and its state of
tick ``k`` their control of tick ``k`` (every hosted agent is always at the group's tick).
Samples of *outside* agents and of the leader are *time-aligned*: the coupling term of
neighbour ``j`` is ``x_j(t_m) - x_i(t_m)`` for the tick ``m`` of ``j``'s newest usable
sample, from the group's own history; in a lockstep run ``m`` is the current tick.

Late data is safe by construction.  A sample is *usable* at tick ``k`` only if it is at most
``max_delay_ticks`` (``D``, :class:`~mas_sync_ros.core.scenario.SimulationConfig`) ticks old
and alignable with the history; an older one counts as absent, like a broken link (under the
mapping the agent then has no coupling from it, and an agent with no usable input at all is
unreachable).  The gain cap is computed for an input delay of ``D`` periods
(:func:`~mas_sync_ros.core.gains.zoh_critical_gain`), so no mix of usable samples takes the
sampled loop past the limit the cap was made for.  A group that fell more than
:attr:`GroupSpec.skip_lag_ticks` ticks behind the shared clock does not replay the ticks it
missed with stale data: :meth:`GroupCore.skip_to` moves its plants to the clock's tick with
no input, counted in :attr:`GroupCore.skipped_ticks`.  Every tick at which a live input of
an agent was used late or was absent is counted for that agent
(:attr:`GroupCore.late_ticks`), so a run reports how late it was.

Which held sample an arc gives is the core's rule (the newest usable one), or that of an
:class:`InputDelivery` the core is made with: message loss and delay
(:class:`~mas_sync_ros.core.faults.FaultModel`) act there, inside a group too.  A rejected
outside sample is counted for every hosted agent that hears its sender (each would have
rejected it on its own).
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass
from functools import cached_property
from typing import Dict, List, NamedTuple, Optional, Protocol, Sequence, Tuple, Union

import numpy as np

from .agent import CATCH_UP_TICKS, HISTORY_TICKS, Sample, TickResult
from .control import advance_gamma, control_input, coupling_error, coupling_gain
from .design import sampled_design
from .faults import FaultModel
from .gains import GainDesign, ObserverDesign
from .graph import LEADER as LEADER_ID
from .integrate import plant_hold, rk4_hold
from .plants import Plant
from .reachability import announce, NO_STAMP, ReachabilityConfig, TIME_TOLERANCE_S
from .reachability import UNREACHABLE_HOPS
from .scenario import Scenario


@dataclass(frozen=True, eq=False)
class GroupSpec:
    """
    Everything ``M`` hosted followers need, derived once from the scenario.

    The arcs into the hosted agents are listed agent by agent (in ``agent_ids`` order), each
    agent's in the topology's order (``Topology.in_arcs``), so a per-agent sum over them runs
    in the order of a one-agent group.
    """

    agent_ids: Tuple[int, ...]
    plant: Plant
    design: Union[GainDesign, ObserverDesign]
    gain_law: str
    protocol: str
    kappa: float
    gamma0: float
    #: Per-agent gain cap, shape (M,), or None.
    gain_cap: Optional[np.ndarray]
    #: Control period ``h``, [s].
    control_period: float
    substeps: int
    #: Oldest accepted announcement stamp, [s].
    max_age: float
    #: Topology index, receiving agent id and source id (0: the leader) of each arc, (E,).
    arc_index: np.ndarray
    arc_dst: np.ndarray
    arc_src: np.ndarray
    #: Arcs of the whole topology (the length of a link state).
    n_arcs: int
    history_ticks: int = HISTORY_TICKS
    #: Oldest usable sample, [ticks] behind the current one.
    max_delay_ticks: int = 0

    @property
    def size(self) -> int:
        """Return the number of hosted agents ``M``."""
        return len(self.agent_ids)

    @property
    def skip_lag_ticks(self) -> int:
        """Largest lag behind the clock that is replayed rather than skipped, [ticks]."""
        return self.max_delay_ticks + CATCH_UP_TICKS

    @property
    def is_observer(self) -> bool:
        """Whether the agents are local observers (their states are estimates of ``x0``)."""
        return isinstance(self.design, ObserverDesign)

    @property
    def leader_dim(self) -> int:
        """Length of a leader sample: ``n`` (state ``x0``) or ``p`` (output ``y0 = C x0``)."""
        return self.design.output_dim(self.plant.n)

    @property
    def pinned_ids(self) -> Tuple[int, ...]:
        """Hosted agents with a leader arc (sorted)."""
        return tuple(sorted({int(d) for d, s in zip(self.arc_dst, self.arc_src)
                             if s == LEADER_ID}))

    @property
    def outside_sources(self) -> Tuple[int, ...]:
        """Agents outside the group heard by a hosted agent (sorted)."""
        hosted = set(self.agent_ids)
        return tuple(sorted({int(s) for s in self.arc_src
                             if s != LEADER_ID and int(s) not in hosted}))

    def receivers_of(self, src: int) -> Tuple[int, ...]:
        """Hosted agents that hear ``src`` (0: the leader), sorted."""
        return tuple(sorted({int(d) for d, s in zip(self.arc_dst, self.arc_src) if s == src}))

    def sources_of(self, agent_id: int) -> Tuple[int, ...]:
        """In-neighbours of a hosted agent (0: the leader), sorted."""
        return tuple(sorted({int(s) for d, s in zip(self.arc_dst, self.arc_src) if d == agent_id}))

    @staticmethod
    def from_scenario(scenario: Scenario, agent_ids: Sequence[int]) -> 'GroupSpec':
        """
        Build the spec of agents ``agent_ids`` of a scenario in sampled mode.

        Raises
        ------
        ValueError
            If ``agent_ids`` is empty, repeats an id, or holds one outside ``1..N``.

        """
        ids = tuple(int(i) for i in agent_ids)
        n = scenario.n_agents
        if not ids:
            raise ValueError('a group needs at least one agent')
        if len(set(ids)) != len(ids):
            raise ValueError(f'agent ids repeat: {ids}')
        bad = [i for i in ids if not 1 <= i <= n]
        if bad:
            raise ValueError(f'agent_id {bad[0]} is outside 1..{n}')
        sim, ctl, topo = scenario.simulation, scenario.control, scenario.topology
        design, cap, _ = sampled_design(scenario)
        arcs = np.concatenate([topo.in_arcs(i) for i in ids]).astype(np.int64)
        return GroupSpec(
            agent_ids=ids, plant=scenario.plant, design=design, gain_law=ctl.gain,
            protocol=ctl.protocol, kappa=ctl.kappa, gamma0=ctl.gamma0,
            gain_cap=None if cap is None else np.array([float(cap[i - 1]) for i in ids]),
            control_period=sim.control_period, substeps=sim.substeps,
            max_age=ReachabilityConfig.for_hops(scenario.max_hops(), sim.control_period).max_age,
            arc_index=arcs, arc_dst=topo.dst[arcs].astype(np.int64),
            arc_src=topo.src[arcs].astype(np.int64), n_arcs=int(topo.n_arcs),
            max_delay_ticks=int(sim.max_delay_ticks))


@dataclass(frozen=True, eq=False)
class GroupTickResult:
    """What :meth:`GroupCore.control` did at a tick, per hosted agent (arrays of length M)."""

    tick: int
    u: np.ndarray
    gain: np.ndarray
    reachable: np.ndarray
    pinned: np.ndarray
    #: Whether a live input (neighbour or leader) was not current: used late, or absent.
    late: np.ndarray
    #: Receiving agent (local index) of each arc, and which arcs the coupling used and which
    #: were up but had no usable sample, (E,).
    arc_dst: np.ndarray
    arc_used: np.ndarray
    arc_missing: np.ndarray

    # The counts are for logs and tests: computed when asked, not on every tick.
    @cached_property
    def neighbours_used(self) -> np.ndarray:
        """In-neighbours whose sample the coupling used, per agent."""
        return np.bincount(self.arc_dst[self.arc_used], minlength=len(self.gain))

    @cached_property
    def neighbours_missing(self) -> np.ndarray:
        """In-neighbours heard over a live arc that had no usable sample, per agent."""
        return np.bincount(self.arc_dst[self.arc_missing], minlength=len(self.gain))

    def agent(self, index: int) -> TickResult:
        """Return hosted agent ``index``'s result (0..M-1) as one agent's."""
        return TickResult(tick=self.tick, u=self.u[index], gain=float(self.gain[index]),
                          reachable=bool(self.reachable[index]),
                          neighbours_used=int(self.neighbours_used[index]),
                          neighbours_missing=int(self.neighbours_missing[index]),
                          pinned=bool(self.pinned[index]), late=bool(self.late[index]))


@dataclass(frozen=True, eq=False)
class _LinkView:
    """What one link state means for the hosted agents' arcs, computed once per state."""

    #: The group's arcs that are up, (E,).
    live_e: np.ndarray
    #: Of those, the arcs from agents, and from the leader, (E,).
    nbr_live: np.ndarray
    pin_live: np.ndarray
    #: Hosted agents (local index) with a leader arc up, (M,).
    pinned: np.ndarray
    #: Outside agents heard over at least one arc that is up.
    live_outside: Tuple[int, ...]
    #: Hosted agents (local index) with a leader arc up.
    live_pins: Tuple[int, ...]


class _ControlInputs(NamedTuple):
    """The samples the coupling of one tick can use (a tuple: made on every tick)."""

    #: Per arc (E,): the neighbour's time-aligned state, whether there is one, its
    #: announcement stamp and its age, [ticks].
    rows: np.ndarray
    avail: np.ndarray
    src_stamp: np.ndarray
    age: np.ndarray
    #: Per hosted agent (M,): the leader's time-aligned sample (or output), whether there is
    #: one, and its age, [ticks].
    y_ref: np.ndarray
    has_ref: np.ndarray
    ref_age: np.ndarray
    #: With a delivery model: the tick used per arc (None: absent); empty otherwise.
    picked: List[Optional[int]]


class _Coupling(NamedTuple):
    """What :meth:`GroupCore.control` computes before it integrates (made on every tick)."""

    x_k: np.ndarray
    zeta: np.ndarray
    total: np.ndarray
    rate: np.ndarray
    inputs: _ControlInputs
    #: Per arc (E,): up with a usable sample, used by the protocol, up without a sample.
    present: np.ndarray
    used: np.ndarray
    missing: np.ndarray
    #: Per hosted agent (M,).
    pinned: np.ndarray
    reachable: np.ndarray
    late: np.ndarray
    #: Whether any input was older than the tick.
    aged: bool


class InputDelivery(Protocol):
    """
    Which held samples a receiver may use: the seam where message faults act.

    :class:`~mas_sync_ros.core.faults.FaultModel` is one.  Without a delivery model a
    :class:`GroupCore` uses the newest held sample within the delay bound.
    """

    def delivered(self, arc: int, tick: int, upto: int) -> bool:
        """Whether topology arc ``arc``'s sample of ``tick`` stands in for tick ``upto``."""

    def ideal(self, arc: int, upto: int, max_delay: int) -> Optional[int]:
        """Newest tick delivered on ``arc`` for ``upto`` within ``max_delay`` ticks, or None."""


class GroupCore:
    """
    ``M`` followers: their plant states, gains, announcements and received samples.

    Parameters
    ----------
    spec : GroupSpec
        The group's configuration.
    x_init : ndarray, shape (M, n)
        States at tick 0, one row per hosted agent (``spec.agent_ids`` order).
    delivery : InputDelivery, optional
        Which held samples the receivers may use, arc by arc and tick by tick (message loss
        and delay: a :class:`~mas_sync_ros.core.faults.FaultModel`); None (the default): the
        newest one within the delay bound.
    external : bool
        Whether the plants are other nodes' (``plant:=external``): :meth:`control` then
        integrates nothing, and each tick's states come from :meth:`set_plant_states`.

    """

    def __init__(self, spec: GroupSpec, x_init: np.ndarray,
                 delivery: Optional[InputDelivery] = None, external: bool = False) -> None:
        x_init = np.array(x_init, dtype=float, ndmin=2)
        m, n = spec.size, spec.plant.n
        if x_init.shape != (m, n) or not np.all(np.isfinite(x_init)):
            raise ValueError(f'x_init must be {m} x {n} finite numbers')
        self.spec = spec
        self.external = bool(external)
        self.tick = 0
        self.x = x_init.copy()
        gamma = np.full(m, float(spec.gamma0))
        self.gamma = gamma if spec.gain_cap is None else np.minimum(gamma, spec.gain_cap)
        self.stamp = np.full(m, NO_STAMP)
        self.hops = np.full(m, UNREACHABLE_HOPS, dtype=np.int64)
        #: Rejected inputs per hosted agent, and those no hosted agent hears.
        self.rejected: List[Counter] = [Counter() for _ in range(m)]
        self.rejected_unattributed: Counter = Counter()
        self.diverged = np.zeros(m, dtype=bool)
        #: Ticks integrated by :meth:`control` (all agents alike), and per agent those with a
        #: late or absent input.
        self.controlled_ticks = 0
        self.late_ticks = np.zeros(m, dtype=np.int64)
        #: Ticks passed over by :meth:`skip_to`.
        self.skipped_ticks = 0
        #: Largest age of a sample the coupling used, per agent, [ticks].
        self.max_used_age = np.zeros(m, dtype=np.int64)
        self._history: 'OrderedDict[int, np.ndarray]' = OrderedDict({0: self.x.copy()})
        # Tick of the announcements in self.stamp / self.hops (None: void, e.g. after a skip).
        self._ann_tick: Optional[int] = None
        self._local = {a: i for i, a in enumerate(spec.agent_ids)}
        self._index_arcs()
        self._samples: Dict[int, 'OrderedDict[int, Sample]'] = {
            src: OrderedDict() for src in self._outside}
        self._leader: Dict[int, 'OrderedDict[int, np.ndarray]'] = {
            i: OrderedDict() for i in self._leader_arcs}
        # gain x zeta moves the state through this (B calK, or calK for an observer).
        self._injection_t = spec.design.injection(spec.plant.B).T
        self._a_t = spec.plant.A.T
        self._zero_pin = np.zeros(m, dtype=bool)
        # Link states change a few times a second, ticks come 100 times: what a state means
        # for the group's arcs is computed once per state (keyed by its bytes).
        self._view_key: Optional[bytes] = None
        self._view_live: Optional[np.ndarray] = None
        self._view_value: Optional[_LinkView] = None
        # The delivery model (None: the newest usable sample) and, for it, every arc's
        # topology index, source id and receiving row, and the hosted agents' announcements
        # by tick (arcs inside the group are subject to the model too).
        self._delivery = delivery
        self._arc_ids = [int(a) for a in spec.arc_index]
        self._arc_src_ids = [int(s) for s in spec.arc_src]
        self._arc_dst_rows = [self._local[int(d)] for d in spec.arc_dst]
        self._own_announcements: 'OrderedDict[int, Tuple[np.ndarray, np.ndarray]]' = \
            OrderedDict()
        # Per-tick arrays start as copies of these (a copy costs less than np.full).
        e = len(spec.arc_index)
        self._stamps0 = np.full(e, NO_STAMP)
        self._hops0 = np.zeros(e, dtype=np.int64)
        self._bool0 = np.zeros(e, dtype=bool)
        self._rows0 = np.zeros((e, n))
        self._kappa = np.full(m, float(spec.kappa))

    @staticmethod
    def from_scenario(scenario: Scenario, agent_ids: Sequence[int], seed: int,
                      external: bool = False) -> 'GroupCore':
        """Agents ``agent_ids`` of a scenario, at their initial states for ``seed``."""
        spec = GroupSpec.from_scenario(scenario, agent_ids)
        xs = scenario.initial.follower_states(scenario.n_agents, seed)
        return GroupCore(spec, xs[[i - 1 for i in spec.agent_ids]],
                         FaultModel.for_seed(scenario.faults, seed), external=external)

    def set_plant_states(self, rows: np.ndarray, states: np.ndarray) -> None:
        """
        Take the states of hosted rows ``rows`` at the current tick from their plants.

        What an external plant reports (``plant:=external``) replaces the state held for the
        tick, before the tick's announcement publishes it and its control uses it.
        """
        if len(rows) == 0:
            return
        self.x[rows] = states
        self._history[self.tick] = self.x.copy()

    def _index_arcs(self) -> None:
        spec = self.spec
        dst = np.array([self._local[int(d)] for d in spec.arc_dst], dtype=np.int64)
        self._dst = dst
        src = spec.arc_src
        self._nbr = src != LEADER_ID
        hosted = np.array([int(s) in self._local for s in src], dtype=bool)
        self._hosted_pos = np.flatnonzero(hosted)
        self._hosted_src = np.array([self._local[int(s)] for s in src[hosted]], dtype=np.int64)
        self._outside: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}
        for s in sorted({int(v) for v in src[self._nbr & ~hosted]}):
            pos = np.flatnonzero(src == s)
            self._outside[s] = (pos, dst[pos])
        # Hosted agent (local index) -> positions of its leader arcs.
        self._leader_arcs: Dict[int, np.ndarray] = {}
        for p in np.flatnonzero(~self._nbr):
            self._leader_arcs.setdefault(int(dst[p]), [])
            self._leader_arcs[int(dst[p])].append(int(p))
        self._leader_arcs = {i: np.array(p, dtype=np.int64)
                             for i, p in sorted(self._leader_arcs.items())}
        self._receivers = {s: sorted(set(d.tolist())) for s, (_, d) in self._outside.items()}
        # A one-agent follower hears each outside source over one arc: an int position
        # indexes a numpy array several times faster than a one-element index array.
        self._outside_pos = {s: int(pos[0]) if len(pos) == 1 else pos
                             for s, (pos, _) in self._outside.items()}

    # --- inputs -------------------------------------------------------------------------

    def time_of(self, tick: int) -> float:
        """Time of a tick, [s]."""
        return tick * self.spec.control_period

    def local_index(self, agent_id: int) -> int:
        """Row of a hosted agent (KeyError if it is not hosted)."""
        return self._local[agent_id]

    def count_rejection(self, src: int, reason: str,
                        agents: Optional[Sequence[int]] = None) -> str:
        """
        Count a rejected input from ``src`` (0: the leader) for every hosted agent hearing it.

        What a node calls for a message it could not even parse (``agents``: only these
        receivers, e.g. the one observer whose measurement topic it came on); returns
        ``reason``.
        """
        if agents is not None:
            receivers = [self._local[a] for a in agents if a in self._local]
        elif src == LEADER_ID:
            receivers = list(self._leader)
        else:
            receivers = self._receivers.get(src)
        if not receivers:
            self.rejected_unattributed[reason] += 1
        for i in receivers or ():
            self.rejected[i][reason] += 1
        return reason

    def _count_for(self, receivers: Sequence[int], reason: str) -> str:
        for i in receivers:
            self.rejected[i][reason] += 1
        return reason

    @staticmethod
    def _check_values(x: np.ndarray, n: int) -> Optional[str]:
        if x.shape != (n,):
            return 'wrong_length'
        if not np.isfinite(x).all():
            return 'non_finite'
        return None

    def _limit(self, newest_allowed: Optional[int]) -> int:
        return self.tick + 1 if newest_allowed is None else max(newest_allowed, self.tick + 1)

    def offer_sample(self, src: int, sample: Sample,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """
        Take an outside agent's sample; return None if accepted, else the rejection reason.

        Rejected: a sender no hosted agent hears from outside (hosted agents' samples never
        come as messages), a wrong-sized or non-finite state, a NaN or future announcement
        stamp, a tick older than the newest one held from that sender, or a tick beyond
        ``newest_allowed`` (default: the next tick; a node passes the shared clock's tick + 1,
        since a neighbour may run ahead in a realtime run).
        """
        if src not in self._samples:
            self.rejected_unattributed['unknown_sender'] += 1
            return 'unknown_sender'
        receivers = self._receivers[src]
        x = np.asarray(sample.x, dtype=float)
        bad = self._check_values(x, self.spec.plant.n)
        if bad:
            return self._count_for(receivers, bad)
        stamp = float(sample.stamp)
        # Not below the limit (NaN compares false), and +inf is above any limit.
        if not stamp <= self.time_of(sample.tick) + TIME_TOLERANCE_S:
            return self._count_for(receivers, 'bad_announcement')
        held = self._samples[src]
        if held and sample.tick < next(reversed(held)):
            return self._count_for(receivers, 'stale')
        if sample.tick > self._limit(newest_allowed):
            return self._count_for(receivers, 'future')
        held[sample.tick] = Sample(int(sample.tick), x.copy(), stamp, int(sample.hops))
        while len(held) > self.spec.history_ticks:
            held.popitem(last=False)
        return None

    def offer_leader(self, tick: int, x0: np.ndarray, agents: Optional[Sequence[int]] = None,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """
        Take a leader sample for the pinned hosted agents among ``agents`` (default: all).

        ``x0`` is the leader's state, or its output ``y0 = C x0`` for observers
        (:attr:`GroupSpec.leader_dim` values).  Returns None if every receiver accepted it,
        else the (first) rejection reason; each receiver checks and counts on its own.
        """
        if agents is None:
            receivers = list(self._leader)
        else:
            receivers = [self._local[a] for a in agents if self._local.get(a) in self._leader]
        if not receivers:
            hosted = [self._local[a] for a in agents or () if a in self._local]
            if hosted:
                return self._count_for(hosted, 'unknown_sender')
            self.rejected_unattributed['unknown_sender'] += 1
            return 'unknown_sender'
        x0 = np.asarray(x0, dtype=float)
        bad = self._check_values(x0, self.spec.leader_dim)
        if bad:
            return self._count_for(receivers, bad)
        tick = int(tick)
        limit = self._limit(newest_allowed)
        x0 = x0.copy()
        reason = None
        for i in receivers:
            held = self._leader[i]
            if held and tick < next(reversed(held)):
                reason = reason or self._count_for([i], 'stale')
                continue
            if tick > limit:
                reason = reason or self._count_for([i], 'future')
                continue
            held[tick] = x0
            while len(held) > self.spec.history_ticks:
                held.popitem(last=False)
        return reason

    def join_at(self, tick: int) -> None:
        """Start (or restart) at ``tick`` of a run under way, keeping the current states."""
        self.tick = int(tick)
        self._history = OrderedDict({self.tick: self.x.copy()})
        self._ann_tick = None

    def has_sample(self, src: int, tick: int) -> bool:
        """Whether outside agent ``src``'s sample of ``tick`` has been received."""
        return tick in self._samples.get(src, {})

    def has_leader_sample(self, tick: int, agent_id: Optional[int] = None) -> bool:
        """Whether the leader's sample of ``tick`` is in for ``agent_id`` (default: all pins)."""
        if agent_id is not None:
            return tick in self._leader.get(self._local.get(agent_id, -1), {})
        return all(tick in held for held in self._leader.values())

    def _view(self, live: np.ndarray) -> _LinkView:
        """Return the group's view of a full link state (cached for the last state seen)."""
        if live is self._view_live:
            # The same read-only array as last time (a stepper's link table hands out
            # read-only states): it cannot have changed, so no bytes to compare.
            return self._view_value
        live = np.asarray(live, dtype=bool)
        key = live.tobytes()
        if key == self._view_key:
            self._view_live = None if live.flags.writeable else live
            return self._view_value
        live_e = live[self.spec.arc_index]
        nbr_live = live_e & self._nbr
        pin_live = live_e & ~self._nbr
        pinned = np.zeros(self.spec.size, dtype=bool)
        pinned[self._dst[pin_live]] = True
        view = _LinkView(
            live_e=live_e, nbr_live=nbr_live, pin_live=pin_live, pinned=pinned,
            live_outside=tuple(s for s, (pos, _) in self._outside.items() if live_e[pos].any()),
            live_pins=tuple(i for i, pos in self._leader_arcs.items() if live_e[pos].any()))
        for a in (live_e, nbr_live, pin_live, pinned):
            a.flags.writeable = False
        self._view_key, self._view_value = key, view
        self._view_live = None if live.flags.writeable else live
        return view

    def missing_leader(self, tick: int, live: np.ndarray) -> bool:
        """Whether a hosted agent whose leader arc is up in ``live`` lacks the tick's sample."""
        leader = self._leader
        return any(tick not in leader[i] for i in self._view(live).live_pins)

    def missing_sources(self, tick: int, live: np.ndarray) -> List[int]:
        """Outside agents heard over a link up in ``live`` whose ``tick`` sample is not in."""
        samples = self._samples
        return [s for s in self._view(live).live_outside if tick not in samples[s]]

    # --- the tick -----------------------------------------------------------------------

    def _newest(self, held: 'OrderedDict', upto: int):
        """Newest usable entry: tick in ``upto - D .. upto``, alignable with the history."""
        oldest = upto - self.spec.max_delay_ticks
        for tick in reversed(held):
            if tick < oldest:
                break
            if tick <= upto and tick in self._history:
                return tick, held[tick]
        return None, None

    def _delivered(self, pos: int, upto: int) -> Optional[int]:
        """
        Newest tick the delivery model gives arc position ``pos`` for tick ``upto``, or None.

        The held entries of the arc's source within the delay bound and alignable with the
        history, of which the model delivers a tick by ``upto``
        (:meth:`InputDelivery.delivered`).
        """
        src = self._arc_src_ids[pos]
        if src == LEADER_ID:
            held = self._leader[self._arc_dst_rows[pos]]
        elif src in self._local:
            held = self._own_announcements
        else:
            held = self._samples[src]
        oldest = upto - self.spec.max_delay_ticks
        history = self._history
        arc = self._arc_ids[pos]
        for tick in reversed(held):
            if tick < oldest:
                break
            if tick in history and self._delivery.delivered(arc, tick, upto):
                return tick
        return None

    def own_samples(self) -> List[Sample]:
        """Return the samples of the current tick, one per hosted agent (after announce)."""
        k = self.tick
        return [Sample(k, self.x[i].copy(), float(self.stamp[i]), int(self.hops[i]))
                for i in range(self.spec.size)]

    def _announce_inputs(self, k: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the announcement each arc offers at tick ``k``: stamps, hops and presence, (E,).

        A neighbour's of tick ``k - 1`` (hosted: handed over in memory; outside: its newest
        usable sample), the leader's as its sample time with hops -1 (a pin is reachable
        only while its leader data is fresh).  Links are not applied here.
        """
        stamps = self._stamps0.copy()
        hops = self._hops0.copy()
        use = self._bool0.copy()
        if self._delivery is not None:
            self._delivered_announce_inputs(k, stamps, hops, use)
            return stamps, hops, use
        if self._hosted_pos.size and self._ann_tick == k - 1 and (k - 1) in self._history:
            pos = self._hosted_pos
            stamps[pos] = self.stamp[self._hosted_src]
            hops[pos] = self.hops[self._hosted_src]
            use[pos] = True
        samples = self._samples
        for src, pos in self._outside_pos.items():
            _, s = self._newest(samples[src], k - 1)
            if s is not None:
                stamps[pos] = s.stamp
                hops[pos] = s.hops
                use[pos] = True
        for i, pos in self._leader_arcs.items():
            tick, _ = self._newest(self._leader[i], k)
            if tick is not None:
                stamps[pos] = self.time_of(tick)
                hops[pos] = -1
                use[pos] = True
        return stamps, hops, use

    def _delivered_announce_inputs(self, k: int, stamps: np.ndarray, hops: np.ndarray,
                                   use: np.ndarray) -> None:
        """Fill :meth:`_announce_inputs`' arrays arc by arc from what the model delivers."""
        for pos, src in enumerate(self._arc_src_ids):
            tick = self._delivered(pos, k if src == LEADER_ID else k - 1)
            if tick is None:
                continue
            use[pos] = True
            if src == LEADER_ID:
                stamps[pos], hops[pos] = self.time_of(tick), -1
            elif src in self._local:
                stamp, hop = self._own_announcements[tick]
                stamps[pos], hops[pos] = stamp[self._local[src]], hop[self._local[src]]
            else:
                sample = self._samples[src][tick]
                stamps[pos], hops[pos] = sample.stamp, sample.hops

    def announce(self, live: np.ndarray) -> List[Sample]:
        """
        Compute every hosted agent's announcement of this tick from the previous tick's.

        Parameters
        ----------
        live : ndarray of bool, shape (n_arcs,)
            The full link state now (every arc of the topology, in its order).

        Returns
        -------
        list of Sample
            The hosted agents' samples of this tick with their announcements, to publish.

        """
        k = self.tick
        live_e = self._view(live).live_e
        stamps, hops, use = self._announce_inputs(k)
        use &= live_e
        self.stamp, self.hops = announce(self.time_of(k), self._zero_pin, self._dst[use],
                                         stamps[use], hops[use], self.spec.max_age)
        if self._delivery is not None:
            # Hosted agents' announcements, for the arcs inside the group the model acts on.
            self._own_announcements[k] = (self.stamp.copy(), self.hops.copy())
            while len(self._own_announcements) > self.spec.history_ticks:
                self._own_announcements.popitem(last=False)
        self._ann_tick = k
        return self.own_samples()

    def _control_inputs(self, k: int, x_k: np.ndarray, y_k: np.ndarray) -> _ControlInputs:
        """
        Return the samples the coupling of tick ``k`` can use, per arc and per agent.

        Hosted in-neighbours give their tick-``k`` states and announcements, outside ones
        their newest usable samples, time-aligned (``x_j(t_m) - x_i(t_m) + x_i(t_k)``), the
        leader its newest usable sample to each pin, aligned likewise.
        """
        m = self.spec.size
        # Positional: this runs on every tick, and keywords cost more than the tuple.
        inputs = _ControlInputs(self._rows0.copy(), self._bool0.copy(), self._stamps0.copy(),
                                self._hops0.copy(), np.zeros(y_k.shape),
                                np.zeros(m, dtype=bool), np.zeros(m, dtype=np.int64), [])
        if self._delivery is not None:
            self._delivered_control_inputs(k, x_k, y_k, inputs)
            return inputs
        history = self._history
        rows, avail, src_stamp, age, y_ref, has_ref, ref_age, _ = inputs
        if self._hosted_pos.size:
            pos = self._hosted_pos
            rows[pos] = x_k[self._hosted_src]
            avail[pos] = True
            src_stamp[pos] = self.stamp[self._hosted_src]
        samples = self._samples
        for src, pos in self._outside_pos.items():
            tick, s = self._newest(samples[src], k)
            if s is None:
                continue
            if tick == k:
                rows[pos] = s.x
            else:
                dst = self._outside[src][1]
                rows[pos] = s.x - history[tick][dst] + x_k[dst]
                age[pos] = k - tick
            avail[pos] = True
            src_stamp[pos] = s.stamp
        output = self.spec.design.output
        for i in self._leader_arcs:
            tick, y0 = self._newest(self._leader[i], k)
            if tick is None:
                continue
            has_ref[i] = True
            if tick == k:
                y_ref[i] = y0
            else:
                ref_age[i] = k - tick
                y_ref[i] = y0 - output(history[tick][i]) + y_k[i]
        return inputs

    def _delivered_control_inputs(self, k: int, x_k: np.ndarray, y_k: np.ndarray,
                                  inputs: _ControlInputs) -> None:
        """Fill :meth:`_control_inputs`' arrays arc by arc from what the model delivers."""
        history = self._history
        output = self.spec.design.output
        for pos, src in enumerate(self._arc_src_ids):
            dst = self._arc_dst_rows[pos]
            tick = self._delivered(pos, k)
            inputs.picked.append(tick)
            if tick is None:
                continue
            if src == LEADER_ID:
                if inputs.has_ref[dst]:
                    continue  # an agent's first leader arc decides (one per pin)
                y0 = self._leader[dst][tick]
                inputs.y_ref[dst] = y0 if tick == k else \
                    y0 - output(history[tick][dst]) + y_k[dst]
                inputs.has_ref[dst], inputs.ref_age[dst] = True, k - tick
                continue
            if src in self._local:
                x_src = history[tick][self._local[src]]
                stamp = self._own_announcements[tick][0][self._local[src]]
            else:
                sample = self._samples[src][tick]
                x_src, stamp = sample.x, sample.stamp
            inputs.rows[pos] = x_src if tick == k else x_src - history[tick][dst] + x_k[dst]
            inputs.avail[pos], inputs.src_stamp[pos], inputs.age[pos] = True, stamp, k - tick

    def _late(self, k: int, view: _LinkView, inputs: _ControlInputs, missing: np.ndarray,
              aged: bool) -> np.ndarray:
        """
        Per hosted agent: whether a live input was not current at tick ``k``.

        Used late or absent; with a delivery model, older than the model delivers or absent
        though delivered (what the model delivers late is on time).
        """
        dst, pin_view = self._dst, view.pinned
        if self._delivery is not None:
            late = np.zeros(self.spec.size, dtype=bool)
            max_delay = self.spec.max_delay_ticks
            for pos, used in enumerate(inputs.picked):
                if not view.live_e[pos]:
                    continue
                ideal = self._delivery.ideal(self._arc_ids[pos], k, max_delay)
                if ideal is not None and (used is None or used < ideal):
                    late[self._arc_dst_rows[pos]] = True
        elif aged:
            late = pin_view & (~inputs.has_ref | (inputs.ref_age > 0))
            late[dst[missing | (view.nbr_live & (inputs.age > 0))]] = True
        else:
            late = pin_view & ~inputs.has_ref
            if np.count_nonzero(missing):
                late[dst[missing]] = True
        return late

    def _couple(self, view: _LinkView, k: int) -> _Coupling:
        """Return what :meth:`control` computes at tick ``k`` before it integrates."""
        spec = self.spec
        design = spec.design
        x_k = self._history[k]
        y_k = design.output(x_k)
        inputs = self._control_inputs(k, x_k, y_k)
        rows, avail, src_stamp, age, y_ref, has_ref, ref_age, _ = inputs
        dst = self._dst
        nbr_live = view.nbr_live
        present = nbr_live & avail
        reachable = np.isfinite(self.stamp)
        if spec.protocol == 'plain':
            used = present
        elif spec.protocol == 'hybrid':
            # An unreachable receiver keeps every arc, a reachable one those from reachable.
            used = present & (~reachable[dst] | np.isfinite(src_stamp))
        else:  # ntm: both ends reachable
            used = present & reachable[dst] & np.isfinite(src_stamp)
        pinned = view.pinned & has_ref
        missing = nbr_live & ~avail
        aged = bool(np.count_nonzero(age) or np.count_nonzero(ref_age))
        zeta = coupling_error(y_k, design.output(rows), dst, used.astype(float), y_ref,
                              pinned.astype(float))
        total, rate = coupling_gain(spec.gain_law, zeta, design.omega_weight, self._kappa,
                                    self.gamma, spec.gain_cap)
        late = self._late(k, view, inputs, missing, aged)
        return _Coupling(x_k, zeta, total, rate, inputs, present, used, missing, pinned,
                         reachable, late, aged)

    def gains(self, live: np.ndarray) -> np.ndarray:
        """
        Return the total gains :meth:`control` would apply now, per hosted agent; no change.

        Parameters
        ----------
        live : ndarray of bool, shape (n_arcs,)
            The full link state now, as :meth:`control` takes it.

        Returns
        -------
        ndarray, shape (M,)
            ``kappa`` (fixed law) or the capped ``gamma + omega`` (adaptive) of this tick.

        """
        return self._couple(self._view(live), self.tick).total

    def _integrate(self, x_k: np.ndarray, zeta: np.ndarray, total: np.ndarray,
                   rate: np.ndarray) -> None:
        """Integrate one period with the input held; adapt the gains; mark diverged agents."""
        spec = self.spec
        cap = spec.gain_cap
        # The held input's effect on the derivative, as the simulator applies it.
        if self.external:
            # The plant is another node's: its state of the next tick comes as a message
            # (set_plant_states); until then the held one stands.
            x_next = self.x
        else:
            v = total[:, None] * (zeta @ self._injection_t)
            with np.errstate(over='ignore', invalid='ignore'):
                x_next = plant_hold(self._a_t, spec.plant.nonlinearity, x_k, v,
                                    spec.control_period, spec.substeps)
        finite = np.isfinite(x_next).all(axis=1)
        if np.count_nonzero(finite) == spec.size:
            self.x = x_next
            if spec.gain_law == 'adaptive':
                self.gamma = advance_gamma(self.gamma, rate, spec.control_period, cap)
        else:
            # Keep a diverged agent's last finite state; the node reports it.
            self.x = np.where(finite[:, None], x_next, self.x)
            self.diverged |= ~finite
            if spec.gain_law == 'adaptive':
                self.gamma = np.where(finite, advance_gamma(
                    self.gamma, rate, spec.control_period, cap), self.gamma)

    def control(self, live: np.ndarray) -> GroupTickResult:
        """
        Compute every ``u`` from this tick's samples, integrate one period, advance the tick.

        Hosted in-neighbours contribute their tick-``k`` states and announcements (call
        :meth:`announce` first); outside ones their newest usable samples, time-aligned;
        neighbours without a usable sample are left out, never guessed.
        """
        k = self.tick
        x_k, zeta, total, rate, inputs, present, used, missing, pinned, reachable, late, \
            aged = self._couple(self._view(live), k)
        u = control_input(total, self.spec.design.calK, zeta)
        self._integrate(x_k, zeta, total, rate)
        self.controlled_ticks += 1
        self.late_ticks += late
        if aged:
            # Ages are 0 in a tick where every input was current (lockstep): nothing to do.
            oldest = np.where(pinned, inputs.ref_age, 0)
            np.maximum.at(oldest, self._dst[present], inputs.age[present])
            self.max_used_age = np.maximum(self.max_used_age, oldest)
        self._advance_to(k + 1)
        return GroupTickResult(tick=k, u=u, gain=total, reachable=reachable, pinned=pinned,
                               late=late, arc_dst=self._dst, arc_used=used,
                               arc_missing=missing)

    def _advance_to(self, tick: int) -> None:
        self.tick = tick
        self._history[tick] = self.x.copy()
        while len(self._history) > self.spec.history_ticks:
            self._history.popitem(last=False)

    def skip_to(self, tick: int) -> int:
        """
        Move every plant to ``tick`` with no input; return the number of ticks skipped.

        For a group that fell behind the shared clock (descheduled, stopped, overloaded):
        replaying the missed ticks would couple through samples older than the gain cap
        allows, so the missed interval is integrated open loop period by period (the plant
        does not wait for its controller, and an expired command is no command); an agent
        whose state stops being finite keeps its last finite one and is marked diverged.
        The announcements are void until the next :meth:`announce`; the gains do not adapt.
        """
        tick = int(tick)
        if tick <= self.tick:
            return 0
        spec = self.spec
        skipped = tick - self.tick
        x = self.x.copy()
        going = np.ones(spec.size, dtype=bool)
        with np.errstate(over='ignore', invalid='ignore'):
            for _ in range(0 if self.external else skipped):
                if not going.any():
                    break
                x_next = rk4_hold(spec.plant.rhs, x[going], spec.control_period,
                                  spec.substeps)
                ok = np.all(np.isfinite(x_next), axis=1)
                rows = np.flatnonzero(going)
                x[rows[ok]] = x_next[ok]
                self.diverged[rows[~ok]] = True
                going[rows[~ok]] = False
        self.x = x
        self.stamp = np.full(spec.size, NO_STAMP)
        self.hops = np.full(spec.size, UNREACHABLE_HOPS, dtype=np.int64)
        self._ann_tick = None
        self.skipped_ticks += skipped
        self._history = OrderedDict()
        self._advance_to(tick)
        return skipped

    def statistics(self, index: int) -> Dict[str, object]:
        """Return hosted agent ``index``'s counters, keyed as a follower's statistics file."""
        return {'agent_id': self.spec.agent_ids[index], 'tick': self.tick,
                'rejected': dict(self.rejected[index]),
                'diverged': bool(self.diverged[index]),
                'controlled_ticks': self.controlled_ticks,
                'late_ticks': int(self.late_ticks[index]),
                'skipped_ticks': self.skipped_ticks,
                'max_used_age_ticks': int(self.max_used_age[index])}
