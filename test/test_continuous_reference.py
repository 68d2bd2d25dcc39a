"""The continuous mode reproduces its reference figures (test/data/continuous_reference.json)."""

import json
from pathlib import Path

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest

REFERENCE = json.loads((Path(__file__).parent / 'data' / 'continuous_reference.json')
                       .read_text())
#: Relative agreement asked of every error norm and final gain.
RTOL = 1e-6
#: Below this error norm a value is compared absolutely (the solver's ``atol`` is 1e-10: an
#: error that small is resolved to about its own size, whatever the method).
ABS_FLOOR = 1e-6
#: Cases of more than this many agents are ``slow`` (a few seconds each); the rest ``unit``.
SMALL_AGENTS = 4


def _cases():
    for case in REFERENCE['cases']:
        n = len(case['final_gamma'])
        mark = pytest.mark.unit if n <= SMALL_AGENTS else pytest.mark.slow
        yield pytest.param(case, id=f"{case['scenario']}-{case['protocol']}-{case['gain']}",
                           marks=mark)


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
