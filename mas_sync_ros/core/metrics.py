"""Figures of a run: error norms, reachable fractions, the summary written to summary.json."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np

from .gains import zoh_gain_cap
from .simulate import SimulationResult
from .tracefile import LINKS_FILE, read_trace, SUMMARY_FILE, TRACE_FILE, TraceWriter

#: Times at which ``max_error_at`` reports the largest error, [s] (those within the horizon).
REPORT_TIMES_S = (5.0, 10.0, 20.0, 30.0)
#: What the error column of a run is, by kind of agent (``error_quantity`` in summary.json).
TRACKING_ERROR = 'tracking error |x_i - x0|'
ESTIMATION_ERROR = 'estimation error |x_hat_i - x0|'


def error_quantity(observer: bool) -> str:
    """Name of the recorded error: tracking (followers) or estimation (observers)."""
    return ESTIMATION_ERROR if observer else TRACKING_ERROR


def value_at(t: np.ndarray, values: np.ndarray, when: float) -> Optional[np.ndarray]:
    """Return the record nearest to time ``when`` (None when ``when`` is past the last record)."""
    if when > t[-1] + 1e-9:
        return None
    return values[int(np.argmin(np.abs(t - when)))]


def summarize(result: SimulationResult,
              report_times: Iterable[float] = REPORT_TIMES_S) -> Dict[str, object]:
    """Compute the summary of a run (the keys of ``summary.json``)."""
    sc = result.scenario
    err = result.error_norm
    ref = np.linalg.norm(result.x0, axis=1)
    # Time actually simulated (shorter than the horizon when the run diverged).
    horizon = float(result.extra.get('horizon_s', result.t[-1]))
    diverged = result.extra.get('diverged_at_s') is not None
    max_err = err.max(axis=1)
    at = {}
    for when in report_times:
        v = value_at(result.t, max_err, when)
        if v is not None:
            at[f'{when:g}'] = float(v)
    final_ref = float(ref[-1])
    true_frac = result.true_reachable_time / horizon
    believed_frac = result.believed_reachable_time / horizon
    return {
        'scenario': sc.name,
        'seed': int(result.seed),
        'protocol': sc.control.protocol,
        'gain': sc.control.gain,
        'mode': result.mode,
        'observer': sc.observer_c is not None,
        'error_quantity': error_quantity(sc.observer_c is not None),
        'state_labels': list(sc.plant.state_labels),
        'horizon_s': float(sc.simulation.horizon),
        'max_delay_ticks': int(sc.simulation.max_delay_ticks),
        'simulated_s': horizon,
        'n_agents': sc.n_agents,
        'control_period_s': sc.simulation.control_period if result.mode == 'sampled' else None,
        'final_max_error': None if diverged else float(max_err[-1]),
        'final_max_relative_error': (float(max_err[-1] / final_ref)
                                     if final_ref > 0 and not diverged else None),
        'max_error_at': at,
        'initial_max_error': float(max_err[0]),
        'leader_norm_final': final_ref,
        'mean_unreachable_agents': float(result.unreachable_time_integral / horizon),
        'reachable_fraction': [float(v) for v in true_frac],
        'believed_reachable_fraction': [float(v) for v in believed_frac],
        'false_reachable_time_s': [float(v) for v in result.false_reachable_time],
        'false_unreachable_time_s': [float(v) for v in result.false_unreachable_time],
        'final_gains': [float(v) for v in result.final_gamma],
        'max_applied_gain': float(np.nanmax(result.gain)),
        'gain_cap': None if result.gain_cap is None else [float(v) for v in result.gain_cap],
        'zoh_critical_gain': result.zoh_critical_gain,
        'link_events': int(len(result.schedule.times)),
        'wall_time_s': float(result.wall_time_s),
        'diverged': diverged,
        'fixed_gain_zoh_ok': _fixed_gain_ok(result),
        **{k: v for k, v in result.extra.items() if k != 'horizon_s'},
    }


def _fixed_gain_ok(result: SimulationResult) -> Optional[bool]:
    """Whether a fixed gain stays within the automatic ZOH cap (None if not applicable)."""
    sc = result.scenario
    g_crit = result.zoh_critical_gain
    if sc.control.gain != 'fixed' or g_crit is None or not np.isfinite(g_crit):
        return None
    return bool(np.all(sc.control.kappa <= zoh_gain_cap(sc.topology, g_crit)))


def write_run(result: SimulationResult, out_dir: Union[str, Path]) -> Dict[str, object]:
    """Write ``trace.csv``, ``links.json`` and ``summary.json`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with TraceWriter(out / TRACE_FILE, result.scenario.plant.n) as writer:
        for r, t in enumerate(result.t):
            writer.write_block(float(t), result.x0[r], result.e[r], result.gain[r],
                               result.believed[r], result.true[r])
    result.schedule.save(out / LINKS_FILE)
    summary = summarize(result)
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=1))
    return summary


# --- degraded runs ------------------------------------------------------------------------

#: A realtime run with more than this fraction of agent-ticks with a late or missing live
#: input is degraded (a lockstep run must have none).
REALTIME_LATE_FRACTION_LIMIT = 0.01
#: Agents named in a ``missing_records`` reason, at most.
REASON_AGENTS_SHOWN = 5


def _record_period(summary: Mapping[str, Any]) -> Optional[float]:
    """Record period of a summary, [s]: given, or from the records' span and count."""
    given = summary.get('record_period_s')
    if given:
        return float(given)
    records = summary.get('records')
    simulated = summary.get('simulated_s')
    if records and records > 1 and simulated:
        return float(simulated) / (int(records) - 1)
    return None


def degradation(summary: Mapping[str, Any]) -> Tuple[bool, List[str]]:
    """
    Whether a run's results are incomplete or suspect, and why, from its ``summary.json``.

    Parameters
    ----------
    summary : mapping
        The keys of ``summary.json``; those used, when present: ``missing_records`` (per
        agent), ``lateness`` (``agent_ticks``, ``late_or_missing``, ``fraction``),
        ``mode`` (a lockstep run has no late input; a realtime one at most
        :data:`REALTIME_LATE_FRACTION_LIMIT`), ``rejected_messages``, ``simulated_s`` and
        ``horizon_s`` [s] (a run that ended more than one record period [s] before its
        horizon stopped early), ``records``, ``diverged``.

    Returns
    -------
    (bool, list of str)
        ``degraded`` and one reason per finding, with its counts.

    """
    reasons = []
    missing = [int(v) for v in summary.get('missing_records') or ()]
    if sum(missing) > 0:
        worst = sorted((n, i + 1) for i, n in enumerate(missing) if n > 0)[::-1]
        shown = ', '.join(f'agent {i}: {n}' for n, i in worst[:REASON_AGENTS_SHOWN])
        more = ', ...' if len(worst) > REASON_AGENTS_SHOWN else ''
        reasons.append(f'missing_records: {sum(missing)} agent-records missing '
                       f'({shown}{more})')
    late = summary.get('lateness') or {}
    ticks, n_late = int(late.get('agent_ticks') or 0), int(late.get('late_or_missing') or 0)
    if ticks > 0 and n_late > 0:
        fraction = n_late / ticks
        if str(summary.get('mode', '')).endswith('lockstep'):
            reasons.append(f'lateness: {n_late} of {ticks} agent-ticks had a late or missing '
                           'input (a lockstep run allows none)')
        elif fraction > REALTIME_LATE_FRACTION_LIMIT:
            reasons.append(f'lateness: {n_late} of {ticks} agent-ticks ({fraction:.1%}) had a '
                           f'late or missing input (limit {REALTIME_LATE_FRACTION_LIMIT:.0%})')
    foreign = summary.get('foreign_writers') or {}
    if foreign:
        reasons.append(f'foreign_writers: {len(foreign)} topics had writers that are not the '
                       f'run\'s ({", ".join(sorted(foreign)[:3])})')
    rejected = int(summary.get('rejected_messages') or 0)
    if rejected > 0:
        reasons.append(f'rejected_messages: {rejected} messages rejected')
    horizon, simulated = summary.get('horizon_s'), summary.get('simulated_s')
    if horizon is not None and simulated is not None:
        period = _record_period(summary) or 0.0
        if float(simulated) < float(horizon) - period - 1e-9:
            reasons.append(f'stopped early: {float(simulated):g} of {float(horizon):g} s '
                           f'simulated ({summary.get("records", "?")} records)')
    if summary.get('diverged'):
        reasons.append('diverged: the error exceeded the divergence bound')
    return bool(reasons), reasons


def with_degradation(summary: Dict[str, Any]) -> Dict[str, Any]:
    """Add ``degraded`` and ``degraded_reasons`` (see :func:`degradation`) to a summary."""
    summary['degraded'], summary['degraded_reasons'] = degradation(summary)
    return summary


def run_coverage(run_dir: Union[str, Path]) -> Dict[str, Any]:
    """
    Return what a run directory's trace covers, for :func:`comparison_problems`.

    Returns
    -------
    dict
        ``records``, ``missing`` (agent-records absent from ``trace.csv``, or the summary's
        ``missing_records`` total if larger), ``span_s`` (first and last record time, [s]),
        ``horizon_s`` (from ``summary.json``, None without one).

    """
    run_dir = Path(run_dir)
    trace = read_trace(run_dir / TRACE_FILE)
    err = trace['error_norm'][:, 1:]
    missing = int(np.isnan(err).sum())
    summary: Dict[str, Any] = {}
    if (run_dir / SUMMARY_FILE).is_file():
        summary = json.loads((run_dir / SUMMARY_FILE).read_text(encoding='utf-8'))
    n_agents = summary.get('n_agents')
    if n_agents and int(n_agents) > err.shape[1]:  # trailing agents that never reported
        missing += (int(n_agents) - err.shape[1]) * len(trace['t'])
    missing = max(missing, sum(int(v) for v in summary.get('missing_records') or ()))
    t = trace['t']
    return {'records': int(len(t)), 'missing': missing,
            'span_s': [float(t[0]), float(t[-1])] if len(t) else [None, None],
            'horizon_s': summary.get('horizon_s')}


#: Two runs cover the same time span when their first and last records agree this well, [s].
SPAN_TOLERANCE_S = 1e-6


def comparison_problems(a: Mapping[str, Any], b: Mapping[str, Any],
                        names: Tuple[str, str] = ('A', 'B')) -> List[str]:
    """
    Why a comparison of two runs is incomplete (empty when it is not).

    Parameters
    ----------
    a, b : mapping
        :func:`run_coverage` of each run.
    names : (str, str)
        How the messages name the runs.

    Returns
    -------
    list of str
        Missing agent-records in either run, and different time spans (one run stopped
        early, spans in [s]).

    """
    problems = []
    for cov, name in zip((a, b), names):
        if cov['missing'] > 0:
            problems.append(f'run {name} misses {cov["missing"]} agent-records')
    span_a, span_b = a['span_s'], b['span_s']
    if any(abs(x - y) > SPAN_TOLERANCE_S for x, y in zip(span_a, span_b)):
        problems.append(f'the runs cover different time spans: {names[0]} '
                        f'{span_a[0]:g}-{span_a[1]:g} s, {names[1]} {span_b[0]:g}-{span_b[1]:g}'
                        ' s (one stopped early)')
    return problems
