from mas_sync_ros.core.control import (advance_gamma, control_input, coupling_error,
                                       coupling_gain, omega)
import numpy as np
import pytest


pytestmark = pytest.mark.unit


def test_coupling_error_against_explicit_sum():
    rng = np.random.default_rng(1)
    m, n, e = 5, 3, 12
    x = rng.normal(size=(m, n))
    dst = rng.integers(0, m, size=e)
    src = rng.integers(0, m, size=e)
    w = (rng.random(e) < 0.7).astype(float)
    x0 = rng.normal(size=n)
    iota = (rng.random(m) < 0.5).astype(float)
    xi = coupling_error(x, x[src], dst, w, x0, iota)
    for i in range(m):
        ref = iota[i] * (x0 - x[i])
        for k in range(e):
            if dst[k] == i:
                ref = ref + w[k] * (x[src[k]] - x[i])
        np.testing.assert_allclose(xi[i], ref)


def test_coupling_error_single_agent_form_equals_network_form():
    # The node calls it for itself (M = 1) with its neighbours' samples; same numbers.
    rng = np.random.default_rng(2)
    x = rng.normal(size=(4, 2))
    src, dst = np.array([1, 2, 3, 0]), np.array([0, 0, 1, 2])
    w = np.array([1.0, 1.0, 0.0, 1.0])
    x0 = rng.normal(size=2)
    iota = np.array([1.0, 0.0, 0.0, 0.0])
    net = coupling_error(x, x[src], dst, w, x0, iota)
    mine = dst == 0
    alone = coupling_error(x[:1], x[src[mine]], np.zeros(mine.sum(), int), w[mine], x0,
                           iota[:1])
    np.testing.assert_allclose(alone[0], net[0])


def test_adaptive_gain_law():
    P = np.array([[2.0, 0.5], [0.5, 1.0]])
    xi = np.array([[1.0, -1.0], [0.0, 0.0], [3.0, 1.0]])
    w = omega(xi, P)
    np.testing.assert_allclose(w, [x @ P @ x for x in xi])
    total, rate = coupling_gain('adaptive', xi, P, kappa=5.0, gamma=np.ones(3), cap=None)
    np.testing.assert_allclose(total, 1.0 + w)
    np.testing.assert_allclose(rate, w)
    capped, _ = coupling_gain('adaptive', xi, P, kappa=5.0, gamma=np.ones(3),
                              cap=np.full(3, 4.0))
    np.testing.assert_allclose(capped, np.minimum(1.0 + w, 4.0))
    fixed, frate = coupling_gain('fixed', xi, P, kappa=5.0, gamma=np.ones(3),
                                 cap=np.full(3, 4.0))
    np.testing.assert_allclose(fixed, 5.0)  # a fixed gain is never silently capped
    assert not frate.any()
    np.testing.assert_allclose(advance_gamma(np.ones(3), w, 0.1, None), 1 + 0.1 * w)
    np.testing.assert_allclose(advance_gamma(np.ones(3), w, 0.1, np.full(3, 1.5)),
                               np.minimum(1 + 0.1 * w, 1.5))
    with pytest.raises(ValueError):
        coupling_gain('magic', xi, P, 1.0, np.ones(3), None)


def test_control_input_shape_and_value():
    calk = np.array([[1.0, 2.0]])
    u = control_input(np.array([2.0, 3.0]), calk, np.array([[1.0, 1.0], [0.0, 1.0]]))
    np.testing.assert_allclose(u, [[6.0], [6.0]])
