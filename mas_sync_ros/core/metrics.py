"""Figures of a run: error norms, reachable fractions, the summary written to summary.json."""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

import numpy as np

from .difference import describe
from .gains import zoh_gain_cap
from .reasons import (DIVERGED, FOREIGN_WRITERS, LATENESS, LINKS_SILENT, MISSING_RECORDS,
                      PLANT_LATE, PLANT_REFUSED, PLANT_SILENT, Reason, REFERENCE_CHECK,
                      REJECTED_MESSAGES, STOPPED_EARLY)
from .results import DIVERGENCE_LIMIT, SimulationResult
from .scenario import Scenario
from .tracefile import (choose_trace_format, LINKS_FILE, PARQUET_TRACE_FILE, read_run,
                        SUMMARY_FILE, TRACE_FILE, trace_file, TraceRecord, TraceWriter)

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


@dataclass(frozen=True)
class RunRecords:
    """
    The recorded samples of a run that a summary is computed from.

    Parameters
    ----------
    t : ndarray, shape (R,)
        Record times [s].
    error_norm : ndarray, shape (R, N)
        ``|x_i - x0|`` per record and agent (NaN: the agent did not report).
    leader_norm : ndarray, shape (R,)
        ``|x0|`` per record.
    gain : ndarray, shape (R, N)
        Applied coupling gain per record and agent (NaN: not reported).
    believed, true : ndarray of bool, shape (R, N)
        Announced and centralized reachability per record and agent.

    """

    t: np.ndarray
    error_norm: np.ndarray
    leader_norm: np.ndarray
    gain: np.ndarray
    believed: np.ndarray
    true: np.ndarray


#: Keys only a distributed run (the monitor) measures, with the values a simulation has:
#: nothing missing, late or rejected, no bag, no foreign writer (``missing_records`` of a
#: simulation is a list of N zeros).  ``foreign_messages``: topic -> kind of data tell ->
#: messages (the most any node counted); ``run_id_check``: whether the run's messages
#: carried a run id that every node checked; ``run_key``: the fingerprint of the run's key
#: (every control message carried its MAC), None without one.
DISTRIBUTED_KEYS: Dict[str, Any] = {
    'missing_records': None, 'rejected_messages': 0, 'lateness': None, 'bag_complete': None,
    'foreign_writers': {}, 'foreign_messages': {}, 'run_id_check': False, 'run_key': None,
    'links_silent_s': 0.0}
#: Keys only the simulator knows (None in the monitor's summary).
SIMULATOR_KEYS: Dict[str, Any] = {
    'gain_cap': None, 'zoh_critical_gain': None, 'fixed_gain_zoh_ok': None,
    'link_events': None, 'ticks': None, 'max_age_s': None}
#: Keys the simulator measures over every integration step (``exact``), the monitor over its
#: records; the two agree to about one record period per agent.
TIME_KEYS = ('reachable_fraction', 'believed_reachable_fraction', 'mean_unreachable_agents',
             'false_reachable_time_s', 'false_unreachable_time_s')


def _number(v: float) -> Optional[float]:
    """Return a float for JSON: None for NaN (an agent that never reported)."""
    v = float(v)
    return None if np.isnan(v) else v


def _row_max(values: np.ndarray) -> np.ndarray:
    """Return the largest value per row, ignoring NaN (NaN for a row without any)."""
    out = np.full(values.shape[0], np.nan)
    has = ~np.all(np.isnan(values), axis=1)
    out[has] = np.nanmax(values[has], axis=1)
    return out


def _check_given(exact: Optional[Mapping[str, Any]], simulator: Optional[Mapping[str, Any]],
                 distributed: Optional[Mapping[str, Any]]) -> None:
    """Refuse (ValueError) a key of ``exact``, ``simulator``, ``distributed`` not theirs."""
    for given, allowed, what in ((exact, TIME_KEYS, 'exact'),
                                 (simulator, SIMULATOR_KEYS, 'simulator'),
                                 (distributed, DISTRIBUTED_KEYS, 'distributed')):
        unknown = sorted(set(given or ()) - set(allowed))
        if unknown:
            raise ValueError(f'summarize_records: {what} keys {unknown} are not summary keys')


def _diverged_at(t: np.ndarray, max_err: np.ndarray) -> Optional[float]:
    """Return the first record time whose largest error is inf or huge, [s] (None: none)."""
    # A row without any report is NaN (missing, not diverged); inf or huge is diverged.
    bad = np.isinf(max_err) | (np.nan_to_num(max_err) > DIVERGENCE_LIMIT)
    return float(t[np.argmax(bad)]) if bad.any() else None


def _reachability_times(true: np.ndarray, believed: np.ndarray,
                        record_period: float) -> Dict[str, Any]:
    """Return the :data:`TIME_KEYS` from the records (fractions of records, record counts)."""
    n_agents = true.shape[1]
    return {
        'reachable_fraction': [float(v) for v in true.mean(axis=0)],
        'believed_reachable_fraction': [float(v) for v in believed.mean(axis=0)],
        'mean_unreachable_agents': float(np.mean(n_agents - true.sum(axis=1))),
        'false_reachable_time_s': [float(v) * record_period
                                   for v in (believed & ~true).sum(axis=0)],
        'false_unreachable_time_s': [float(v) * record_period
                                     for v in (~believed & true).sum(axis=0)],
    }


def _run_fields(sc: Scenario, seed: int, mode: str, simulated_s: float,
                control_period_s: Optional[float]) -> Dict[str, Any]:
    """Return the summary's first keys: what was run (scenario, seed, mode, periods)."""
    return {
        'scenario': sc.name,
        'seed': int(seed),
        'protocol': sc.control.protocol,
        'gain': sc.control.gain,
        'mode': mode,
        'observer': sc.observer_c is not None,
        'error_quantity': error_quantity(sc.observer_c is not None),
        'state_labels': list(sc.plant.state_labels),
        'horizon_s': float(sc.simulation.horizon),
        'max_delay_ticks': int(sc.simulation.max_delay_ticks),
        'simulated_s': simulated_s,
        'n_agents': sc.n_agents,
        'control_period_s': None if control_period_s is None else float(control_period_s),
        'record_period_s': float(sc.simulation.record_period),
    }


def summarize_records(scenario: Scenario, records: RunRecords, *, seed: int, mode: str,
                      control_period_s: Optional[float], simulated_s: Optional[float] = None,
                      diverged_at_s: Optional[float] = None,
                      final_gains: Optional[np.ndarray] = None,
                      wall_time_s: Optional[float] = None,
                      exact: Optional[Mapping[str, Any]] = None,
                      simulator: Optional[Mapping[str, Any]] = None,
                      distributed: Optional[Mapping[str, Any]] = None,
                      report_times: Iterable[float] = REPORT_TIMES_S) -> Dict[str, Any]:
    """
    Compute the summary of a run, simulated or distributed (the keys of ``summary.json``).

    The simulator (:func:`summarize`) and the monitor node both call this, so both summaries
    have the same keys, computed the same way, with ``degraded`` and ``degraded_reasons``
    (:func:`with_degradation`).  Keys one side cannot measure are there with a neutral value:
    :data:`DISTRIBUTED_KEYS` (``missing_records``, ``rejected_messages``, ``lateness``,
    ``bag_complete``, ``foreign_writers``) in a simulation, :data:`SIMULATOR_KEYS`
    (``gain_cap``, ``zoh_critical_gain``, ``fixed_gain_zoh_ok``, ``link_events``, ``ticks``,
    ``max_age_s``: None) in a distributed run.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    records : RunRecords
        The recorded samples.
    seed : int
        Seed of the run.
    mode : str
        ``mode`` of the summary (``sampled``, ``continuous``, ``distributed-lockstep``, ...).
    control_period_s : float or None
        Control period [s] (None for a continuous-time simulation).
    simulated_s : float, optional
        Time the run covered [s]; the last record time if not given.
    diverged_at_s : float, optional
        When the run diverged [s]; if not given, the first record whose largest error is not
        finite or exceeds the simulator's divergence limit (None: it did not).
    final_gains : ndarray, shape (N,), optional
        Each agent's gain state at the end (the adaptive ``gamma_i``, ``kappa_i`` for a fixed
        gain): the simulator's.  The nodes publish only the applied gain, so the monitor's
        ``final_gains`` are None; ``final_applied_gains`` (the last record's applied gain,
        None for an agent that did not report) is in both.
    wall_time_s : float, optional
        Wall-clock time the run took [s].
    exact : mapping, optional
        Values of :data:`TIME_KEYS` integrated over every step (the simulator's); otherwise
        they are computed from the records (fractions of records, record counts times the
        record period).
    simulator, distributed : mapping, optional
        Values of :data:`SIMULATOR_KEYS` and :data:`DISTRIBUTED_KEYS`.
    report_times : iterable of float
        Times [s] of ``max_error_at``.

    Returns
    -------
    dict
        The summary.

    Raises
    ------
    ValueError
        If ``exact``, ``simulator`` or ``distributed`` holds a key that is not theirs.

    """
    _check_given(exact, simulator, distributed)
    sc = scenario
    n_agents = sc.n_agents
    t = np.asarray(records.t, dtype=float)
    ref = np.asarray(records.leader_norm, dtype=float)
    true = np.asarray(records.true, dtype=bool)
    gain = np.asarray(records.gain, dtype=float)
    max_err = _row_max(np.asarray(records.error_norm, dtype=float))
    if diverged_at_s is None:
        diverged_at_s = _diverged_at(t, max_err)
    diverged = diverged_at_s is not None
    simulated = float(t[-1]) if simulated_s is None else float(simulated_s)
    at = {}
    for when in report_times:
        v = value_at(t, max_err, when)
        if v is not None:
            at[f'{when:g}'] = _number(v)
    final_ref = float(ref[-1])
    final = max_err[-1]
    record_period = float(sc.simulation.record_period)
    times = _reachability_times(true, np.asarray(records.believed, dtype=bool), record_period)
    times.update(exact or {})
    gains = np.full(n_agents, np.nan) if final_gains is None else np.asarray(final_gains,
                                                                             dtype=float)
    summary: Dict[str, Any] = {
        **_run_fields(sc, seed, mode, simulated, control_period_s),
        'records': int(len(t)),
        'final_max_error': None if diverged else _number(final),
        'final_max_relative_error': (_number(final / final_ref)
                                     if final_ref > 0 and not diverged else None),
        'max_error_at': at,
        'initial_max_error': _number(max_err[0]),
        'leader_norm_final': final_ref,
        'final_unreachable_agents': int(n_agents - true[-1].sum()),
        **times,
        'final_gains': [_number(v) for v in gains],
        'final_applied_gains': [_number(v) for v in gain[-1]],
        'max_applied_gain': (_number(np.nanmax(gain)) if np.any(np.isfinite(gain))
                             else None),
        'wall_time_s': None if wall_time_s is None else float(wall_time_s),
        'diverged': diverged,
        'diverged_at_s': diverged_at_s,
        **SIMULATOR_KEYS,
        **(simulator or {}),
        **DISTRIBUTED_KEYS,
        'missing_records': [0] * n_agents,
        **(distributed or {}),
    }
    return with_degradation(summary)


def summarize(result: SimulationResult,
              report_times: Iterable[float] = REPORT_TIMES_S) -> Dict[str, object]:
    """
    Compute the summary of a simulation (the keys of ``summary.json``).

    :func:`summarize_records` of the result's records, with the reachability times integrated
    over every step, the final adaptive gains and the simulator's own figures.
    """
    sc = result.scenario
    # Time actually simulated (shorter than the horizon when the run diverged).
    horizon = float(result.extra.get('horizon_s', result.t[-1]))
    records = RunRecords(t=result.t, error_norm=result.error_norm,
                         leader_norm=np.linalg.norm(result.x0, axis=1), gain=result.gain,
                         believed=result.believed, true=result.true)
    # A run that diverged in its first record period integrated nothing: its reachability
    # figures are the records' (one record), not a division by zero.
    exact = None if not horizon > 0 else {
        'reachable_fraction': [float(v) for v in result.true_reachable_time / horizon],
        'believed_reachable_fraction': [float(v)
                                        for v in result.believed_reachable_time / horizon],
        'mean_unreachable_agents': float(result.unreachable_time_integral / horizon),
        'false_reachable_time_s': [float(v) for v in result.false_reachable_time],
        'false_unreachable_time_s': [float(v) for v in result.false_unreachable_time],
    }
    simulator = {
        'gain_cap': None if result.gain_cap is None else [float(v) for v in result.gain_cap],
        'zoh_critical_gain': result.zoh_critical_gain,
        'fixed_gain_zoh_ok': _fixed_gain_ok(result),
        'link_events': int(len(result.schedule.times)),
        'ticks': result.extra.get('ticks'),
        'max_age_s': result.extra.get('max_age_s'),
    }
    return summarize_records(
        sc, records, seed=result.seed, mode=result.mode,
        control_period_s=sc.simulation.control_period if result.mode == 'sampled' else None,
        simulated_s=horizon, diverged_at_s=result.extra.get('diverged_at_s'),
        final_gains=result.final_gamma, wall_time_s=result.wall_time_s, exact=exact,
        simulator=simulator, report_times=report_times)


def _fixed_gain_ok(result: SimulationResult) -> Optional[bool]:
    """Whether a fixed gain stays within the automatic ZOH cap (None if not applicable)."""
    sc = result.scenario
    g_crit = result.zoh_critical_gain
    if sc.control.gain != 'fixed' or g_crit is None or not np.isfinite(g_crit):
        return None
    return bool(np.all(sc.control.kappa <= zoh_gain_cap(sc.topology, g_crit)))


def write_run(result: SimulationResult, out_dir: Union[str, Path],
              trace_format: str = 'auto') -> Dict[str, object]:
    """
    Write the trace, ``links.json`` and ``summary.json`` into ``out_dir``.

    Parameters
    ----------
    result : SimulationResult
        The run.
    out_dir : str or Path
        Run directory (made if needed).
    trace_format : {'auto', 'csv', 'parquet'}
        ``trace.csv`` or ``trace.parquet``; ``auto`` by the number of rows
        (:func:`~mas_sync_ros.core.tracefile.choose_trace_format`).  A trace of the other
        format left in ``out_dir`` by an earlier run is removed.

    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # The summary first: a run that wrote a trace always has its summary.json beside it.
    summary = summarize(result)
    rows = len(result.t) * (result.scenario.n_agents + 1)
    name = trace_file(choose_trace_format(trace_format, rows))
    for stale in {TRACE_FILE, PARQUET_TRACE_FILE} - {name}:
        (out / stale).unlink(missing_ok=True)
    with TraceWriter(out / name, result.scenario.plant.n) as writer:
        for r, t in enumerate(result.t):
            writer.write(TraceRecord(t=float(t), x0=result.x0[r], e=result.e[r],
                                     gain=result.gain[r], believed=result.believed[r],
                                     true=result.true[r]))
    result.schedule.save(out / LINKS_FILE)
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


def degradation(summary: Mapping[str, Any]) -> Tuple[bool, List[Reason]]:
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
        horizon stopped early), ``records``, ``diverged``, ``links_silent_s`` (sim seconds
        of records taken while the injector had been silent too long, [s]),
        ``reference_check`` (a lockstep run against the sampled simulation of its links,
        :mod:`~mas_sync_ros.core.reference`).

    Returns
    -------
    (bool, list of Reason)
        ``degraded`` and one reason per finding, with its counts (a ``str``: its text).

    """
    reasons = []
    missing = [int(v) for v in summary.get('missing_records') or ()]
    if sum(missing) > 0:
        worst = sorted((n, i + 1) for i, n in enumerate(missing) if n > 0)[::-1]
        shown = ', '.join(f'agent {i}: {n}' for n, i in worst[:REASON_AGENTS_SHOWN])
        more = ', ...' if len(worst) > REASON_AGENTS_SHOWN else ''
        reasons.append(Reason(MISSING_RECORDS, f'{sum(missing)} agent-records missing '
                                               f'({shown}{more})'))
    late = summary.get('lateness') or {}
    ticks, n_late = int(late.get('agent_ticks') or 0), int(late.get('late_or_missing') or 0)
    if ticks > 0 and n_late > 0:
        fraction = n_late / ticks
        if str(summary.get('mode', '')).endswith('lockstep'):
            reasons.append(Reason(LATENESS, f'{n_late} of {ticks} agent-ticks had a late or '
                                            'missing input (a lockstep run allows none)'))
        elif fraction > REALTIME_LATE_FRACTION_LIMIT:
            reasons.append(Reason(LATENESS, f'{n_late} of {ticks} agent-ticks ({fraction:.1%}) '
                                            'had a late or missing input (limit '
                                            f'{REALTIME_LATE_FRACTION_LIMIT:.0%})'))
    foreign = summary.get('foreign_writers') or {}
    if foreign:
        topics = ', '.join(sorted(foreign)[:3])
        reasons.append(Reason(FOREIGN_WRITERS, f'{len(foreign)} topics had writers that are '
                                               f"not the run's ({topics})"))
    silent = float(summary.get('links_silent_s') or 0.0)
    if silent > 0:
        reasons.append(Reason(LINKS_SILENT, f'for {silent:g} s of the run no link state had '
                                            'come from the fault injector for longer than it '
                                            'may be late (hung or too slow?): the followers '
                                            'may have used frozen links'))
    rejected = int(summary.get('rejected_messages') or 0)
    if rejected > 0:
        reasons.append(Reason(REJECTED_MESSAGES, f'{rejected} messages rejected'))
    horizon, simulated = summary.get('horizon_s'), summary.get('simulated_s')
    if horizon is not None and simulated is not None:
        period = _record_period(summary) or 0.0
        if float(simulated) < float(horizon) - period - 1e-9:
            reasons.append(Reason(STOPPED_EARLY, f'{float(simulated):g} of {float(horizon):g} s '
                                  f'simulated ({summary.get("records", "?")} records)'))
    if summary.get('diverged'):
        reasons.append(Reason(DIVERGED, 'the error exceeded the divergence bound'))
    check = summary.get('reference_check')
    if check and not check.get('equal'):
        reasons.append(reference_reason(check))
    reasons += plant_reasons(summary.get('plants') or {},
                             str(summary.get('mode', '')).endswith('lockstep'))
    return bool(reasons), reasons


def _plant_owner(agent: str) -> str:
    return "the leader's" if str(agent) == '0' else f"agent {agent}'s"


def plant_reasons(plants: Mapping[str, Any], lockstep: bool) -> List[Reason]:
    """
    Return the degradation reasons of the followers' external plants (``summary.json`` plants).

    A plant that was silent beyond its timeout (its agent was held at a zero command), joint
    states refused, and states used late (in realtime over
    :data:`REALTIME_LATE_FRACTION_LIMIT` of those used; in lockstep any).
    """
    reasons = []
    silent = [(a, p) for a, p in sorted(plants.items(), key=lambda kv: int(kv[0]))
              if int(p.get('silent_intervals') or 0) > 0]
    if silent:
        shown = ', '.join(f"{_plant_owner(a)} plant ({p.get('topic') or 'joint_states'}) "
                          f"{p['silent_intervals']} time(s), {p.get('held_ticks', 0)} ticks held"
                          for a, p in silent[:REASON_AGENTS_SHOWN])
        more = ', ...' if len(silent) > REASON_AGENTS_SHOWN else ''
        reasons.append(Reason(PLANT_SILENT, f'{shown}{more} silent beyond the plant timeout '
                                            '(held meanwhile: an agent at a zero command, the '
                                            'leader at its newest state)'))
    refused = {a: p.get('refused') or {} for a, p in plants.items()}
    total = sum(int(n) for r in refused.values() for n in r.values())
    if total:
        worst = sorted(((sum(r.values()), a) for a, r in refused.items() if r), reverse=True)
        shown = ', '.join(('the leader' if a == '0' else f'agent {a}') + ': ' +
                          ', '.join(f'{k} {n}' for k, n in sorted(refused[a].items()))
                          for _, a in worst[:REASON_AGENTS_SHOWN])
        reasons.append(Reason(PLANT_REFUSED, f'{total} joint states refused ({shown})'))
    used = sum(int(p.get('states_used') or 0) for p in plants.values())
    late = sum(int(p.get('late') or 0) for p in plants.values())
    if used and late and (lockstep or late / used > REALTIME_LATE_FRACTION_LIMIT):
        reasons.append(Reason(PLANT_LATE, f'{late} of {used} plant states used were late '
                                          f'({late / used:.1%})'))
    return reasons


def reference_reason(check: Mapping[str, Any]) -> Reason:
    """Return the degradation reason of a failed :mod:`~mas_sync_ros.core.reference` check."""
    if check.get('error'):
        return Reason(REFERENCE_CHECK, f'not made ({check["error"]})')
    largest = 'no agent-record compared'
    if check.get('max_difference') is not None:
        who = 'the leader' if check.get('agent') == 0 else f'agent {check.get("agent")}'
        largest = (f'{describe(check["max_difference"])} ({who} at '
                   f'{check.get("t_s"):g} s), {check.get("differing_agents")} agents beyond '
                   f'{check.get("tolerance"):g}')
    return Reason(REFERENCE_CHECK, f'the records differ from the sampled simulation of the '
                  f'same links: {largest}; {check.get("believed_mismatches")} believed '
                  'reachabilities differ')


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
        ``records``, ``missing`` (agent-records absent from the trace, or the summary's
        ``missing_records`` total if larger), ``span_s`` (first and last record time, [s]),
        ``horizon_s`` (from ``summary.json``, None without one).

    """
    summary, trace = read_run(run_dir)
    err = trace['error_norm'][:, 1:]
    missing = int(np.isnan(err).sum())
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
