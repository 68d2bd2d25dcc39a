from mas_sync_ros.core.gains import (design_gains, design_observer_gains, theorem_quantities,
                                     zoh_critical_gain, zoh_gain_cap, zoh_matrices)
from mas_sync_ros.core.plants import manipulator, motor
from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import pytest


pytestmark = pytest.mark.unit

PLANTS = [manipulator(), motor('equation'), motor('printed')]


@pytest.mark.parametrize('plant', PLANTS, ids=lambda p: p.description)
@pytest.mark.parametrize('k_star', [1.5, 2.0, 10.0])
def test_design_residuals(plant, k_star):
    d = design_gains(plant, k_star=k_star)
    acl = plant.A - k_star * plant.B @ d.K
    assert np.max(np.linalg.eigvals(acl).real) < 0  # Hurwitz
    res = d.P @ acl + acl.T @ d.P + k_star * np.eye(plant.n)
    assert np.max(np.abs(res)) < 1e-9 * max(1.0, np.abs(d.P).max())
    np.testing.assert_allclose(d.P, d.P.T)
    assert np.linalg.eigvalsh(d.P).min() > 0
    np.testing.assert_allclose(d.calK, d.K @ d.K.T @ plant.B.T @ d.P)
    assert d.calK.shape == (plant.m, plant.n)
    assert d.lyapunov_residual(plant.A, plant.B) == pytest.approx(np.max(np.abs(res)))


@pytest.mark.parametrize('plant', PLANTS[:2], ids=lambda p: p.name)
def test_high_gain_coupling_stabilizes_continuous_loop(plant):
    # The reason calK works: A - c B calK is Hurwitz for c above k*/2 (completing squares).
    d = design_gains(plant, k_star=2.0)
    for c in (1.01, 3.0, 30.0):
        assert np.max(np.linalg.eigvals(plant.A - c * plant.B @ d.calK).real) < 0


def test_zoh_matrices_against_fine_integration():
    p = manipulator()
    ad, bd = zoh_matrices(p.A, p.B, 0.05)
    # Independent: trapezoidal quadrature of e^{A s} B over a fine grid.
    s = np.linspace(0, 0.05, 20001)
    from scipy.linalg import expm
    vals = np.array([expm(p.A * si) @ p.B for si in s])
    trapezoid = getattr(np, 'trapezoid', None) or np.trapz
    bd_num = trapezoid(vals, s, axis=0)
    np.testing.assert_allclose(ad, expm(p.A * 0.05))
    np.testing.assert_allclose(bd, bd_num, atol=1e-9)


@pytest.mark.parametrize('h', [0.005, 0.01, 0.05])
def test_zoh_critical_gain_is_the_stability_edge(h):
    p = manipulator()
    d = design_gains(p)
    g = zoh_critical_gain(p, d, h)
    ad, bd = zoh_matrices(p.A, p.B, h)

    def radius(gain):
        return np.max(np.abs(np.linalg.eigvals(ad - gain * bd @ d.calK)))

    assert radius(0.99 * g) < 1.0 < radius(1.01 * g)
    # Shorter periods tolerate larger gains.
    assert zoh_critical_gain(p, d, h / 2) > g


def test_gain_cap_uses_in_degree():
    sc = load_scenario('paper_manipulators_30')
    cap = zoh_gain_cap(sc.topology, 100.0, margin=0.5)
    bound = 2 * sc.topology.in_degree() + sc.topology.pinned()
    np.testing.assert_allclose(cap, 50.0 / np.maximum(bound, 1))


def test_theorem_quantities_are_consistent():
    sc = load_scenario('paper_manipulators_30')
    d = design_gains(sc.plant)
    tq = theorem_quantities(sc.plant, sc.topology, d, 5.0, 1.0, 1.5)
    assert tq.m_c_paper == pytest.approx(0.6 ** 30)
    assert tq.m_c_depth == pytest.approx(0.6 ** tq.depth)
    assert tq.sym_theta_h_min_eig > d.k_star  # sym(Theta H) > k* I as Theorem 1 requires
    assert tq.divergence_rate == pytest.approx(
        0.5 * np.linalg.eigvalsh(sc.plant.A + sc.plant.A.T).max() + 0.25)
    # A larger kappa can only help the Lyapunov bound's leading term.
    tq_big = theorem_quantities(sc.plant, sc.topology, d, 5e4, 1.0, 1.5)
    assert tq_big.convergence_rate > tq.convergence_rate


@pytest.mark.parametrize('C', [[[1.0, 0.0, 0.0, 0.0]], [[1.0, 0, 0, 0], [0, 1.0, 0, 0]]])
def test_observer_design_residuals_and_duality(C):
    p = manipulator()
    d = design_observer_gains(p, np.array(C), k_star=2.0)
    C = np.array(C)
    acl = p.A - 2.0 * d.K @ C
    assert np.max(np.linalg.eigvals(acl).real) < 0
    res = d.P @ acl + acl.T @ d.P + 2.0 * np.eye(4)
    assert np.max(np.abs(res)) < 1e-9 * np.abs(d.P).max()
    assert np.linalg.eigvalsh(d.P).min() > 0
    assert d.calK.shape == (4, C.shape[0])
    sym = d.P @ d.calK @ C
    np.testing.assert_allclose(sym, sym.T, atol=1e-9 * np.abs(sym).max())
    assert np.linalg.eigvalsh(0.5 * (sym + sym.T)).min() > -1e-9 * np.abs(sym).max()
    # High observer gain stabilizes the error dynamics e' = (A - g calK C) e.
    for g in (1.01, 5.0, 50.0):
        assert np.max(np.linalg.eigvals(p.A - g * d.calK @ C).real) < 0


def test_observer_design_rejects_unobservable_pairs():
    p = manipulator()
    # A C that measures nothing leaves (C, A) unobservable.
    with pytest.raises(ValueError, match='not observable'):
        design_observer_gains(p, np.zeros((1, 4)))
    with pytest.raises(ValueError, match='4 columns'):
        design_observer_gains(p, np.ones((1, 3)))


@pytest.mark.parametrize('name', ['paper_manipulators_30', 'observer_manipulators_30',
                                  'observer_counterexample_3'])
def test_decay_rate_limit_is_the_slowest_mode_at_the_best_gain(name):
    from mas_sync_ros.core.gains import decay_rate_limit
    from mas_sync_ros.core.scenario import load_scenario
    from mas_sync_ros.core.design import scenario_design
    sc = load_scenario(name)
    d = scenario_design(sc)
    lim = decay_rate_limit(sc.plant, d)
    m = d.state_injection(sc.plant.B)
    at_best = np.max(np.linalg.eigvals(sc.plant.A - lim.gain_at_best * m).real)
    assert at_best == pytest.approx(-lim.best_closed_loop_decay, rel=1e-12)
    # No gain does better: a finer independent scan around and far from the best.
    for g in np.geomspace(1e-3, 1e4, 1500):
        assert np.max(np.linalg.eigvals(sc.plant.A - g * m).real) >= at_best - 1e-6
    g0 = lim.open_loop_growth
    assert g0 == pytest.approx(np.max(np.linalg.eigvals(sc.plant.A).real))
    assert lim.break_even_reachable_fraction == pytest.approx(
        g0 / (g0 + lim.best_closed_loop_decay))
