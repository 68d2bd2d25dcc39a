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
