"""The summary of a run's records (core/metrics.py): missing agents, divergence, keys."""

from mas_sync_ros.core.metrics import RunRecords, summarize_records
from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import pytest


def records(err, true=None, believed=None, gain=None):
    """Return RunRecords of per-agent error rows at t = 0, 0.05, ..."""
    err = np.array(err, dtype=float)
    r, n = err.shape
    true = np.ones((r, n), bool) if true is None else np.array(true, bool)
    return RunRecords(t=np.arange(r) * 0.05, error_norm=err, leader_norm=np.ones(r),
                      gain=np.ones((r, n)) if gain is None else np.array(gain, float),
                      believed=true if believed is None else np.array(believed, bool),
                      true=true)


@pytest.mark.unit
def test_missing_agents_are_left_out_and_a_row_without_reports_is_not_divergence():
    sc = load_scenario('counterexample_3')
    rec = records([[1.0, np.nan, 2.0], [np.nan] * 3, [0.5, 0.25, np.nan]],
                  gain=[[1, np.nan, 1], [np.nan] * 3, [2, 3, np.nan]])
    s = summarize_records(sc, rec, seed=1, mode='distributed', control_period_s=0.01)
    assert s['initial_max_error'] == 2.0 and s['final_max_error'] == 0.5
    assert s['final_applied_gains'] == [2.0, 3.0, None] and s['max_applied_gain'] == 3.0
    assert s['diverged'] is False and s['diverged_at_s'] is None and s['records'] == 3
    assert s['simulated_s'] == pytest.approx(0.1)


@pytest.mark.unit
def test_divergence_and_false_reachability_are_found_in_the_records():
    sc = load_scenario('counterexample_3')
    rec = records([[1.0, 1.0, 1.0], [1.0, np.inf, 1.0], [1.0, 1.0, 1.0]],
                  true=[[1, 0, 0]] * 3, believed=[[1, 1, 0]] * 3)
    s = summarize_records(sc, rec, seed=1, mode='distributed', control_period_s=0.01)
    assert s['diverged'] and s['diverged_at_s'] == pytest.approx(0.05)
    assert s['final_max_error'] is None and s['degraded']
    period = sc.simulation.record_period
    assert s['false_reachable_time_s'] == [0.0, 3 * period, 0.0]
    assert s['reachable_fraction'] == [1.0, 0.0, 0.0]
    assert s['mean_unreachable_agents'] == 2.0


@pytest.mark.unit
def test_keys_that_are_not_summary_keys_are_refused():
    sc = load_scenario('counterexample_3')
    with pytest.raises(ValueError, match="distributed keys \\['bogus'\\]"):
        summarize_records(sc, records([[1.0, 1.0, 1.0]]), seed=1, mode='x',
                          control_period_s=0.01, distributed={'bogus': 1})
