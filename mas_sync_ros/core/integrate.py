"""Fixed-step integration of a held input (zero-order hold), shared by simulator and nodes."""

from __future__ import annotations

from typing import Callable

import numpy as np

Rhs = Callable[[np.ndarray], np.ndarray]


def rk4_hold(rhs: Rhs, y: np.ndarray, period: float, substeps: int) -> np.ndarray:
    """
    Integrate ``y' = rhs(y)`` over ``period`` seconds with ``substeps`` classical RK4 steps.

    The input is held constant by the caller (it is baked into ``rhs``), which is the
    zero-order hold of a sampled controller.  Fixed steps make a run bit-for-bit repeatable
    and identical between the simulator and a follower node.
    """
    dt = period / substeps
    for _ in range(substeps):
        k1 = rhs(y)
        k2 = rhs(y + 0.5 * dt * k1)
        k3 = rhs(y + 0.5 * dt * k2)
        k4 = rhs(y + dt * k3)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y


def plant_hold(a_t: np.ndarray, f: Rhs, x: np.ndarray, v: np.ndarray, period: float,
               substeps: int) -> np.ndarray:
    """
    Integrate ``M`` plants ``x' = A x + f(x) + v`` over one period with ``v`` held.

    Parameters
    ----------
    a_t : ndarray, shape (n, n)
        ``A`` transposed (states are rows).
    f : callable
        The plant's nonlinearity on states ``(M, n)``.
    x : ndarray, shape (M, n)
        States at the start of the period.
    v : ndarray, shape (M, n) or (n,)
        The held input's effect on the derivative: ``B u`` (a plant node) or
        ``gain B calK zeta`` (a follower's own plant), [state units / s].
    period : float
        Hold period, [s].
    substeps : int
        RK4 steps per period.

    Returns
    -------
    ndarray, shape (M, n)
        The states one period later: what the simulator's sampled mode, a follower's
        internal plant and the ``plant`` node all compute, with the same code.

    """
    def rhs(y: np.ndarray) -> np.ndarray:
        # Plant.rhs (A y + f(y)) with the input's term, four times per RK4 step.
        return y @ a_t + f(y) + v

    return rk4_hold(rhs, x, period, substeps)
