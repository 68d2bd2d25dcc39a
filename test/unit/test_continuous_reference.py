"""The continuous mode reproduces its reference figures (test/data/continuous_reference.json)."""

import json
from pathlib import Path

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / 'data'
REFERENCE = json.loads((DATA / 'continuous_reference.json').read_text())
#: Relative agreement asked of every error norm and final gain.
RTOL = 1e-6
#: Below this error norm a value is compared absolutely (the solver's ``atol`` is 1e-10: an
#: error that small is resolved to about its own size, whatever the method).
ABS_FLOOR = 1e-6
#: Cases of more than this many agents are also ``slow`` (a few seconds each).
SMALL_AGENTS = 4


def _cases():
    for case in REFERENCE['cases']:
        n = len(case['final_gamma'])
        marks = [pytest.mark.unit] + ([pytest.mark.slow] if n > SMALL_AGENTS else [])
        yield pytest.param(case, id=f"{case['scenario']}-{case['protocol']}-{case['gain']}",
                           marks=marks)


def _assert_close(name, got, want):
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    scale = np.maximum(np.abs(want), ABS_FLOOR)
    worst = float(np.max(np.abs(got - want) / scale))
    assert worst <= RTOL, f'{name}: relative difference {worst:.3g} > {RTOL:g}'


@pytest.mark.parametrize('case', list(_cases()))
def test_continuous_mode_reproduces_its_reference(case):
    sc = load_scenario(case['scenario'], ['mode=continuous', f"protocol={case['protocol']}",
                                          f"gain={case['gain']}"])
    res = simulate(sc, seed=REFERENCE['seed'])
    norms = res.error_norm
    assert case['error_norm_at'], 'a reference case without record times checks nothing'
    for when, want in case['error_norm_at'].items():
        idx = np.flatnonzero(np.abs(res.t - float(when)) < 1e-9)
        assert len(idx) == 1, f'no record at t = {when} s'
        _assert_close(f't = {when} s', norms[idx[0]], want)
    _assert_close('final gains', res.final_gamma, case['final_gamma'])


@pytest.mark.unit
@pytest.mark.parametrize('protocol', ['ntm', 'plain'])
def test_coupling_segments_cover_the_horizon_and_merge_only_equal_couplings(protocol):
    from mas_sync_ros.core.graph import mapped_weights, reachable
    from mas_sync_ros.core.simulate import coupling_segments
    sc = load_scenario('paper_manipulators_30', ['mode=continuous', f'protocol={protocol}'])
    schedule = sc.link_schedule(1)
    links = list(schedule.segments(sc.simulation.horizon))
    merged = list(coupling_segments(sc, schedule))
    assert merged[0][0] == 0.0 and merged[-1][1] == sc.simulation.horizon
    for (_, end, *a), (start, _, *b) in zip(merged, merged[1:]):
        assert end == start
        assert not all(np.array_equal(x, y) for x, y in zip(a, b)), 'two equal neighbours'
    # Every link segment lies in one merged interval with its own reachability and weights.
    k = 0
    for t0, t1, live in links:
        while merged[k][1] < t1:
            k += 1
        ell = reachable(sc.topology, live)
        weights, iota = mapped_weights(sc.topology, live, ell, protocol)
        assert merged[k][0] <= t0
        for got, want in zip(merged[k][2:], (ell, weights, iota)):
            np.testing.assert_array_equal(got, want)
    # Under the mapping most link events change nothing (seed 1: 1671 segments, 742 merged).
    if protocol == 'ntm':
        assert len(merged) < 0.5 * len(links)
    else:
        assert len(merged) == len(links)
