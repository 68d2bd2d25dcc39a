"""
The trace format shared by the simulator and (later) the distributed monitor.

A run directory holds:

* ``trace.csv``: one row per agent per recorded time, agent 0 being the leader, columns
  ``t, agent, x1..xn, e1..en, error_norm, relative_error, gain, reachable, reachable_true``
  (``e = x_i - x0``; the leader's ``e`` is 0 and its gain is empty).  Rows are appended as
  they are produced, so an interrupted run keeps what it wrote.
* ``links.json``: the link schedule that was used (replayable with ``links.model: scripted``).
* ``summary.json``: the figures of the run (see :mod:`mas_sync_ros.core.metrics`).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import List, TextIO, Union

import numpy as np

TRACE_FILE = 'trace.csv'
LINKS_FILE = 'links.json'
SUMMARY_FILE = 'summary.json'


def trace_columns(n_state: int) -> List[str]:
    """Header of ``trace.csv`` for a plant of state dimension ``n_state``."""
    return (['t', 'agent'] + [f'x{k + 1}' for k in range(n_state)]
            + [f'e{k + 1}' for k in range(n_state)]
            + ['error_norm', 'relative_error', 'gain', 'reachable', 'reachable_true'])


class TraceWriter:
    """Append-only writer of ``trace.csv`` that flushes after every block of rows."""

    def __init__(self, path: Union[str, Path], n_state: int) -> None:
        self._path = Path(path)
        self._n = n_state
        self._fh: TextIO = open(self._path, 'w', newline='')
        self._fh.write(','.join(trace_columns(n_state)) + '\n')
        self._fh.flush()

    def write_block(self, t: float, x0: np.ndarray, e: np.ndarray, gain: np.ndarray,
                    believed: np.ndarray, true: np.ndarray) -> None:
        """Write the leader's row and one row per agent for time ``t``."""
        n_agents = e.shape[0]
        x = x0[None, :] + e
        err = np.linalg.norm(e, axis=1)
        ref = np.linalg.norm(x0)
        rel = err / ref if ref > 0 else np.full(n_agents, np.inf)
        block = np.empty((n_agents + 1, 2 + 2 * self._n + 5))
        block[0] = [t, 0, *x0, *np.zeros(self._n), 0.0, 0.0, np.nan, 1, 1]
        block[1:, 0] = t
        block[1:, 1] = np.arange(1, n_agents + 1)
        block[1:, 2:2 + self._n] = x
        block[1:, 2 + self._n:2 + 2 * self._n] = e
        block[1:, -5] = err
        block[1:, -4] = rel
        block[1:, -3] = gain
        block[1:, -2] = believed
        block[1:, -1] = true
        self.write_rows(block)

    def write_rows(self, block: np.ndarray) -> None:
        """Write raw rows (already in column order) and flush."""
        lines = []
        for row in block:
            cells = [repr(float(row[0])), str(int(row[1]))]
            cells += ['' if np.isnan(v) else repr(float(v)) for v in row[2:-2]]
            cells += [str(int(row[-2])), str(int(row[-1]))]
            lines.append(','.join(cells))
        self._fh.write('\n'.join(lines) + '\n')
        self._fh.flush()

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def __enter__(self) -> 'TraceWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_trace(path: Union[str, Path]) -> dict:
    """
    Read ``trace.csv`` into arrays indexed ``[time, agent]`` (agent 0 = leader).

    Returns
    -------
    dict
        ``t (R,)``, ``x (R, N+1, n)``, ``e (R, N+1, n)``, ``error_norm (R, N+1)``,
        ``gain``, ``reachable``, ``reachable_true`` (each ``(R, N+1)``); missing rows (an
        agent that did not report) are NaN.

    """
    path = Path(path)
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = [[float(c) if c != '' else np.nan for c in r] for r in reader if r]
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    n_state = sum(1 for h in header if h.startswith('x'))
    times = np.unique(data[:, 0])
    n_agents = int(np.nanmax(data[:, 1])) if len(data) else 0
    ti = np.searchsorted(times, data[:, 0])
    ai = data[:, 1].astype(int)
    shape = (len(times), n_agents + 1)
    out = {'t': times, 'columns': header}
    out['x'] = np.full(shape + (n_state,), np.nan)
    out['e'] = np.full(shape + (n_state,), np.nan)
    out['x'][ti, ai] = data[:, 2:2 + n_state]
    out['e'][ti, ai] = data[:, 2 + n_state:2 + 2 * n_state]
    for k, name in enumerate(['error_norm', 'relative_error', 'gain', 'reachable',
                              'reachable_true']):
        arr = np.full(shape, np.nan)
        arr[ti, ai] = data[:, 2 + 2 * n_state + k]
        out[name] = arr
    return out
