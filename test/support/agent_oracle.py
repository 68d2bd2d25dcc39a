"""
An independent oracle of one follower's side of the sampled contract, for the tests.

:class:`AgentCore` is one follower written sample by sample and arc by arc, with none of
:class:`~mas_sync_ros.core.group.GroupCore`'s vectorization, caching or in-memory hand-over:
dicts of held samples, a loop over the in-arcs, one receiver.  Beside the sampled simulation
(which only knows lockstep) it is what the grouped core is checked against where inputs are
late, absent, rejected or skipped (``test_group.py``).  Both call the core's arithmetic
(:func:`~mas_sync_ros.core.reachability.announce`,
:func:`~mas_sync_ros.core.control.coupling_error`, ``coupling_gain``, ``control_input``,
``advance_gamma``, :func:`~mas_sync_ros.core.integrate.rk4_hold`); what the oracle checks is
which samples a receiver uses, how they are aligned, and what it counts.

Samples are *time-aligned*: the coupling term of neighbour ``j`` is ``x_j(t_m) - x_i(t_m)``
for the tick ``m`` of ``j``'s newest usable sample, using the agent's own history.  A sample
is usable at tick ``k`` only if it is at most ``max_delay_ticks`` (``D``) ticks old; an
older one counts as absent, like a broken link.  Every tick at which a live input was not
current (used late, or absent) is counted in :attr:`AgentCore.late_ticks`; an agent behind
the clock skips ahead open loop (:meth:`AgentCore.skip_to`).
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Dict, Optional, Tuple, Union

from mas_sync_ros.core.agent import CATCH_UP_TICKS, HISTORY_TICKS, Sample, TickResult
from mas_sync_ros.core.control import advance_gamma, control_input, coupling_error
from mas_sync_ros.core.control import coupling_gain
from mas_sync_ros.core.design import sampled_design
from mas_sync_ros.core.gains import GainDesign, ObserverDesign
from mas_sync_ros.core.integrate import rk4_hold
from mas_sync_ros.core.plants import Plant
from mas_sync_ros.core.reachability import announce, NO_STAMP, ReachabilityConfig
from mas_sync_ros.core.reachability import TIME_TOLERANCE_S, UNREACHABLE_HOPS
from mas_sync_ros.core.scenario import Scenario
import numpy as np


@dataclass(frozen=True, eq=False)
class AgentSpec:
    """Everything one follower needs to know, derived once from the scenario."""

    agent_id: int
    plant: Plant
    design: Union[GainDesign, ObserverDesign]
    gain_law: str
    protocol: str
    kappa: float
    gamma0: float
    gain_cap: Optional[float]
    control_period: float
    substeps: int
    max_age: float
    in_arcs: Tuple[int, ...]
    in_src: Tuple[int, ...]
    history_ticks: int = HISTORY_TICKS
    #: Oldest usable sample, in ticks behind the current one (see the module docstring).
    max_delay_ticks: int = 0

    @property
    def is_observer(self) -> bool:
        """Whether this agent is a local observer (its state is an estimate of ``x0``)."""
        return isinstance(self.design, ObserverDesign)

    @property
    def skip_lag_ticks(self) -> int:
        """Largest lag behind the clock that is replayed rather than skipped, [ticks]."""
        return self.max_delay_ticks + CATCH_UP_TICKS

    @property
    def leader_dim(self) -> int:
        """Length of a leader sample: ``n`` (state ``x0``) or ``p`` (output ``y0 = C x0``)."""
        return self.design.output_dim(self.plant.n)

    @staticmethod
    def from_scenario(scenario: Scenario, agent_id: int) -> 'AgentSpec':
        """
        Build agent ``agent_id``'s spec from a scenario in sampled mode.

        Raises
        ------
        ValueError
            If ``agent_id`` is not in ``1..N``.

        """
        n = scenario.n_agents
        if not 1 <= agent_id <= n:
            raise ValueError(f'agent_id {agent_id} is outside 1..{n}')
        sim, ctl, topo = scenario.simulation, scenario.control, scenario.topology
        # From the design cache when it holds this design (no scipy import), else computed.
        design, cap, _ = sampled_design(scenario)
        arcs = topo.in_arcs(agent_id)
        return AgentSpec(
            agent_id=agent_id, plant=scenario.plant, design=design, gain_law=ctl.gain,
            protocol=ctl.protocol, kappa=ctl.kappa, gamma0=ctl.gamma0,
            gain_cap=None if cap is None else float(cap[agent_id - 1]),
            control_period=sim.control_period, substeps=sim.substeps,
            max_age=ReachabilityConfig.for_hops(scenario.max_hops(), sim.control_period).max_age,
            in_arcs=tuple(int(a) for a in arcs),
            in_src=tuple(int(topo.src[a]) for a in arcs),
            max_delay_ticks=int(sim.max_delay_ticks))


class AgentCore:
    """
    One follower: its plant state, gain, announcements and received samples.

    Parameters
    ----------
    spec : AgentSpec
        The agent's configuration.
    x_init : ndarray, shape (n,)
        State at tick 0.

    """

    def __init__(self, spec: AgentSpec, x_init: np.ndarray) -> None:
        x_init = np.asarray(x_init, dtype=float)
        if x_init.shape != (spec.plant.n,) or not np.all(np.isfinite(x_init)):
            raise ValueError(f'x_init must be {spec.plant.n} finite numbers')
        self.spec = spec
        self.tick = 0
        self.x = x_init.copy()
        cap = spec.gain_cap
        self.gamma = min(spec.gamma0, cap) if cap is not None else spec.gamma0
        self.stamp = NO_STAMP
        self.hops = UNREACHABLE_HOPS
        self.rejected: Counter = Counter()
        self.diverged = False
        #: Ticks integrated by :meth:`control`, and of them those with a late or absent input.
        self.controlled_ticks = 0
        self.late_ticks = 0
        #: Ticks passed over by :meth:`skip_to` (the agent was too far behind the clock).
        self.skipped_ticks = 0
        #: Largest age of a sample the coupling used, [ticks].
        self.max_used_age = 0
        self._history: 'OrderedDict[int, np.ndarray]' = OrderedDict({0: self.x.copy()})
        self._samples: Dict[int, 'OrderedDict[int, Sample]'] = {
            src: OrderedDict() for src in set(spec.in_src) if src != 0}
        self._leader: 'OrderedDict[int, np.ndarray]' = OrderedDict()
        self._src = np.array(spec.in_src, dtype=np.int64)
        # gain x zeta moves the state through this (B calK, or calK for an observer).
        self._injection_t = spec.design.injection(spec.plant.B).T

    # --- inputs -------------------------------------------------------------------------

    def time_of(self, tick: int) -> float:
        """Time of a tick, [s]."""
        return tick * self.spec.control_period

    def _check_values(self, x: np.ndarray, n: Optional[int] = None) -> Optional[str]:
        if x.shape != (self.spec.plant.n if n is None else n,):
            return 'wrong_length'
        if not np.all(np.isfinite(x)):
            return 'non_finite'
        return None

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    def offer_sample(self, src: int, sample: Sample,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """
        Take a neighbour's sample; return None if accepted, else the rejection reason.

        Rejected: a sender that is not an in-neighbour, a wrong-sized or non-finite state, a
        NaN or future announcement stamp, a tick older than the newest one held from that
        sender, or a tick beyond ``newest_allowed`` (default: the next tick; a node passes the
        shared clock's tick + 1, since a neighbour may run ahead in a realtime run).
        """
        if src not in self._samples:
            return self._reject('unknown_sender')
        x = np.asarray(sample.x, dtype=float)
        bad = self._check_values(x)
        if bad:
            return self._reject(bad)
        stamp = float(sample.stamp)
        if np.isnan(stamp) or stamp == np.inf or \
                stamp > self.time_of(sample.tick) + TIME_TOLERANCE_S:
            return self._reject('bad_announcement')
        held = self._samples[src]
        if held and sample.tick < next(reversed(held)):
            return self._reject('stale')
        limit = self.tick + 1 if newest_allowed is None else max(newest_allowed, self.tick + 1)
        if sample.tick > limit:
            return self._reject('future')
        held[sample.tick] = Sample(int(sample.tick), x.copy(), stamp, int(sample.hops))
        while len(held) > self.spec.history_ticks:
            held.popitem(last=False)
        return None

    def offer_leader(self, tick: int, x0: np.ndarray,
                     newest_allowed: Optional[int] = None) -> Optional[str]:
        """
        Take a leader sample (only pinned agents should receive them).

        ``x0`` is the leader's state, or its output ``y0 = C x0`` for an observer
        (:attr:`AgentSpec.leader_dim` values).
        """
        if 0 not in self.spec.in_src:
            return self._reject('unknown_sender')
        x0 = np.asarray(x0, dtype=float)
        bad = self._check_values(x0, self.spec.leader_dim)
        if bad:
            return self._reject(bad)
        if self._leader and tick < next(reversed(self._leader)):
            return self._reject('stale')
        limit = self.tick + 1 if newest_allowed is None else max(newest_allowed, self.tick + 1)
        if tick > limit:
            return self._reject('future')
        self._leader[int(tick)] = x0.copy()
        while len(self._leader) > self.spec.history_ticks:
            self._leader.popitem(last=False)
        return None

    def join_at(self, tick: int) -> None:
        """
        Start (or restart) at ``tick`` of a run already under way, keeping the current state.

        A follower that was restarted lost its state; it rejoins with its initial state at
        the clock's current tick rather than replaying the ticks it missed.
        """
        self.tick = int(tick)
        self._history = OrderedDict({self.tick: self.x.copy()})

    def has_sample(self, src: int, tick: int) -> bool:
        """Whether neighbour ``src``'s sample of ``tick`` has been received."""
        return tick in self._samples.get(src, {})

    def has_leader_sample(self, tick: int) -> bool:
        """Whether the leader's sample of ``tick`` has been received."""
        return tick in self._leader

    # --- the tick -----------------------------------------------------------------------

    def _newest(self, held: 'OrderedDict', upto: int):
        """
        Newest usable entry: tick in ``upto - D .. upto``, alignable with the own history.

        ``D`` is ``spec.max_delay_ticks``; anything older is absent (see the module docstring).
        """
        oldest = upto - self.spec.max_delay_ticks
        for tick in reversed(held):
            if tick < oldest:
                break
            if tick <= upto and tick in self._history:
                return tick, held[tick]
        return None, None

    def own_sample(self) -> Sample:
        """Return the sample to publish at the current tick (after :meth:`announce`)."""
        return Sample(self.tick, self.x.copy(), self.stamp, self.hops)

    def announce(self, live_in: np.ndarray) -> Sample:
        """
        Compute this tick's announcement from the neighbours' previous-tick ones.

        Parameters
        ----------
        live_in : ndarray of bool, shape (len(spec.in_arcs),)
            Which of the agent's incoming arcs are up now (from the link state).

        Returns
        -------
        Sample
            The own sample of this tick with its announcement, to publish.

        """
        live_in = np.asarray(live_in, dtype=bool)
        k = self.tick
        now = self.time_of(k)
        stamps, hops = [], []
        for up, src in zip(live_in, self.spec.in_src):
            if not up:
                continue
            if src == 0:
                # The leader as an in-neighbour announcing its own sample time with hops -1:
                # a pin is then "reachable" only while its leader data is fresh, and in a
                # lockstep run (sample of this tick) this is exactly the simulator's live pin.
                tick, _ = self._newest(self._leader, k)
                if tick is not None:
                    stamps.append(self.time_of(tick))
                    hops.append(-1)
                continue
            tick, s = self._newest(self._samples[src], k - 1)
            if s is not None:
                stamps.append(s.stamp)
                hops.append(s.hops)
        st, hp = announce(now, np.array([False]), np.zeros(len(stamps), dtype=np.int64),
                          np.array(stamps, dtype=float), np.array(hops, dtype=np.int64),
                          self.spec.max_age)
        self.stamp, self.hops = float(st[0]), int(hp[0])
        return self.own_sample()

    def control(self, live_in: np.ndarray) -> TickResult:
        """
        Compute ``u`` from this tick's samples, integrate one period, advance the tick.

        Neighbours without a usable sample (none received, link down, or too old to align)
        are left out: missing data means "not available", never a guess.  The coupling
        compares the design's outputs (the state itself, or ``C x`` for an observer).
        """
        spec = self.spec
        design = spec.design
        live_in = np.asarray(live_in, dtype=bool)
        k = self.tick
        ell = np.isfinite(self.stamp)
        x_k = self._history[k]
        y_k = design.output(x_k)
        src_rows, weights, used, missing = [], [], 0, 0
        pinned, y_ref, late, oldest = False, np.zeros_like(y_k), False, k
        for up, src in zip(live_in, spec.in_src):
            if not up:
                continue
            if src == 0:
                tick, y0 = self._newest(self._leader, k)
                late = late or tick != k
                if tick is not None:
                    pinned = True
                    oldest = min(oldest, tick)
                    y_ref = y0 if tick == k else y0 - design.output(self._history[tick]) + y_k
                continue
            tick, s = self._newest(self._samples[src], k)
            late = late or tick != k
            if s is None:
                missing += 1
                continue
            oldest = min(oldest, tick)
            w = 1.0 if spec.protocol == 'plain' or (spec.protocol == 'hybrid' and not ell) \
                else float(ell and np.isfinite(s.stamp))
            row = s.x if tick == k else s.x - self._history[tick] + x_k
            src_rows.append(design.output(row))
            weights.append(w)
            used += int(w > 0)
        y_src = np.array(src_rows, dtype=float).reshape(-1, len(y_k))
        zeta = coupling_error(y_k[None, :], y_src, np.zeros(len(src_rows), dtype=np.int64),
                              np.array(weights), y_ref, np.array([float(pinned)]))
        cap = None if spec.gain_cap is None else np.array([spec.gain_cap])
        total, rate = coupling_gain(spec.gain_law, zeta, design.omega_weight,
                                    np.array([spec.kappa]), np.array([self.gamma]), cap)
        u = control_input(total, design.calK, zeta)
        # The held input's effect on the derivative, as the simulator applies it.
        v = total[:, None] * (zeta @ self._injection_t)

        def rhs(y: np.ndarray) -> np.ndarray:
            return spec.plant.rhs(y) + v

        with np.errstate(over='ignore', invalid='ignore'):
            x_next = rk4_hold(rhs, x_k[None, :], spec.control_period, spec.substeps)[0]
        if np.all(np.isfinite(x_next)):
            self.x = x_next
            if spec.gain_law == 'adaptive':
                self.gamma = float(advance_gamma(np.array([self.gamma]), rate,
                                                 spec.control_period, cap)[0])
        else:
            self.diverged = True  # keep the last finite state; the node reports it
        self.controlled_ticks += 1
        self.late_ticks += int(late)
        self.max_used_age = max(self.max_used_age, k - oldest)
        self._advance_to(k + 1)
        return TickResult(tick=k, u=u[0], gain=float(total[0]), reachable=bool(ell),
                          neighbours_used=used, neighbours_missing=missing, pinned=pinned,
                          late=late)

    def _advance_to(self, tick: int) -> None:
        self.tick = tick
        self._history[tick] = self.x.copy()
        while len(self._history) > self.spec.history_ticks:
            self._history.popitem(last=False)

    def skip_to(self, tick: int) -> int:
        """
        Move the plant to ``tick`` with no input; return the number of ticks skipped.

        For an agent that fell behind the shared clock (descheduled, stopped, overloaded):
        replaying the missed ticks would couple through samples older than the gain cap
        allows, so the missed interval is integrated open loop (the plant does not wait for
        its controller, and an expired command is no command), period by period with the
        arithmetic of :meth:`control`.  The announcement is void until the next
        :meth:`announce`, and the gain does not adapt while skipped.
        """
        tick = int(tick)
        if tick <= self.tick:
            return 0
        spec = self.spec
        skipped = tick - self.tick
        x = self.x[None, :]
        with np.errstate(over='ignore', invalid='ignore'):
            for _ in range(skipped):
                x_next = rk4_hold(spec.plant.rhs, x, spec.control_period, spec.substeps)
                if not np.all(np.isfinite(x_next)):
                    self.diverged = True
                    break
                x = x_next
        self.x = x[0].copy()
        self.stamp, self.hops = NO_STAMP, UNREACHABLE_HOPS
        self.skipped_ticks += skipped
        self._history = OrderedDict()
        self._advance_to(tick)
        return skipped
