"""
The control laws (u1) and (u2)-(u3), vectorized over agents.

The follower node evaluates these for itself (``M = 1``), the simulator for all agents.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

GAIN_LAWS = ('fixed', 'adaptive')
#: ``ntm``: the paper's mapping; ``plain``: no mapping; ``hybrid``: the mapping for reachable
#: agents only (see :func:`~mas_sync_ros.core.graph.mapped_weights`).
PROTOCOLS = ('ntm', 'plain', 'hybrid')


def coupling_error(x_self: np.ndarray, x_src: np.ndarray, edge_dst: np.ndarray,
                   weights: np.ndarray, x_ref: np.ndarray, iota: np.ndarray) -> np.ndarray:
    """
    Local coupling error ``xi_i = sum_j beta_ij (x_j - x_i) + iota_i (x0 - x_i)``.

    Parameters
    ----------
    x_self : ndarray, shape (M, n)
        The agents' own samples.
    x_src : ndarray, shape (E, n)
        Neighbour samples, one per incoming arc, time-aligned with ``x_self``.
    edge_dst : ndarray of int, shape (E,)
        Receiving agent (``0..M-1``) of each arc.
    weights : ndarray, shape (E,)
        ``beta_ij`` of each arc (0 drops it).
    x_ref : ndarray, shape (n,) or (M, n)
        Leader sample (only used where ``iota > 0``).
    iota : ndarray, shape (M,)
        Pin weight (1 when the leader arc is up).

    Returns
    -------
    ndarray, shape (M, n)

    """
    x_self = np.asarray(x_self, dtype=float)
    m, n = x_self.shape
    w = np.asarray(weights, dtype=float)
    used = w != 0.0
    # count_nonzero, not np.any / np.zeros_like: these arrays are tiny (one follower: M = 1,
    # two or three arcs) and numpy's Python-level wrappers cost more than the arithmetic.
    if np.count_nonzero(used):
        dst = np.asarray(edge_dst)[used]
        terms = w[used, None] * (np.asarray(x_src, dtype=float)[used] - x_self[dst])
        if m == 1:
            # One receiver: summing the rows in arc order is what bincount does.
            xi = terms.sum(axis=0, keepdims=True)
        else:
            xi = np.empty((m, n))
            # bincount per state component: a scatter-add several times faster than add.at.
            for c in range(n):
                xi[:, c] = np.bincount(dst, weights=terms[:, c], minlength=m)
    else:
        xi = np.zeros((m, n))
    iota = np.asarray(iota, dtype=float)
    pinned = iota != 0.0
    if np.count_nonzero(pinned):
        ref = np.broadcast_to(np.asarray(x_ref, dtype=float), x_self.shape)
        xi[pinned] += iota[pinned, None] * (ref[pinned] - x_self[pinned])
    return xi


def omega(xi: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Instantaneous adaptive gain ``omega_i = xi_i^T P xi_i`` (eq. u3), shape (M,)."""
    return np.einsum('mi,ij,mj->m', xi, P, xi)


def coupling_gain(law: str, xi: np.ndarray, P: np.ndarray, kappa: np.ndarray,
                  gamma: np.ndarray, cap: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    """
    Total coupling gain of each agent and the adaptive rate ``d gamma / dt``.

    ``fixed``: ``kappa_i`` and rate 0 (the cap does not apply: a fixed gain is the user's
    choice, checked against the ZOH limit by the simulator's summary).  ``adaptive``:
    ``gamma_i + omega_i`` and rate ``omega_i``; with a ``cap`` (a deviation from the paper,
    needed under a zero-order hold) the total is clipped to ``cap_i``.
    """
    if law == 'fixed':
        total = np.broadcast_to(np.asarray(kappa, dtype=float), xi.shape[:1]).copy()
        return total, np.zeros(xi.shape[0])
    if law != 'adaptive':
        raise ValueError(f'gain law must be one of {GAIN_LAWS}, got {law!r}')
    rate = omega(xi, P)
    total = np.asarray(gamma, dtype=float) + rate
    if cap is not None:
        total = np.minimum(total, cap)
    return total, rate


def control_input(total_gain: np.ndarray, calK: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``u_i = gain_i calK xi_i``, shape (M, m)."""
    return total_gain[:, None] * (xi @ calK.T)


def advance_gamma(gamma: np.ndarray, rate: np.ndarray, dt: float,
                  cap: Optional[np.ndarray]) -> np.ndarray:
    """
    ``gamma`` after one hold period: exact integral of the held rate, clipped at the cap.

    Clipping is anti-windup: beyond the cap a larger ``gamma`` changes nothing applied and
    would only hide how large the gain really was.
    """
    out = np.asarray(gamma, dtype=float) + dt * rate
    if cap is not None:
        out = np.minimum(out, cap)
    return out
