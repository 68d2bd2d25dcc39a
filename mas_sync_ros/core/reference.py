"""
A lockstep run against what the core computes: the sampled simulation of the same links.

A lockstep distributed run follows the sampled contract of :mod:`mas_sync_ros.core.simulate`
exactly, so the states its agents record equal those of the sampled simulation of the same
scenario, seed and link schedule (the run's ``links.json``) to rounding, and so does every
agent's believed reachability.  Anything else (a link state a follower never received, a
sample used from the wrong tick, a node whose arithmetic differs) is a run that must not
pass as clean: :func:`reference_check` measures it, and
:func:`~mas_sync_ros.core.metrics.degradation` turns a difference into a reason.

The tracking errors ``e_i = x_i - x0`` are compared (the leader's state too, as
``x0``), each component to :data:`REFERENCE_TOLERANCE` times ``max(1, |x0|)``: an agent's
state is about as large as the leader's, and its rounding scales with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Mapping, Union

import numpy as np

from .links import LinkSchedule
from .results import SimulationResult
from .scenario import Scenario
from .simulate import simulate
from .tracefile import LINKS_FILE, read_trace, trace_path

#: Largest difference of a recorded state from the reference, relative to ``max(1, |x0|)``.
#: Lockstep runs measured 4e-15 at 300 agents; a lost link state 0.889.
REFERENCE_TOLERANCE = 1e-9
#: Record times of a run and of the simulation are the same when this close, [s].
TIME_MATCH_S = 1e-9


def compare_to_reference(trace: Mapping[str, Any], result: SimulationResult,
                         tolerance: float = REFERENCE_TOLERANCE) -> Dict[str, Any]:
    """
    Compare a run's trace with the sampled simulation of the same scenario, seed and links.

    Parameters
    ----------
    trace : mapping
        :func:`~mas_sync_ros.core.tracefile.read_trace` of the run.
    result : SimulationResult
        The reference (:func:`~mas_sync_ros.core.simulate.simulate`, sampled mode).
    tolerance : float
        Largest accepted difference, relative to ``max(1, |x0|)``.

    Returns
    -------
    dict
        ``equal``, ``records`` (record times compared), ``agent_records`` (agent-records
        compared; missing ones are left out), ``max_difference`` (relative, as compared),
        ``agent`` and ``t_s`` where it is largest (agent 0: the leader), ``differing_agents``
        (agents with any difference beyond the tolerance), ``believed_mismatches``
        (agent-records whose believed reachability differs), ``tolerance``.

    """
    t_run = np.asarray(trace['t'], dtype=float)
    t_ref = np.asarray(result.t, dtype=float)
    n_agents = result.e.shape[1]
    ia, ib = [], []
    for i, t in enumerate(t_run):
        j = int(np.searchsorted(t_ref, t - TIME_MATCH_S))
        if j < len(t_ref) and abs(t_ref[j] - t) <= TIME_MATCH_S:
            ia.append(i)
            ib.append(j)
    ia, ib = np.array(ia, dtype=np.int64), np.array(ib, dtype=np.int64)
    # Trace columns: agent 0 is the leader; a run whose last agents never reported is short.
    e_run = np.full((len(ia), n_agents + 1, result.e.shape[2]), np.nan)
    believed_run = np.full((len(ia), n_agents + 1), np.nan)
    cols = min(n_agents + 1, np.asarray(trace['e']).shape[1])
    e_run[:, :cols] = np.asarray(trace['e'])[ia, :cols]
    believed_run[:, :cols] = np.asarray(trace['reachable'])[ia, :cols]
    x0_run = np.asarray(trace['x'])[ia, 0]
    x0_ref = result.x0[ib]
    scale = np.maximum(1.0, np.linalg.norm(x0_ref, axis=1))
    # Per record and agent (0: the leader's state), the largest component difference.
    diff = np.empty((len(ia), n_agents + 1))
    diff[:, 0] = np.abs(x0_run - x0_ref).max(axis=1, initial=0.0) / scale
    diff[:, 1:] = np.abs(e_run[:, 1:] - result.e[ib]).max(axis=2, initial=0.0) / scale[:, None]
    reported = ~np.isnan(diff)
    reported[:, 0] = ~np.isnan(x0_run).any(axis=1)
    worst = np.where(reported, diff, -np.inf)
    believed = believed_run[:, 1:]
    mismatched = ~np.isnan(believed) & ((believed > 0.5) != result.believed[ib])
    out: Dict[str, Any] = {
        'records': int(len(ia)), 'agent_records': int(reported[:, 1:].sum()),
        'max_difference': None, 'agent': None, 't_s': None, 'differing_agents': 0,
        'believed_mismatches': int(mismatched.sum()), 'tolerance': float(tolerance)}
    if worst.size and np.isfinite(worst).any():
        r, a = np.unravel_index(int(np.argmax(worst)), worst.shape)
        out.update(max_difference=float(worst[r, a]), agent=int(a), t_s=float(t_run[ia[r]]),
                   differing_agents=int((worst[:, 1:] > tolerance).any(axis=0).sum()))
    out['equal'] = bool(out['records'] > 0 and out['max_difference'] is not None
                        and out['max_difference'] <= tolerance
                        and out['believed_mismatches'] == 0)
    return out


def reference_check(run_dir: Union[str, Path], scenario: Scenario, seed: int,
                    tolerance: float = REFERENCE_TOLERANCE) -> Dict[str, Any]:
    """
    Compare a lockstep run directory with the sampled simulation of its links.

    Parameters
    ----------
    run_dir : str or Path
        Holds the run's trace and ``links.json``.
    scenario : Scenario
        The scenario as the run's nodes loaded it, in sampled mode.
    seed : int
        The run's seed (initial states; the links come from ``links.json``).
    tolerance : float
        See :func:`compare_to_reference`.

    Returns
    -------
    dict
        :func:`compare_to_reference`'s figures, or ``equal`` False and ``error`` (why no
        comparison could be made).

    """
    if scenario.simulation.mode != 'sampled':
        raise ValueError('reference_check: the reference is the sampled simulation')
    run_dir = Path(run_dir)
    try:
        schedule = LinkSchedule.load(run_dir / LINKS_FILE, scenario.topology)
        trace = read_trace(trace_path(run_dir), scenario.n_agents)
    except (OSError, ValueError) as exc:
        return {'equal': False, 'error': f'cannot read the run: {exc}'}
    if not len(trace['t']):
        return {'equal': False, 'error': 'the trace has no record'}
    try:
        result = simulate(scenario, seed=seed, schedule=schedule)
    except ValueError as exc:  # a links.json of another topology or a shorter horizon
        return {'equal': False, 'error': f'cannot simulate the run: {exc}'}
    return compare_to_reference(trace, result, tolerance)
