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
from typing import Iterator, Optional, Tuple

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
from .results import (DIVERGENCE_LIMIT, PROGRESS_FRACTION, ProgressCallback,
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
    leader_arc = topo.is_leader_arc
    agent_src0 = np.maximum(topo.src, 1) - 1  # leader arcs masked out below
    dst0 = topo.dst - 1
    a_t = plant.A.T
    # The coupling compares zeta = xi (followers) or zeta = C xi (observers, eq. do22);
    # gain x zeta enters the error dynamics through B calK or calK.
    inj_t, w_omega = design.injection(plant.B).T, design.omega_weight
    # The plant's vectorized functions, called directly in the hot loop (shapes are right).
    f_leader = plant.f
    f_error = plant.f_diff if plant.f_diff is not None else plant.nonlinearity_diff
    zeros_ref = np.zeros(plant.n)

    # Link cursor: apply events in time order instead of re-deriving the state every tick.
    live = schedule.initial_up.copy()
    ev = 0
    n_ev = len(schedule.times)
    true_l = None
    rec = Recorder()
    reach = ReachabilityTimes(n_agents)
    next_progress = PROGRESS_FRACTION * sim.horizon
    diverged_at = None

    for k in range(n_ticks + 1):
        t = k * h
        changed = true_l is None
        while ev < n_ev and schedule.times[ev] <= t + TIME_TOLERANCE_S:
            live[schedule.arc[ev]] = schedule.up[ev]
            ev += 1
            changed = True
        if changed:
            true_l = reachable(topo, live)
            pin_live = np.zeros(n_agents, dtype=bool)
            pin_live[dst0[live & leader_arc]] = True
            heard = live & ~leader_arc
            heard_src, heard_dst = agent_src0[heard], dst0[heard]
        stamps, hops = announce(t, pin_live, heard_dst, stamps[heard_src], hops[heard_src],
                                max_age)
        ell = is_reachable(stamps)
        weights, iota = mapped_weights(topo, live, ell, ctl.protocol)
        zeta = design.output(coupling_error(e, e[agent_src0], dst0, weights, zeros_ref, iota))
        total, rate = coupling_gain(ctl.gain, zeta, w_omega, kappa, gamma, cap)

        if k % record_every == 0:
            rec.add(t, x0, e, total, ell, true_l)
        if k == n_ticks:
            break
        reach.add(true_l, ell)

        u_b = total[:, None] * (zeta @ inj_t)

        def rhs(y: np.ndarray) -> np.ndarray:
            dy = y @ a_t
            dy[:1] += f_leader(y[:1])
            dy[1:] += f_error(y[0], y[1:]) + u_b
            return dy

        with np.errstate(over='ignore', invalid='ignore'):
            y = rk4_hold(rhs, np.vstack([x0[None, :], e]), h, sim.substeps)
        if not np.all(np.isfinite(y)) or np.abs(y[1:]).max() > DIVERGENCE_LIMIT:
            diverged_at = t + h
            break
        x0, e = y[0], y[1:]
        if ctl.gain == 'adaptive':
            gamma = advance_gamma(gamma, rate, h, cap)
        if progress is not None and t + h >= next_progress - TIME_TOLERANCE_S:
            progress(t + h, sim.horizon)
            next_progress += PROGRESS_FRACTION * sim.horizon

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


def _simulate_continuous(scenario: Scenario, seed: int, schedule: LinkSchedule,
                         design: GainDesign, cap: Optional[np.ndarray],
                         progress: Optional[ProgressCallback],
                         max_steps: Optional[float] = None) -> SimulationResult:
    import scipy.integrate  # lazy: only the continuous mode needs scipy here
    method = getattr(scipy.integrate, CONTINUOUS_METHOD)
    sim, ctl, topo, plant = scenario.simulation, scenario.control, scenario.topology, \
        scenario.plant
    n_agents, n = topo.n_agents, plant.n
    n_err = n_agents * n
    x0, e = _initial(scenario, seed)
    gamma = np.full(n_agents, ctl.gamma0)
    kappa = np.full(n_agents, ctl.kappa)
    agent_src0 = np.maximum(topo.src, 1) - 1
    dst0 = topo.dst - 1
    inj_t, w_omega = design.injection(plant.B).T, design.omega_weight  # as in sampled mode
    a_t = plant.A.T
    adaptive = ctl.gain == 'adaptive'
    # The plant's vectorized functions, called directly (shapes are right), as in sampled mode.
    f_leader = plant.f
    f_error = plant.f_diff if plant.f_diff is not None else plant.nonlinearity_diff
    n_rec = int(round(sim.horizon / sim.record_period))
    rec_times = np.arange(n_rec + 1) * sim.record_period
    rec = Recorder()
    acc_true = np.zeros(n_agents)
    unreachable_sum = 0.0
    # One state vector [x0, e, gamma] (gamma constant under the fixed law): the step-size
    # control's error norm is taken over all of it.
    y = np.concatenate([x0, e.ravel(), gamma])
    next_progress = PROGRESS_FRACTION * sim.horizon
    ri = 0
    steps = 0
    diverged_at = None

    def unpack(yv: np.ndarray):
        return yv[:n], yv[n:n + n_err].reshape(n_agents, n), yv[n + n_err:]

    def gains(zeta: np.ndarray, gr: np.ndarray):
        if not adaptive:
            return kappa, None
        return coupling_gain('adaptive', zeta, w_omega, kappa, gr, cap)

    for t0, t1, ell, weights, iota in coupling_segments(scenario, schedule):
        acc_true += ell * (t1 - t0)
        unreachable_sum += (n_agents - int(ell.sum())) * (t1 - t0)
        g_mat = coupling_matrix(n_agents, agent_src0, dst0, weights, iota)

        def rhs(_t: float, yv: np.ndarray, g_mat=g_mat) -> np.ndarray:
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

        def record(tr: float, yr: np.ndarray) -> None:
            xr, er, gr = unpack(yr)
            total, _ = gains(design.output(g_mat @ er), gr)
            rec.add(tr, xr, er, total, ell, ell)

        while ri <= n_rec and rec_times[ri] < t0 - TIME_TOLERANCE_S:
            ri += 1
        while ri <= n_rec and rec_times[ri] <= t0:
            record(rec_times[ri], y)
            ri += 1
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
                if ri <= n_rec and rec_times[ri] < min(solver.t, t1 - TIME_TOLERANCE_S):
                    dense = solver.dense_output()
                    while ri <= n_rec and rec_times[ri] < min(solver.t,
                                                              t1 - TIME_TOLERANCE_S):
                        record(rec_times[ri], dense(rec_times[ri]))
                        ri += 1
        if solver.status == 'failed' or np.abs(solver.y[n:n + n_err]).max() > DIVERGENCE_LIMIT:
            diverged_at = t0
            break
        # The state at the interval's end is the solver's last step, not a dense evaluation.
        y = solver.y
        if progress is not None and t1 >= next_progress - TIME_TOLERANCE_S:
            progress(t1, sim.horizon)
            while next_progress <= t1 + TIME_TOLERANCE_S:
                next_progress += PROGRESS_FRACTION * sim.horizon

    # Final record at the horizon (or where it diverged), with the links as they are then.
    t_end = sim.horizon if diverged_at is None else diverged_at
    live = schedule.state_at(t_end)
    ell = reachable(topo, live)
    weights, iota = mapped_weights(topo, live, ell, ctl.protocol)
    xr, er, gr = unpack(y)
    g_mat = coupling_matrix(n_agents, agent_src0, dst0, weights, iota)
    total, _ = gains(design.output(g_mat @ er), gr)
    if diverged_at is None and ri <= n_rec:
        rec.add(rec_times[n_rec], xr, er, total, ell, ell)
    arrays = rec.arrays()
    return SimulationResult(
        scenario=scenario, seed=seed, mode='continuous', schedule=schedule, design=design,
        gain_cap=cap, final_gamma=gr.copy() if adaptive else kappa,
        true_reachable_time=acc_true, believed_reachable_time=acc_true.copy(),
        false_reachable_time=np.zeros(n_agents), false_unreachable_time=np.zeros(n_agents),
        unreachable_time_integral=unreachable_sum, wall_time_s=0.0,
        extra={'horizon_s': t_end, 'diverged_at_s': diverged_at}, **arrays)
