"""Figures of a run: error norms, reachable fractions, the summary written to summary.json."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Iterable, Optional, Union

import numpy as np

from .gains import zoh_gain_cap
from .simulate import SimulationResult
from .tracefile import LINKS_FILE, SUMMARY_FILE, TRACE_FILE, TraceWriter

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
