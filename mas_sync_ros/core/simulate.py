"""
Centralized reference simulation of the whole network.

Two modes write one trace format (:mod:`mas_sync_ros.core.tracefile`).

``continuous``
    The paper's ideal: the links are piecewise constant between switching instants; on each
    interval reachability is the exact centralized answer and the closed loop (with the
    adaptive gain as an ODE state) is integrated with ``solve_ivp``
    (:data:`CONTINUOUS_METHOD`) from one switching instant to the next.

``sampled``
    What the distributed nodes do, tick by tick.  **The sampled contract** (the ROS nodes
    reproduce it exactly; a lockstep distributed run is checked against it):

    At tick ``k``, time ``t_k = k h`` (``h`` the control period):

    1. the link state is the schedule's state at ``t_k`` (events at ``t <= t_k`` applied);
    2. every agent samples its state ``x_i(t_k)``; the leader samples ``x0(t_k)``;
    3. agent ``i`` announces ``a_i[k] = announce(t_k, pin link up at t_k,
       {a_j[k-1] : arc j -> i up at t_k})`` (:func:`~mas_sync_ros.core.reachability.announce`;
       ``a_j[-1]`` is "none"), so reachability advances one hop per tick;
    4. ``l_i[k]`` is "``a_i[k]`` has a stamp"; ``beta_ij[k] = alpha_ij(t_k) l_i[k] l_j[k]``
       (``ntm``), ``alpha_ij(t_k)`` (``plain``), or ``alpha_ij(t_k)`` where ``l_i[k] = 0``
       and ``alpha_ij(t_k) l_j[k]`` where ``l_i[k] = 1`` (``hybrid``); ``iota_i[k]`` = pin
       link up at ``t_k``;
    5. ``xi_i[k]`` uses the *tick-k* samples of self, neighbours and leader (time-aligned:
       a difference of same-time samples has no bias from the reference's motion);
    6. ``gain_i[k] = kappa_i`` (fixed) or ``min(gamma_i[k] + omega_i[k], cap_i)`` (adaptive);
       ``u_i[k] = gain_i[k] calK xi_i[k]``;
    7. ``u_i[k]`` is held over ``[t_k, t_{k+1})``; each plant is integrated with ``substeps``
       classical RK4 steps; ``gamma_i[k+1] = min(gamma_i[k] + h omega_i[k], cap_i)``.

    **Observers** (a scenario with ``observer.C``, Sec. 5.2): ``x_i`` is agent ``i``'s
    estimate of ``x0``, and the coupling compares outputs: ``zeta_i[k] = C xi_i[k]`` (eq.
    do22; the pinned agents receive ``y0 = C x0``, never ``x0``), ``omega_i = ||K zeta_i||_P^2``
    and the estimate moves by ``gain_i[k] calK zeta_i[k]`` held over the period (eq. do21).
    Everything else, reachability included, is the same contract.

The simulator integrates the leader ``x0`` and the tracking errors ``e_i = x_i - x0``
(error dynamics with ``f(x0 + e) - f(x0)`` computed without cancellation), never the
difference of two huge absolute states.  RK4 stages are linear in the right-hand side, so
this is the same discretization as integrating each ``x_i`` on its own, as a node does.
"""

from __future__ import annotations

import time
from typing import Callable, Iterator, Optional, Tuple

import numpy as np

from .control import advance_gamma, coupling_error, coupling_gain
from .design import resolve_gain_cap, scenario_design
from .errors import ScenarioError
from .gains import GainDesign
from .graph import mapped_weights, reachable
from .integrate import rk4_hold
from .links import LinkSchedule
from .reachability import announce, is_reachable, NO_STAMP, ReachabilityConfig
from .reachability import TIME_TOLERANCE_S, UNREACHABLE_HOPS
from .results import (DIVERGENCE_LIMIT, Progress, ProgressCallback,
                      ReachabilityTimes, Recorder, SimulationResult)
from .scenario import Scenario
from .simulate_faults import simulate_sampled_with_faults

#: ``solve_ivp`` method of the continuous mode.  Not LSODA: scipy 1.17.1's LSODA keeps each
#: call's work arrays for good (one call per link segment), 235 MB per paper_manipulators_30
#: run, so a study of many runs in one process grew to ~11 GB (check_claims.py).  DOP853
#: agrees with it to 1.8e-6 relative over the packaged scenarios x {ntm, plain} x {fixed,
#: adaptive} and ran them in 57 s against 75 s.
CONTINUOUS_METHOD = 'DOP853'
#: Up to this many agents the continuous mode's coupling ``xi = G e`` is a dense matrix
#: product (N = 30: one (30, 30) x (30, 4) product per right-hand side), beyond it a sparse one.
DENSE_COUPLING_MAX_AGENTS = 256


def simulate(scenario: Scenario, seed: int = 1, schedule: Optional[LinkSchedule] = None,
             progress: Optional[ProgressCallback] = None,
             max_steps: Optional[float] = None) -> SimulationResult:
    """
    Run a scenario in its configured mode.

    Parameters
    ----------
    scenario : Scenario
        What to run (its ``simulation.mode`` selects the mode).
    seed : int
        Seeds the link process and the followers' initial states.
    schedule : LinkSchedule, optional
        Replay this schedule instead of drawing one.
    progress : callable, optional
        Called as ``progress(t, horizon)`` about every tenth of the horizon.
    max_steps : float, optional
        Most steps the continuous mode's solver may take (its step count is not known in
        advance, unlike the sampled mode's ticks): beyond, a ScenarioError.

    """
    sim = scenario.simulation
    if schedule is None:
        schedule = scenario.link_schedule(seed)
    elif schedule.known_until + TIME_TOLERANCE_S < sim.horizon:
        raise ScenarioError(f'links: the replayed schedule is known until '
                            f'{schedule.known_until:g} s only, shorter than the horizon '
                            f'({sim.horizon:g} s)')
    if schedule.n_arcs != scenario.topology.n_arcs or not np.array_equal(
            schedule.arcs, scenario.topology.arcs):
        raise ScenarioError('links: the replayed schedule was made for another topology')
    design = scenario_design(scenario)
    cap, g_crit = resolve_gain_cap(scenario, design, sim.mode)
    start = time.perf_counter()
    if scenario.faults.active:  # message loss and delay: the receivers' code (core/faults.py)
        if sim.mode != 'sampled':
            raise ScenarioError('faults: message loss and delay act on samples; '
                                'simulation.mode continuous has none (use sampled)')
        result = simulate_sampled_with_faults(scenario, seed, schedule, design, cap,
                                              progress)
    elif sim.mode == 'sampled':
        result = _simulate_sampled(scenario, seed, schedule, design, cap, progress)
    else:
        result = _simulate_continuous(scenario, seed, schedule, design, cap, progress,
                                      max_steps)
    result.wall_time_s = time.perf_counter() - start
    result.zoh_critical_gain = g_crit
    return result


def _initial(scenario: Scenario, seed: int):
    x0 = scenario.initial.leader.copy()
    xs = scenario.initial.follower_states(scenario.n_agents, seed)
    return x0, xs - x0[None, :]


class _LinkCursor:
    """
    The links over the ticks: events applied in time order, not the state re-derived.

    What a state means (centralized reachability, the pins and the agent arcs that are up)
    is derived again only when an event changed it.
    """

    def __init__(self, topo, schedule: LinkSchedule) -> None:
        self.topo, self.schedule = topo, schedule
        self.live = schedule.initial_up.copy()
        self.ev = 0
        self.leader_arc = topo.is_leader_arc
        self.agent_src0 = np.maximum(topo.src, 1) - 1  # leader arcs masked out below
        self.dst0 = topo.dst - 1
        self.true_l: Optional[np.ndarray] = None

    def advance(self, t: float) -> None:
        """Apply the link events up to ``t`` [s]; derive what the state means if it changed."""
        schedule = self.schedule
        changed = self.true_l is None
        n_ev = len(schedule.times)
        while self.ev < n_ev and schedule.times[self.ev] <= t + TIME_TOLERANCE_S:
            self.live[schedule.arc[self.ev]] = schedule.up[self.ev]
            self.ev += 1
            changed = True
        if changed:
            live = self.live
            self.true_l = reachable(self.topo, live)
            self.pin_live = np.zeros(self.topo.n_agents, dtype=bool)
            self.pin_live[self.dst0[live & self.leader_arc]] = True
            heard = live & ~self.leader_arc
            self.heard_src, self.heard_dst = self.agent_src0[heard], self.dst0[heard]


def _held_input_step(plant, x0: np.ndarray, e: np.ndarray, u_b: np.ndarray, h: float,
                     substeps: int) -> np.ndarray:
    """Integrate the leader and the errors over one period with ``u_b`` held: ``[x0, e]``."""
    a_t = plant.A.T
    # The plant's vectorized functions, called directly in the hot loop (shapes are right).
    f_leader = plant.f
    f_error = plant.f_diff if plant.f_diff is not None else plant.nonlinearity_diff

    def rhs(y: np.ndarray) -> np.ndarray:
        dy = y @ a_t
        dy[:1] += f_leader(y[:1])
        dy[1:] += f_error(y[0], y[1:]) + u_b
        return dy

    with np.errstate(over='ignore', invalid='ignore'):
        return rk4_hold(rhs, np.vstack([x0[None, :], e]), h, substeps)


def _simulate_sampled(scenario: Scenario, seed: int, schedule: LinkSchedule,
                      design: GainDesign, cap: Optional[np.ndarray],
                      progress: Optional[ProgressCallback]) -> SimulationResult:
    sim, ctl, topo, plant = scenario.simulation, scenario.control, scenario.topology, \
        scenario.plant
    n_agents, h = topo.n_agents, sim.control_period
    n_ticks = int(round(sim.horizon / h))
    record_every = int(round(sim.record_period / h))
    max_age = ReachabilityConfig.for_hops(scenario.max_hops(), h).max_age
    x0, e = _initial(scenario, seed)
    gamma = np.full(n_agents, ctl.gamma0)
    if cap is not None:
        gamma = np.minimum(gamma, cap)
    kappa = np.full(n_agents, ctl.kappa)
    stamps = np.full(n_agents, NO_STAMP)
    hops = np.full(n_agents, UNREACHABLE_HOPS, dtype=np.int64)
    # The coupling compares zeta = xi (followers) or zeta = C xi (observers, eq. do22);
    # gain x zeta enters the error dynamics through B calK or calK.
    inj_t, w_omega = design.injection(plant.B).T, design.omega_weight
    zeros_ref = np.zeros(plant.n)
    links = _LinkCursor(topo, schedule)
    src0, dst0 = links.agent_src0, links.dst0
    rec = Recorder()
    reach = ReachabilityTimes(n_agents)
    report = Progress(progress, sim.horizon)
    diverged_at = None

    for k in range(n_ticks + 1):
        t = k * h
        links.advance(t)
        stamps, hops = announce(t, links.pin_live, links.heard_dst, stamps[links.heard_src],
                                hops[links.heard_src], max_age)
        ell = is_reachable(stamps)
        weights, iota = mapped_weights(topo, links.live, ell, ctl.protocol)
        zeta = design.output(coupling_error(e, e[src0], dst0, weights, zeros_ref, iota))
        total, rate = coupling_gain(ctl.gain, zeta, w_omega, kappa, gamma, cap)

        if k % record_every == 0:
            rec.add(t, x0, e, total, ell, links.true_l)
        if k == n_ticks:
            break
        reach.add(links.true_l, ell)
        y = _held_input_step(plant, x0, e, total[:, None] * (zeta @ inj_t), h, sim.substeps)
        if not np.all(np.isfinite(y)) or np.abs(y[1:]).max() > DIVERGENCE_LIMIT:
            diverged_at = t + h
            break
        x0, e = y[0], y[1:]
        if ctl.gain == 'adaptive':
            gamma = advance_gamma(gamma, rate, h, cap)
        report.reached(t + h)

    arrays = rec.arrays()
    dt_total = float(arrays['t'][-1]) if diverged_at is not None else n_ticks * h
    return SimulationResult(
        scenario=scenario, seed=seed, mode='sampled', schedule=schedule, design=design,
        gain_cap=cap, final_gamma=gamma if ctl.gain == 'adaptive' else kappa,
        **reach.result_fields(h), wall_time_s=0.0,
        extra={'ticks': n_ticks, 'max_age_s': max_age, 'horizon_s': dt_total,
               'diverged_at_s': diverged_at}, **arrays)


def coupling_matrix(n_agents: int, edge_src: np.ndarray, edge_dst: np.ndarray,
                    weights: np.ndarray, iota: np.ndarray):
    """
    Return the linear map ``xi = G e`` of :func:`~mas_sync_ros.core.control.coupling_error`.

    With the leader's sample at 0 (error coordinates), ``xi_i = sum_j beta_ij (e_j - e_i) -
    iota_i e_i``, so ``G = W - diag(W 1 + iota)`` with ``W[i, j] = beta_ij``.

    Parameters
    ----------
    n_agents : int
        Number of agents ``N``.
    edge_src, edge_dst : ndarray of int, shape (E,)
        Sending and receiving agent (``0..N-1``) of each arc (leader arcs: any, weight 0).
    weights : ndarray, shape (E,)
        ``beta_ij`` of each arc.
    iota : ndarray, shape (N,)
        Pin weights.

    Returns
    -------
    ndarray or scipy.sparse.csr_matrix, shape (N, N)
        Dense up to :data:`DENSE_COUPLING_MAX_AGENTS` agents, sparse beyond.

    """
    used = np.asarray(weights, dtype=float) != 0.0
    w, src, dst = np.asarray(weights, dtype=float)[used], edge_src[used], edge_dst[used]
    diag = -(np.bincount(dst, weights=w, minlength=n_agents) + np.asarray(iota, dtype=float))
    if n_agents <= DENSE_COUPLING_MAX_AGENTS:
        g = np.zeros((n_agents, n_agents))
        np.add.at(g, (dst, src), w)
        g[np.arange(n_agents), np.arange(n_agents)] += diag
        return g
    from scipy.sparse import csr_matrix  # lazy, as solve_ivp: the continuous mode's only
    idx = np.arange(n_agents)
    return csr_matrix((np.concatenate([w, diag]), (np.concatenate([dst, idx]),
                                                   np.concatenate([src, idx]))),
                      shape=(n_agents, n_agents))


def coupling_segments(scenario: Scenario, schedule: LinkSchedule
                      ) -> Iterator[Tuple[float, float, np.ndarray, np.ndarray, np.ndarray]]:
    """
    Yield the intervals over which the continuous closed loop is one ODE.

    The link segments of ``schedule`` over the horizon, each with its centralized
    reachability and mapped weights, consecutive ones merged where these are the same: a link
    event that changes none of them (under ``ntm`` an arc into an unreachable agent, 929 of
    the 1671 segments of paper_manipulators_30 with seed 1) does not restart the solver.

    Yields
    ------
    tuple
        ``(t_start [s], t_end [s], reachable (N,) bool, weights (E,), iota (N,))``.

    """
    topo, protocol = scenario.topology, scenario.control.protocol
    held = None
    for t0, t1, live in schedule.segments(scenario.simulation.horizon):
        ell = reachable(topo, live)
        weights, iota = mapped_weights(topo, live, ell, protocol)
        if held is not None and np.array_equal(held[2], ell) and np.array_equal(
                held[3], weights) and np.array_equal(held[4], iota):
            held[1] = t1
            continue
        if held is not None:
            yield tuple(held)
        held = [t0, t1, ell, weights, iota]
    if held is not None:
        yield tuple(held)


class _ContinuousLoop:
    """
    The continuous closed loop as one state vector ``[x0, e, gamma]``: its parts, its rhs.

    ``gamma`` is constant under the fixed law; the step-size control's error norm is taken
    over the whole vector.
    """

    def __init__(self, scenario: Scenario, design: GainDesign,
                 cap: Optional[np.ndarray]) -> None:
        ctl, topo, plant = scenario.control, scenario.topology, scenario.plant
        self.n_agents, self.n = topo.n_agents, plant.n
        self.n_err = self.n_agents * self.n
        self.design, self.cap = design, cap
        self.kappa = np.full(self.n_agents, ctl.kappa)
        self.agent_src0 = np.maximum(topo.src, 1) - 1
        self.dst0 = topo.dst - 1
        self.inj_t, self.w_omega = design.injection(plant.B).T, design.omega_weight
        self.a_t = plant.A.T
        self.adaptive = ctl.gain == 'adaptive'
        # The plant's vectorized functions, called directly (shapes are right), as sampled.
        self.f_leader = plant.f
        self.f_error = plant.f_diff if plant.f_diff is not None else plant.nonlinearity_diff

    def unpack(self, yv: np.ndarray):
        """Return ``(x0, e, gamma)`` of a state vector (views)."""
        n, n_err = self.n, self.n_err
        return yv[:n], yv[n:n + n_err].reshape(self.n_agents, n), yv[n + n_err:]

    def gains(self, zeta: np.ndarray, gr: np.ndarray):
        """Return the total gains and the adaptation rate (None under the fixed law)."""
        if not self.adaptive:
            return self.kappa, None
        return coupling_gain('adaptive', zeta, self.w_omega, self.kappa, gr, self.cap)

    def coupling(self, weights: np.ndarray, iota: np.ndarray):
        """Return the coupling matrix of a segment's weights (:func:`coupling_matrix`)."""
        return coupling_matrix(self.n_agents, self.agent_src0, self.dst0, weights, iota)

    def rhs(self, g_mat) -> Callable[[float, np.ndarray], np.ndarray]:
        """Return the right-hand side of the loop over a segment of coupling ``g_mat``."""
        n, n_err, cap, design = self.n, self.n_err, self.cap, self.design
        a_t, inj_t, f_leader, f_error = self.a_t, self.inj_t, self.f_leader, self.f_error
        unpack, gains = self.unpack, self.gains

        def rhs(_t: float, yv: np.ndarray) -> np.ndarray:
            xr, er, gr = unpack(yv)
            zeta = design.output(g_mat @ er)
            total, rate = gains(zeta, gr)
            dy = np.empty_like(yv)
            dy[:n] = xr @ a_t + f_leader(xr[None, :])[0]
            dy[n:n + n_err] = (er @ a_t + f_error(xr, er)
                               + total[:, None] * (zeta @ inj_t)).ravel()
            if rate is None:
                dy[n + n_err:] = 0.0
            elif cap is not None:  # anti-windup, as advance_gamma in sampled mode
                dy[n + n_err:] = np.where(gr >= cap, 0.0, rate)
            else:
                dy[n + n_err:] = rate
            return dy
        return rhs

    def total_gains(self, g_mat, yv: np.ndarray) -> np.ndarray:
        """Return the total gains at state ``yv`` under coupling ``g_mat``."""
        _, er, gr = self.unpack(yv)
        return self.gains(self.design.output(g_mat @ er), gr)[0]


class _Records:
    """The record times of a continuous run and the next one due."""

    def __init__(self, sim) -> None:
        self.n_rec = int(round(sim.horizon / sim.record_period))
        self.times = np.arange(self.n_rec + 1) * sim.record_period
        self.next = 0

    def due_before(self, t: float) -> bool:
        """Whether a record is due before ``t`` [s]."""
        return self.next <= self.n_rec and self.times[self.next] < t


def _solve_segment(method, rhs, record, t0: float, t1: float, y: np.ndarray, records: _Records,
                   sim, max_steps: Optional[float], steps: int):
    """
    Solve one segment from ``y`` at ``t0`` to ``t1``, recording on the way.

    Returns the solver and the steps taken so far (``steps`` included); a run past
    ``max_steps`` is refused (ScenarioError).
    """
    with np.errstate(over='ignore', invalid='ignore'):
        solver = method(rhs, t0, y, t1, rtol=sim.rtol, atol=sim.atol)
        while solver.status == 'running':
            steps += 1
            if max_steps is not None and steps > max_steps:
                raise ScenarioError(
                    f'cost: the continuous solver took more than {max_steps:.3g} steps by '
                    f't = {solver.t:.6g} of {sim.horizon:g} s (a stiff loop: a large gain or '
                    'tight tolerances?); simulation.mode sampled, or --allow-cost')
            solver.step()
            if solver.status == 'failed':
                break
            # Records inside this step, from its dense output (built only when needed).
            if records.due_before(min(solver.t, t1 - TIME_TOLERANCE_S)):
                dense = solver.dense_output()
                while records.due_before(min(solver.t, t1 - TIME_TOLERANCE_S)):
                    record(records.times[records.next], dense(records.times[records.next]))
                    records.next += 1
    return solver, steps


def _simulate_continuous(scenario: Scenario, seed: int, schedule: LinkSchedule,
                         design: GainDesign, cap: Optional[np.ndarray],
                         progress: Optional[ProgressCallback],
                         max_steps: Optional[float] = None) -> SimulationResult:
    import scipy.integrate  # lazy: only the continuous mode needs scipy here
    method = getattr(scipy.integrate, CONTINUOUS_METHOD)
    sim, ctl, topo = scenario.simulation, scenario.control, scenario.topology
    loop = _ContinuousLoop(scenario, design, cap)
    n_agents = loop.n_agents
    x0, e = _initial(scenario, seed)
    records = _Records(sim)
    rec = Recorder()
    acc_true = np.zeros(n_agents)
    unreachable_sum = 0.0
    y = np.concatenate([x0, e.ravel(), np.full(n_agents, ctl.gamma0)])
    report = Progress(progress, sim.horizon)
    steps = 0
    diverged_at = None

    for t0, t1, ell, weights, iota in coupling_segments(scenario, schedule):
        acc_true += ell * (t1 - t0)
        unreachable_sum += (n_agents - int(ell.sum())) * (t1 - t0)
        g_mat = loop.coupling(weights, iota)

        def record(tr: float, yr: np.ndarray, g_mat=g_mat, ell=ell) -> None:
            xr, er, _ = loop.unpack(yr)
            rec.add(tr, xr, er, loop.total_gains(g_mat, yr), ell, ell)

        while records.due_before(t0 - TIME_TOLERANCE_S):
            records.next += 1
        while records.next <= records.n_rec and records.times[records.next] <= t0:
            record(records.times[records.next], y)
            records.next += 1
        solver, steps = _solve_segment(method, loop.rhs(g_mat), record, t0, t1, y, records,
                                       sim, max_steps, steps)
        if solver.status == 'failed' or \
                np.abs(solver.y[loop.n:loop.n + loop.n_err]).max() > DIVERGENCE_LIMIT:
            diverged_at = t0
            break
        # The state at the interval's end is the solver's last step, not a dense evaluation.
        y = solver.y
        report.reached(t1)

    # Final record at the horizon (or where it diverged), with the links as they are then.
    t_end = sim.horizon if diverged_at is None else diverged_at
    live = schedule.state_at(t_end)
    ell = reachable(topo, live)
    weights, iota = mapped_weights(topo, live, ell, ctl.protocol)
    xr, er, gr = loop.unpack(y)
    if diverged_at is None and records.next <= records.n_rec:
        rec.add(records.times[records.n_rec], xr, er,
                loop.total_gains(loop.coupling(weights, iota), y), ell, ell)
    arrays = rec.arrays()
    return SimulationResult(
        scenario=scenario, seed=seed, mode='continuous', schedule=schedule, design=design,
        gain_cap=cap, final_gamma=gr.copy() if loop.adaptive else loop.kappa,
        true_reachable_time=acc_true, believed_reachable_time=acc_true.copy(),
        false_reachable_time=np.zeros(n_agents), false_unreachable_time=np.zeros(n_agents),
        unreachable_time_integral=unreachable_sum, wall_time_s=0.0,
        extra={'horizon_s': t_end, 'diverged_at_s': diverged_at}, **arrays)
