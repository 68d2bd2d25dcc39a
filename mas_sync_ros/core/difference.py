"""
The one measure by which a run is compared with another run or with the simulation.

The spawner's reference check (:mod:`mas_sync_ros.core.reference`: a lockstep run against
the sampled simulation of its links), ``summary.json`` ``verdict.largest_difference``,
``mas-sync compare`` and its ``difference.png`` all report :func:`error_difference`, by the
name :data:`DIFFERENCE_NAME` and the formula :data:`DIFFERENCE_FORMULA`.

Per record and agent it is the largest component of the difference of the two errors
(``e_i = x_i - x0``: the tracking error, or an observer's estimation error), relative to
``max(1, |x0|)`` with ``x0`` the reference run's leader state: the agents' states are about
as large as the leader's (an unbounded reference grows), and their rounding scales with it.
The leader is agent 0, measured by its own state ``x0``.  The figure is dimensionless.
"""

from __future__ import annotations

from typing import NamedTuple, Optional, Tuple

import numpy as np

#: The measure's name, as every output that reports it says it.
DIFFERENCE_NAME = 'relative error difference'
#: Its formula (a: the run, b: the reference; the largest component, the leader as x0).
DIFFERENCE_FORMULA = '|e_a - e_b| / max(1, |x0|)'
#: Record times of two runs are the same when this close, [s].
TIME_MATCH_S = 1e-9


def describe(value: float) -> str:
    """Return ``largest relative error difference |e_a - e_b| / max(1, |x0|) 1.01e-14``."""
    return f'largest {DIFFERENCE_NAME} {DIFFERENCE_FORMULA} {value:.3g}'


def common_records(t_a: np.ndarray, t_b: np.ndarray,
                   match_s: float = TIME_MATCH_S) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return the indices of the records two runs have in common, matched by time.

    Parameters
    ----------
    t_a, t_b : ndarray, shape (R_a,), (R_b,)
        The record times of each run, increasing, [s].
    match_s : float
        Two times closer than this are one record, [s].

    Returns
    -------
    ia, ib : ndarray of int64
        ``t_a[ia]`` and ``t_b[ib]`` are the common records, in time order.

    """
    t_a = np.asarray(t_a, dtype=float)
    t_b = np.asarray(t_b, dtype=float)
    j = np.searchsorted(t_b, t_a - match_s)
    inside = j < len(t_b)
    near = np.zeros(len(t_a), dtype=bool)
    near[inside] = np.abs(t_b[j[inside]] - t_a[inside]) <= match_s
    return np.flatnonzero(near).astype(np.int64), j[near].astype(np.int64)


def error_difference(e_a: np.ndarray, e_b: np.ndarray, x0_a: np.ndarray,
                     x0_b: np.ndarray) -> np.ndarray:
    """
    Return the relative error difference of two runs per record and agent.

    Parameters
    ----------
    e_a, e_b : ndarray, shape (R, N, n)
        The agents' errors ``x_i - x0`` of the run and of the reference at the same R
        record times (state units); NaN where an agent did not report.
    x0_a, x0_b : ndarray, shape (R, n)
        The leader's state in each (state units); NaN where it did not report.

    Returns
    -------
    ndarray, shape (R, N + 1)
        Column 0 the leader, ``max_k |x0_a,k - x0_b,k| / max(1, |x0_b|)``; column i the
        agent i, ``max_k |e_a,ik - e_b,ik| / max(1, |x0_b|)`` (``|.|`` of ``x0_b`` the
        Euclidean norm); dimensionless.  NaN where either run misses the agent.

    """
    e_a, e_b = np.asarray(e_a, dtype=float), np.asarray(e_b, dtype=float)
    x0_a, x0_b = np.asarray(x0_a, dtype=float), np.asarray(x0_b, dtype=float)
    if e_a.shape != e_b.shape or x0_a.shape != x0_b.shape or e_a.ndim != 3 \
            or x0_a.shape != (e_a.shape[0], e_a.shape[2]):
        raise ValueError(f'error_difference: errors {e_a.shape} and {e_b.shape}, leader '
                         f'states {x0_a.shape} and {x0_b.shape}: not the same records')
    scale = np.maximum(1.0, np.linalg.norm(x0_b, axis=1))
    out = np.empty((e_a.shape[0], e_a.shape[1] + 1))
    with np.errstate(invalid='ignore'):
        # A missing agent is NaN in all its components: max keeps it NaN.
        out[:, 0] = np.abs(x0_a - x0_b).max(axis=1, initial=0.0) / scale
        out[:, 1:] = np.abs(e_a - e_b).max(axis=2, initial=0.0) / scale[:, None]
    return out


class Largest(NamedTuple):
    """Where a difference (:func:`error_difference`) is largest."""

    #: The largest difference, dimensionless.
    value: float
    #: Its record (row of the difference).
    record: int
    #: Its agent (0: the leader).
    agent: int


def largest(difference: np.ndarray) -> Optional[Largest]:
    """
    Return the largest of a difference (:func:`error_difference`), missing agents left out.

    None when every agent-record is missing.
    """
    difference = np.asarray(difference, dtype=float)
    present = ~np.isnan(difference)
    if not present.any():
        return None
    r, a = np.unravel_index(int(np.argmax(np.where(present, difference, -np.inf))),
                            difference.shape)
    return Largest(float(difference[r, a]), int(r), int(a))
