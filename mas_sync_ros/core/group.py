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
:class:`~mas_sync_ros.core.delivered.InputDelivery` the core is made with: message loss and
delay (:class:`~mas_sync_ros.core.faults.FaultModel`) act there, inside a group too
(core/delivered.py).  What comes in is checked and counted by core/intake.py.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Dict, List, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from .agent import Sample
from .control import advance_gamma, control_input, coupling_error, coupling_gain
from .delivered import DeliveredInputs, InputDelivery
from .faults import FaultModel
from .graph import LEADER as LEADER_ID
from .groupspec import GroupSpec, GroupTickResult
from .intake import SampleIntake
from .integrate import plant_hold, rk4_hold
from .linkview import LinkView, LinkViews
from .reachability import announce, NO_STAMP, UNREACHABLE_HOPS
from .scenario import Scenario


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
        self.diverged = np.zeros(m, dtype=bool)
        #: Ticks integrated by :meth:`control` (all agents alike), and per agent those with a
        #: late or absent input.
        self.controlled_ticks = 0
        self.late_ticks = np.zeros(m, dtype=np.int64)
        #: Ticks passed over by :meth:`skip_to`.
        self.skipped_ticks = 0
        #: Largest age of a sample the coupling used, per agent, [ticks].
        self.max_used_age = np.zeros(m, dtype=np.int64)
        self.history: 'OrderedDict[int, np.ndarray]' = OrderedDict({0: self.x.copy()})
        # Tick of the announcements in self.stamp / self.hops (None: void, e.g. after a skip).
        self._ann_tick: Optional[int] = None
        self._local = {a: i for i, a in enumerate(spec.agent_ids)}
        self._index_arcs()
        #: The samples taken in and the inputs rejected (counts per hosted agent).
        self.intake = SampleIntake(spec, self._local, self._receivers, list(self._leader_arcs))
        self.rejected = self.intake.rejected
        self.rejected_unattributed = self.intake.rejected_unattributed
        self._samples = self.intake.samples
        self._leader = self.intake.leader
        # gain x zeta moves the state through this (B calK, or calK for an observer).
        self._injection_t = spec.design.injection(spec.plant.B).T
        self._a_t = spec.plant.A.T
        self._zero_pin = np.zeros(m, dtype=bool)
        # What a link state means for the group's arcs (core/linkview.py), once per state.
        self._view = LinkViews(spec.arc_index, self._nbr, self._dst, m, self._outside,
                               self._leader_arcs).view
        # The inputs a delivery model gives (core/delivered.py); None: the newest usable one.
        self._delivered = (None if delivery is None
                           else DeliveredInputs(spec, self.intake, delivery))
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
        self.history[self.tick] = self.x.copy()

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
        """Count a rejected input for its receivers: :meth:`SampleIntake.count_rejection`."""
        return self.intake.count_rejection(src, reason, agents)

    def _limit(self, newest_allowed: Optional[int]) -> int:
        return self.tick + 1 if newest_allowed is None else max(newest_allowed, self.tick + 1)

    def offer_sample(self, src: int, sample: Sample,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """
        Take an outside agent's sample; return None if accepted, else the rejection reason.

        ``newest_allowed``: the newest tick taken (default: the next tick; a node passes the
        shared clock's tick + 1, since a neighbour may run ahead in a realtime run); the
        checks are :meth:`SampleIntake.offer_sample`'s.
        """
        return self.intake.offer_sample(src, sample, self._limit(newest_allowed))

    def offer_leader(self, tick: int, x0: np.ndarray, agents: Optional[Sequence[int]] = None,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """Take a leader sample for the pinned hosted agents: :meth:`SampleIntake.offer_leader`."""
        return self.intake.offer_leader(tick, x0, agents, self._limit(newest_allowed))

    def join_at(self, tick: int) -> None:
        """Start (or restart) at ``tick`` of a run under way, keeping the current states."""
        self.tick = int(tick)
        self.history = OrderedDict({self.tick: self.x.copy()})
        self._ann_tick = None

    def has_sample(self, src: int, tick: int) -> bool:
        """Whether outside agent ``src``'s sample of ``tick`` has been received."""
        return tick in self._samples.get(src, {})

    def has_leader_sample(self, tick: int, agent_id: Optional[int] = None) -> bool:
        """Whether the leader's sample of ``tick`` is in for ``agent_id`` (default: all pins)."""
        if agent_id is not None:
            return tick in self._leader.get(self._local.get(agent_id, -1), {})
        return all(tick in held for held in self._leader.values())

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
            if tick <= upto and tick in self.history:
                return tick, held[tick]
        return None, None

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
        if self._delivered is not None:
            self._delivered.announce_inputs(k, self.history, stamps, hops, use)
            return stamps, hops, use
        if self._hosted_pos.size and self._ann_tick == k - 1 and (k - 1) in self.history:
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
        if self._delivered is not None:
            self._delivered.keep_announcements(k, self.stamp, self.hops)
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
        if self._delivered is not None:
            self._delivered.control_inputs(k, self.history, x_k, y_k, inputs)
            return inputs
        history = self.history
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

    def _late(self, k: int, view: LinkView, inputs: _ControlInputs, missing: np.ndarray,
              aged: bool) -> np.ndarray:
        """
        Per hosted agent: whether a live input was not current at tick ``k``.

        Used late or absent; with a delivery model, older than the model delivers or absent
        though delivered (what the model delivers late is on time).
        """
        dst, pin_view = self._dst, view.pinned
        if self._delivered is not None:
            late = self._delivered.late(k, view.live_e, inputs.picked)
        elif aged:
            late = pin_view & (~inputs.has_ref | (inputs.ref_age > 0))
            late[dst[missing | (view.nbr_live & (inputs.age > 0))]] = True
        else:
            late = pin_view & ~inputs.has_ref
            if np.count_nonzero(missing):
                late[dst[missing]] = True
        return late

    def _couple(self, view: LinkView, k: int) -> _Coupling:
        """Return what :meth:`control` computes at tick ``k`` before it integrates."""
        spec = self.spec
        design = spec.design
        x_k = self.history[k]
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
        self.history[tick] = self.x.copy()
        while len(self.history) > self.spec.history_ticks:
            self.history.popitem(last=False)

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
        self.history = OrderedDict()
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
