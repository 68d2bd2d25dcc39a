"""
Gain design of Theorems 1-3, the sufficient condition's quantities, and the ZOH gain limit.

``K`` is an LQR gain scaled so that ``A - k* B K`` is Hurwitz; ``P`` solves
``P (A - k* B K) + (A - k* B K)^T P = -k* I``; the coupling matrix is
``calK = K K^T B^T P`` (an ``m x n`` matrix, so ``u = kappa calK xi`` is an input).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import ScenarioError
from .graph import laplacian_matrices, mapped_weights, theta_for, Topology, union_depth
from .plants import Plant

#: Default design constant ``k*`` (``kappa_*`` of Theorem 1, ``gamma_*`` of Theorem 3, > 1).
DEFAULT_K_STAR = 2.0
#: Fraction of the zero-order-hold critical gain that the automatic gain cap allows.
ZOH_GAIN_MARGIN = 0.5
#: Search range of the scalar loop gain when looking for the ZOH limit.
ZOH_GAIN_SEARCH = (1e-4, 1e7)
ZOH_GAIN_GRID_POINTS = 600


@dataclass(frozen=True, eq=False)
class GainDesign:
    """
    Result of :func:`design_gains`.

    Attributes
    ----------
    K : ndarray, shape (m, n)
        ``A - k_star B K`` is Hurwitz.
    P : ndarray, shape (n, n)
        Symmetric positive definite solution of the Lyapunov equation.
    calK : ndarray, shape (m, n)
        ``K K^T B^T P``.
    k_star : float

    """

    K: np.ndarray
    P: np.ndarray
    calK: np.ndarray
    k_star: float

    def closed_loop(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """Return ``A - k_star B K``."""
        return A - self.k_star * B @ self.K

    #: What an agent compares with its neighbours: the whole state (``output`` is identity).
    C = None

    def output(self, x: np.ndarray) -> np.ndarray:
        """Return what the coupling compares: the state itself, ``zeta = xi`` (shape kept)."""
        return np.asarray(x, dtype=float)

    def output_dim(self, n: int) -> int:
        """Length of :meth:`output` for a state of length ``n``."""
        return n

    def injection(self, B: np.ndarray) -> np.ndarray:
        """``B calK`` (n x n): what ``gain x zeta`` adds to the state derivative."""
        return B @ self.calK

    def state_injection(self, B: np.ndarray) -> np.ndarray:
        """``B calK`` (n x n): the injection as a map of the full coupling error ``xi``."""
        return self.injection(B)

    @property
    def omega_weight(self) -> np.ndarray:
        """``P``: ``omega = xi^T P xi`` (eq. u3)."""
        return self.P

    def lyapunov_residual(self, A: np.ndarray, B: np.ndarray) -> float:
        """Max-abs residual of ``sym(P (A - k* B K)) + k* I``."""
        acl = self.closed_loop(A, B)
        res = self.P @ acl + acl.T @ self.P + self.k_star * np.eye(A.shape[0])
        return float(np.max(np.abs(res)))


def design_gains(plant: Plant, k_star: float = DEFAULT_K_STAR,
                 q_weight: Optional[np.ndarray] = None,
                 r_weight: Optional[np.ndarray] = None) -> GainDesign:
    """
    Design ``K``, ``P`` and ``calK`` for a plant.

    Parameters
    ----------
    plant : Plant
        Must have ``(A, B)`` stabilizable (controllable by Assumption 1).
    k_star : float
        Positive design constant ``k*``.
    q_weight, r_weight : ndarray, optional
        LQR weights (identity by default).

    Raises
    ------
    ValueError
        If ``k_star <= 0`` or the Riccati equation has no stabilizing solution.

    """
    if not k_star > 0:
        raise ValueError(f'k_star must be positive, got {k_star}')
    import scipy.linalg as sla  # lazy: a follower with a cached design never needs scipy
    A, B = plant.A, plant.B
    q = np.eye(plant.n) if q_weight is None else np.asarray(q_weight, dtype=float)
    r = np.eye(plant.m) if r_weight is None else np.asarray(r_weight, dtype=float)
    try:
        x = sla.solve_continuous_are(A, B, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ScenarioError(f'plant: LQR design failed for plant {plant.name!r}: {exc}') from None
    k_lqr = np.linalg.solve(r, B.T @ x)
    K = k_lqr / k_star
    acl = A - k_star * B @ K
    P = sla.solve_continuous_lyapunov(acl.T, -k_star * np.eye(plant.n))
    P = 0.5 * (P + P.T)
    calK = K @ K.T @ B.T @ P
    return GainDesign(K=K, P=P, calK=calK, k_star=float(k_star))


def zoh_matrices(A: np.ndarray, B: np.ndarray, h: float):
    """Zero-order-hold discretization ``(e^{A h}, int_0^h e^{A s} ds B)``."""
    import scipy.linalg as sla  # lazy, as in design_gains
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    ex = sla.expm(aug * h)
    return ex[:n, :n], ex[:n, n:]


def delayed_loop_matrix(ad: np.ndarray, bk: np.ndarray, gain: float,
                        delay_ticks: int) -> np.ndarray:
    """
    Transition matrix of ``x_{k+1} = Ad x_k - g Bk x_{k-d}`` on ``(x_k, ..., x_{k-d})``.

    Parameters
    ----------
    ad, bk : ndarray, shape (n, n)
        Zero-order-hold state transition and input-to-state map over one period.
    gain : float
        Scalar loop gain ``g``.
    delay_ticks : int
        Input delay ``d`` in periods (0: ``Ad - g Bk``).

    """
    if delay_ticks == 0:
        return ad - gain * bk
    n = ad.shape[0]
    size = n * (delay_ticks + 1)
    m = np.zeros((size, size))
    m[:n, :n] = ad
    m[:n, size - n:] -= gain * bk
    m[n:, :size - n] = np.eye(size - n)
    return m


def zoh_critical_gain(plant: Plant, design: GainDesign, control_period: float,
                      delay_ticks: int = 0) -> float:
    """
    Largest scalar gain ``g`` for which ``x+ = (Ad - g Bd calK) x`` is stable.

    This is the loop of one agent whose coupling ``g = (gain) x (eigenvalue of H)`` is applied
    with a zero-order hold of period ``control_period``; beyond ``g_crit`` the sampled loop
    diverges although the continuous one would converge.  Returns ``inf`` if no upper limit
    is found in the search range.

    With ``delay_ticks = D > 0`` the coupling may be computed from samples up to ``D``
    periods old (time-aligned differences ``x_j(t_m) - x_i(t_m)``, as a follower forms them
    from late samples): the result is the smallest critical gain of the loops
    ``x_{k+1} = Ad x_k - g Bd calK x_{k-d}`` over ``d = 0..D``, so a gain below it keeps
    every single-delay loop stable.

    Raises
    ------
    ValueError
        If no gain in the search range stabilizes the sampled loop.

    """
    if delay_ticks < 0:
        raise ValueError(f'delay_ticks must be >= 0, got {delay_ticks}')
    return min(_critical_gain(plant, design, control_period, d)
               for d in range(int(delay_ticks) + 1))


def _critical_gain(plant: Plant, design: GainDesign, control_period: float,
                   delay_ticks: int) -> float:
    """Critical gain of the loop with one fixed input delay (see :func:`zoh_critical_gain`)."""
    n = plant.n
    ad, integral = zoh_matrices(plant.A, np.eye(n), control_period)
    bk = integral @ design.state_injection(plant.B)

    def radius(g: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(
            delayed_loop_matrix(ad, bk, g, delay_ticks)))))

    grid = np.geomspace(*ZOH_GAIN_SEARCH, ZOH_GAIN_GRID_POINTS)
    stable = np.array([radius(g) < 1.0 for g in grid])
    if not stable.any():
        raise ScenarioError('simulation.control_period: no coupling gain stabilizes the sampled '
                            'loop at this control period')
    first = int(np.argmax(stable))
    after = np.nonzero(~stable[first:])[0]
    if len(after) == 0:
        return float('inf')
    lo, hi = grid[first + after[0] - 1], grid[first + after[0]]
    for _ in range(60):
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(mid) < 1.0 else (lo, mid)
    return float(lo)


def zoh_gain_cap(topology: Topology, g_crit: float,
                 margin: float = ZOH_GAIN_MARGIN) -> np.ndarray:
    """
    Per-agent cap on the total coupling gain for a sampled run, shape (N,).

    By Gershgorin, the eigenvalues of ``H`` seen by agent ``i`` lie in a disc of centre
    ``d_i + iota_i`` and radius ``d_i``, so ``|lambda| <= 2 d_i + iota_i`` with the healthy
    in-degree ``d_i``; keeping ``gain x |lambda|`` below ``margin x g_crit`` keeps the
    sampled loop inside its stability range.  A deviation from the paper, whose laws are
    continuous-time and uncapped.
    """
    bound = 2.0 * topology.in_degree() + topology.pinned().astype(float)
    bound = np.maximum(bound, 1.0)
    return margin * g_crit / bound


@dataclass(frozen=True)
class TheoremQuantities:
    """Quantities of Theorems 1-2 for the healthy graph and a fixed gain ``kappa``."""

    rho: Optional[float]
    lambda_max_sym_a: float
    theta: np.ndarray
    theta_min: float
    theta_max: float
    sym_theta_h_min_eig: float
    h_min_abs_eig: float
    h_max_abs_eig: float
    m_c_paper: float
    m_c_depth: float
    depth: int
    lyapunov_bound: float
    convergence_rate: float
    paper_rate_printed: float
    divergence_rate: float
    condition_paper: bool
    condition_depth: bool


def theorem_quantities(plant: Plant, topology: Topology, design: GainDesign, kappa: float,
                       failure_rate: float, repair_rate: float,
                       rho: Optional[float] = None) -> TheoremQuantities:
    """
    Evaluate Theorems 1 and 2 on the healthy graph with all gains equal to ``kappa``.

    ``Theta`` is Lemma 1's construction scaled so that ``sym(Theta H) > k* I`` as the proof
    of Theorem 1 requires.  From eq. (V2) of the proof,
    ``V1' <= c |xi|^2`` with
    ``c = k* (-kappa theta_min + theta_max^2) + 2 sqrt(N) rho lmax(P) lmax(H) lmin(H) kappa
    theta_max``; the guaranteed decay rate of ``V1`` is ``-c / (kappa theta_max lmax(P))``.
    The paper's printed expression (rela) is reported beside it as printed.  The divergence
    rate of an isolated agent is ``lmax(sym A) / 2 + rho`` (Theorem 2 with all arcs removed).
    ``m_c = (mu / (lambda + mu))^N`` is the paper's bound on the fraction of time a path is up;
    ``m_c_depth`` uses the healthy graph's depth instead of ``N``.
    """
    n = topology.n_agents
    if rho is None:
        rho = plant.lipschitz
    rho_val = 0.0 if rho is None else float(rho)
    live = np.ones(topology.n_arcs, dtype=bool)
    weights, iota = mapped_weights(topology, live, np.ones(n, dtype=bool), 'ntm')
    _, _, h_mat = laplacian_matrices(topology, weights, iota)
    theta = theta_for(h_mat)
    sym_min = float(np.linalg.eigvalsh(theta @ h_mat + h_mat.T @ theta).min())
    theta = theta * (1.01 * design.k_star / sym_min)  # sym(Theta H) > k* I
    sym_min = float(np.linalg.eigvalsh(theta @ h_mat + h_mat.T @ theta).min())
    th = np.diag(theta)
    abs_eigs = np.abs(np.linalg.eigvals(h_mat))
    lp = float(np.linalg.eigvalsh(design.P).max())
    k_s = design.k_star
    pert = 2.0 * np.sqrt(n) * rho_val * lp * abs_eigs.max() * abs_eigs.min()
    c = k_s * (-kappa * th.min() + th.max() ** 2) + pert * kappa * th.max()
    conv = -c / (kappa * th.max() * lp)
    printed = (2.0 / (kappa * th.max())) * (-kappa * kappa * th.min() + kappa * th.max() ** 2) \
        + 2.0 * pert
    lam_sym = 0.5 * float(np.linalg.eigvalsh(plant.A + plant.A.T).max())
    div = lam_sym + rho_val
    p_up = repair_rate / (failure_rate + repair_rate)
    depth = union_depth(topology)
    m_c = p_up ** n
    m_c_depth = p_up ** depth
    return TheoremQuantities(
        rho=rho, lambda_max_sym_a=lam_sym, theta=th, theta_min=float(th.min()),
        theta_max=float(th.max()), sym_theta_h_min_eig=sym_min,
        h_min_abs_eig=float(abs_eigs.min()), h_max_abs_eig=float(abs_eigs.max()),
        m_c_paper=m_c, m_c_depth=m_c_depth, depth=depth, lyapunov_bound=float(c),
        convergence_rate=float(conv), paper_rate_printed=float(printed),
        divergence_rate=float(div),
        condition_paper=bool(conv > (1 - m_c) / m_c * div),
        condition_depth=bool(conv > (1 - m_c_depth) / m_c_depth * div))


@dataclass(frozen=True, eq=False)
class ObserverDesign:
    """
    Gains of the distributed observer (Sec. 5.2), the dual of :class:`GainDesign`.

    Attributes
    ----------
    K : ndarray, shape (n, p)
        ``A - k_star K C`` is Hurwitz.
    P : ndarray, shape (n, n)
        Symmetric positive definite, ``sym(P (A - k_star K C)) = -k_star I``.
    calK : ndarray, shape (n, p)
        ``P^-1 C^T K^T P^2 K``: the observer gain acting on the output error ``zeta``.
    k_star : float

    """

    K: np.ndarray
    P: np.ndarray
    calK: np.ndarray
    k_star: float
    C: np.ndarray = None

    def closed_loop(self, A: np.ndarray, B: Optional[np.ndarray] = None) -> np.ndarray:
        """Return ``A - k_star K C``."""
        return A - self.k_star * self.K @ self.C

    def lyapunov_residual(self, A: np.ndarray, B: Optional[np.ndarray] = None) -> float:
        """Max-abs residual of ``sym(P (A - k* K C)) + k* I``."""
        acl = self.closed_loop(A)
        res = self.P @ acl + acl.T @ self.P + self.k_star * np.eye(A.shape[0])
        return float(np.max(np.abs(res)))

    def output(self, x: np.ndarray) -> np.ndarray:
        """Return what the coupling compares: the outputs ``C x`` (``x`` of shape (..., n))."""
        return np.asarray(x, dtype=float) @ self.C.T

    def output_dim(self, n: int) -> int:
        """Return the number of outputs ``p``."""
        return int(self.C.shape[0])

    def injection(self, B: Optional[np.ndarray] = None) -> np.ndarray:
        """``calK`` (n x p): what ``gain x zeta`` adds to the estimate's derivative."""
        return self.calK

    def state_injection(self, B: Optional[np.ndarray] = None) -> np.ndarray:
        """``calK C`` (n x n): the injection as a map of the full estimation coupling ``xi``."""
        return self.calK @ self.C

    @property
    def omega_weight(self) -> np.ndarray:
        """
        ``K^T P K`` (p x p): ``omega = ||K zeta||_P^2``, ``zeta`` the output coupling error.

        The paper writes ``||zeta||_P^2`` with ``zeta`` in output space and ``P`` n x n; we
        read it through ``K`` (n x p), the dual of ``xi^T P xi``.
        """
        return self.K.T @ self.P @ self.K


def observability_matrix(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``[C; C A; ...; C A^(n-1)]``."""
    n = A.shape[0]
    blocks, cur = [], np.asarray(C, dtype=float)
    for _ in range(n):
        blocks.append(cur)
        cur = cur @ A
    return np.vstack(blocks)


def design_observer_gains(plant: Plant, C: np.ndarray, k_star: float = DEFAULT_K_STAR,
                          q_weight: Optional[np.ndarray] = None,
                          r_weight: Optional[np.ndarray] = None) -> ObserverDesign:
    """
    Design the observer gains of Corollary 2 by duality with :func:`design_gains`.

    The paper prints ``calK = P^-1 C^T K^T P^2 K C``, an ``n x n`` matrix, yet applies it to
    ``zeta`` (``p`` outputs).  We read the trailing ``C`` as belonging to ``zeta``:
    ``calK = P^-1 C^T K^T P^2 K`` (``n x p``), so that ``P calK C = (P K C)^T (P K C)`` is
    symmetric positive semi-definite, the exact dual of ``P B K K^T B^T P`` in the control
    law.  ``K`` is the transposed LQR gain of ``(A^T, C^T)`` divided by ``k_star``.

    Raises
    ------
    ValueError
        If ``(C, A)`` is not observable, ``C`` has the wrong width, or ``k_star <= 0``.

    """
    import scipy.linalg as sla  # lazy, as in design_gains
    A = plant.A
    C = np.atleast_2d(np.asarray(C, dtype=float))
    n = plant.n
    if C.shape[1] != n:
        raise ValueError(f'observer.C: needs {n} columns (the state dimension), got {C.shape}')
    if not k_star > 0:
        raise ValueError(f'k_star must be positive, got {k_star}')
    rank = np.linalg.matrix_rank(observability_matrix(A, C))
    if rank < n:
        raise ValueError(f'observer.C: (C, A) is not observable (observability rank {rank} '
                         f'< {n}); measure more of the state')
    p = C.shape[0]
    q = np.eye(n) if q_weight is None else np.asarray(q_weight, dtype=float)
    r = np.eye(p) if r_weight is None else np.asarray(r_weight, dtype=float)
    x = sla.solve_continuous_are(A.T, C.T, q, r)
    K = np.linalg.solve(r, C @ x).T / k_star
    acl = A - k_star * K @ C
    P = sla.solve_continuous_lyapunov(acl.T, -k_star * np.eye(n))
    P = 0.5 * (P + P.T)
    calK = np.linalg.solve(P, C.T @ K.T @ P @ P @ K)
    return ObserverDesign(K=K, P=P, calK=calK, k_star=float(k_star), C=C)


#: Scalar loop gains scanned by :func:`decay_rate_limit`.
DECAY_GAIN_GRID = (1e-3, 1e4, 300)


@dataclass(frozen=True)
class DecayLimit:
    """
    How fast one agent's error can decay when reachable, against how fast it grows when not.

    Attributes
    ----------
    open_loop_growth : float
        ``max Re eig(A)`` [1/s]: growth of a cut-off agent's error (linear part).
    best_closed_loop_decay : float
        ``-min_g max Re eig(A - g M)`` [1/s], ``M`` the design's injection as a map of the
        full coupling error (``B calK`` or ``calK C``), over the scanned gains ``g``.
    gain_at_best : float
        The scalar loop gain ``g`` that attains it.
    break_even_reachable_fraction : float
        ``growth / (growth + decay)``: an agent reachable a smaller fraction of the time
        cannot converge under the mapping, whatever its gain (linear-part estimate).

    """

    open_loop_growth: float
    best_closed_loop_decay: float
    gain_at_best: float
    break_even_reachable_fraction: float


def decay_rate_limit(plant: Plant, design) -> DecayLimit:
    """
    Best decay rate any scalar loop gain gives, and the reachable fraction it needs.

    The slowest mode of ``A - g M`` stops improving as ``g`` grows (it tends to the loop's
    transmission zeros), so a larger coupling gain does not buy an arbitrary rate.
    """
    from scipy.optimize import minimize_scalar  # lazy, as scipy.linalg in design_gains
    inj = design.state_injection(plant.B)

    def slowest(log_g: float) -> float:
        return float(np.max(np.linalg.eigvals(plant.A - np.exp(log_g) * inj).real))

    grid = np.log(np.geomspace(*DECAY_GAIN_GRID))
    slow = np.array([slowest(lg) for lg in grid])
    i = int(np.argmin(slow))
    # The optimum is often a kink where two modes cross: refine between the grid neighbours.
    bounds = (grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)])
    fine = minimize_scalar(slowest, bounds=bounds, method='bounded',
                           options={'xatol': 1e-10})
    log_best = float(fine.x) if fine.fun < slow[i] else float(grid[i])
    growth = float(np.max(np.linalg.eigvals(plant.A).real))
    best = -slowest(log_best)
    if growth <= 0:
        frac = 0.0  # a cut-off agent does not diverge: any reachable fraction will do
    elif best <= 0:
        frac = 1.0  # no gain makes the loop decay
    else:
        frac = growth / (growth + best)
    return DecayLimit(open_loop_growth=growth, best_closed_loop_decay=best,
                      gain_at_best=float(np.exp(log_best)),
                      break_even_reachable_fraction=frac)
