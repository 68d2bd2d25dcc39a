"""
A lockstep run against what the core computes: the sampled simulation of the same links.

A lockstep distributed run follows the sampled contract of :mod:`mas_sync_ros.core.simulate`
exactly, so the states its agents record equal those of the sampled simulation of the same
scenario, seed and link schedule (the run's ``links.json``) to rounding, and so does every
agent's believed reachability.  Anything else (a link state a follower never received, a
sample used from the wrong tick, a node whose arithmetic differs) is a run that must not
pass as clean: :func:`reference_check` measures it, and
:func:`~mas_sync_ros.core.metrics.degradation` turns a difference into a reason.

The measure is the project's one (:func:`~mas_sync_ros.core.difference.error_difference`,
the relative error difference ``|e_a - e_b| / max(1, |x0|)``, the leader's state too), to
:data:`REFERENCE_TOLERANCE`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, Mapping, Union

import numpy as np

from .difference import (common_records, DIFFERENCE_FORMULA, DIFFERENCE_NAME,
                         error_difference, largest)
from .links import LinkSchedule
from .results import SimulationResult
from .scenario import Scenario
from .simulate import simulate
from .tracefile import LINKS_FILE, read_trace, trace_path

#: Largest relative error difference of a run from the reference (dimensionless).
#: Lockstep runs measured 4e-15 at 300 agents; a lost link state 0.889.
REFERENCE_TOLERANCE = 1e-9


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
        Largest accepted relative error difference (dimensionless).

    Returns
    -------
    dict
        ``equal``, ``measure`` and ``formula`` (the measure's name and formula),
        ``records`` (record times compared), ``agent_records`` (agent-records compared;
        missing ones are left out), ``max_difference`` (the largest relative error
        difference), ``agent`` and ``t_s`` where it is largest (agent 0: the leader),
        ``differing_agents`` (agents with any difference beyond the tolerance),
        ``believed_mismatches`` (agent-records whose believed reachability differs),
        ``tolerance``.

    """
    t_run = np.asarray(trace['t'], dtype=float)
    ia, ib = common_records(t_run, result.t)
    n_agents = result.e.shape[1]
    # Trace columns: agent 0 is the leader; a run whose last agents never reported is short.
    e_run = np.full((len(ia), n_agents + 1, result.e.shape[2]), np.nan)
    believed_run = np.full((len(ia), n_agents + 1), np.nan)
    cols = min(n_agents + 1, np.asarray(trace['e']).shape[1])
    e_run[:, :cols] = np.asarray(trace['e'])[ia, :cols]
    believed_run[:, :cols] = np.asarray(trace['reachable'])[ia, :cols]
    diff = error_difference(e_run[:, 1:], result.e[ib], np.asarray(trace['x'])[ia, 0],
                            result.x0[ib])
    reported = ~np.isnan(diff)
    believed = believed_run[:, 1:]
    mismatched = ~np.isnan(believed) & ((believed > 0.5) != result.believed[ib])
    out: Dict[str, Any] = {
        'measure': DIFFERENCE_NAME, 'formula': DIFFERENCE_FORMULA,
        'records': int(len(ia)), 'agent_records': int(reported[:, 1:].sum()),
        'max_difference': None, 'agent': None, 't_s': None, 'differing_agents': 0,
        'believed_mismatches': int(mismatched.sum()), 'tolerance': float(tolerance)}
    worst = largest(diff)
    if worst is not None:
        out.update(max_difference=worst.value, agent=worst.agent,
                   t_s=float(t_run[ia[worst.record]]),
                   differing_agents=int((np.nan_to_num(diff[:, 1:]) > tolerance)
                                        .any(axis=0).sum()))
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
