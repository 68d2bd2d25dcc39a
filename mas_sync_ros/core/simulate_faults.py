"""
The sampled simulation with message loss and delay (core/faults.py switched on).

The receivers' side of the fault model lives in :class:`~mas_sync_ros.core.group.GroupCore`
only, so the simulator runs the whole network as one ``GroupCore`` of all ``N`` agents
beside a :class:`~mas_sync_ros.core.agent.LeaderCore`, in lockstep: at every tick the link
state, the leader's sample, one ``announce`` and one ``control``, exactly what a lockstep
distributed run does in however many processes (a group of all 30 agents equals the vector
simulator to 1e-12 without faults: test_group.py).  The trace is the simulator's: errors
``x_i - x0`` of the absolute states, as the monitor of a distributed run computes them.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .agent import LeaderCore
from .gains import GainDesign
from .graph import reachable
from .group import GroupCore
from .links import LinkSchedule
from .results import (DIVERGENCE_LIMIT, Progress, ProgressCallback,
                      ReachabilityTimes, Recorder, SimulationResult)
from .scenario import Scenario


def simulate_sampled_with_faults(scenario: Scenario, seed: int, schedule: LinkSchedule,
                                 design: GainDesign, cap: Optional[np.ndarray],
                                 progress: Optional[ProgressCallback]) -> SimulationResult:
    """
    Run a sampled scenario whose ``faults`` are switched on.

    Parameters
    ----------
    scenario : Scenario
        What to run (``simulation.mode`` sampled, ``faults.active``).
    seed : int
        Seeds the links, the initial states and the fault model.
    schedule : LinkSchedule
        The link schedule.
    design : GainDesign
        The scenario's design (as :func:`~mas_sync_ros.core.simulate.simulate` made it).
    cap : ndarray or None
        The per-agent gain cap (as :func:`~mas_sync_ros.core.simulate.simulate` resolved it).
    progress : callable, optional
        Called as ``progress(t, horizon)`` about every tenth of the horizon.

    Returns
    -------
    SimulationResult
        As the sampled mode's; ``extra['faults']`` holds the model's settings.

    """
    sim, topo = scenario.simulation, scenario.topology
    n_agents, h = topo.n_agents, sim.control_period
    n_ticks = int(round(sim.horizon / h))
    record_every = int(round(sim.record_period / h))
    core = GroupCore.from_scenario(scenario, range(1, n_agents + 1), seed)
    leader = LeaderCore(scenario.plant, scenario.initial.leader, h, sim.substeps,
                        scenario.observer_c)
    rec = Recorder()
    reach = ReachabilityTimes(n_agents)
    report = Progress(progress, sim.horizon)
    diverged_at = None
    for k in range(n_ticks + 1):
        t = k * h
        live = schedule.state_at(t)
        true_l = reachable(topo, live)
        if core.spec.pinned_ids:
            core.offer_leader(k, leader.output())
        core.announce(live)
        ell = np.isfinite(core.stamp)
        if k == n_ticks:  # the final tick's gains, not applied
            rec.add(t, leader.x, core.x - leader.x, core.gains(live), ell, true_l)
            break
        record = k % record_every == 0
        e_k = core.x - leader.x if record else None  # control moves core.x to tick k + 1
        res = core.control(live)
        if record:
            rec.add(t, leader.x, e_k, res.gain, ell, true_l)
        reach.add(true_l, ell)
        leader.step()
        if core.diverged.any() or not np.all(np.isfinite(leader.x)) or \
                np.abs(core.x - leader.x).max() > DIVERGENCE_LIMIT:
            diverged_at = t + h
            break
        report.reached(t + h)
    arrays = rec.arrays()
    faults = scenario.faults
    return SimulationResult(
        scenario=scenario, seed=seed, mode='sampled', schedule=schedule,
        design=design, gain_cap=cap,
        final_gamma=core.gamma.copy() if scenario.control.gain == 'adaptive'
        else np.full(n_agents, scenario.control.kappa),
        **reach.result_fields(h), wall_time_s=0.0,
        extra={'ticks': n_ticks, 'max_age_s': core.spec.max_age,
               'horizon_s': float(arrays['t'][-1]) if diverged_at is not None else n_ticks * h,
               'diverged_at_s': diverged_at,
               'faults': {'loss': faults.loss, 'delay_ticks': faults.delay_ticks}}, **arrays)
