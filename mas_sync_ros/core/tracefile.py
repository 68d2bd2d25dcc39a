"""
The trace format shared by the simulator and the distributed monitor.

A run directory holds:

* ``trace.csv``: one row per agent per recorded time, agent 0 being the leader, columns
  ``t, agent, x1..xn, e1..en, error_norm, relative_error, gain, reachable, reachable_true``
  (``e = x_i - x0``; the leader's ``e`` is 0 and its gain is empty; an agent that did not
  report at a recorded time has no row then).  Rows are appended as they are produced, so an
  interrupted run keeps what it wrote.
* ``links.json``: the link schedule that was used (replayable with ``links.model: scripted``).
* ``summary.json``: the figures of the run (see :mod:`mas_sync_ros.core.metrics`).

Both writers of a trace, the simulator (``core.metrics.write_run``) and the monitor node, build
a :class:`TraceRecord` per recorded time and hand it to :class:`TraceWriter`: the rows, their
columns and the formatting of every cell exist once, here.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import List, Mapping, Optional, TextIO, Tuple, Union

import numpy as np

TRACE_FILE = 'trace.csv'
LINKS_FILE = 'links.json'
SUMMARY_FILE = 'summary.json'


def trace_columns(n_state: int) -> List[str]:
    """Header of ``trace.csv`` for a plant of state dimension ``n_state``."""
    return (['t', 'agent'] + [f'x{k + 1}' for k in range(n_state)]
            + [f'e{k + 1}' for k in range(n_state)]
            + ['error_norm', 'relative_error', 'gain', 'reachable', 'reachable_true'])


@dataclass(frozen=True)
class TraceRecord:
    """
    One recorded time of a run: the leader's state and what every agent reported.

    Parameters
    ----------
    t : float
        Record time [s].
    x0 : numpy.ndarray
        Leader state, shape ``(n,)``.
    e : numpy.ndarray
        Agent errors ``x_i - x0``, shape ``(N, n)`` (rows of absent agents are not read).
    gain : numpy.ndarray
        Coupling gain each agent applied, shape ``(N,)`` (NaN: none, written empty).
    believed : numpy.ndarray
        Whether each agent believed itself reachable, bool ``(N,)``.
    true : numpy.ndarray
        Whether each agent could reach the leader (centralized answer), bool ``(N,)``.
    present : numpy.ndarray, optional
        Which agents reported, bool ``(N,)``; an absent agent gets no row.  None: all did.
    x : numpy.ndarray, optional
        Agent states as received, shape ``(N, n)``; None: ``x0 + e`` (the simulator integrates
        the error, which stays accurate when ``x0`` grows large).

    """

    t: float
    x0: np.ndarray
    e: np.ndarray
    gain: np.ndarray
    believed: np.ndarray
    true: np.ndarray
    present: Optional[np.ndarray] = None
    x: Optional[np.ndarray] = None

    @classmethod
    def from_states(cls, t: float, x0: np.ndarray,
                    reports: Mapping[int, Tuple[np.ndarray, float, bool]],
                    true: np.ndarray) -> 'TraceRecord':
        """
        Build the record of the agents that reported their state (the monitor's view).

        Parameters
        ----------
        t : float
            Record time [s].
        x0 : numpy.ndarray
            Leader state, shape ``(n,)``.
        reports : Mapping[int, tuple]
            Agent id (1..N) -> ``(state (n,), applied gain, believed reachable)``; an agent
            not in it did not report.
        true : numpy.ndarray
            Centralized reachability, bool ``(N,)`` (its length is N).

        """
        n_agents = len(true)
        x = np.full((n_agents, len(x0)), np.nan)
        gain = np.full(n_agents, np.nan)
        believed = np.zeros(n_agents, dtype=bool)
        present = np.zeros(n_agents, dtype=bool)
        for agent, (state, g, bel) in reports.items():
            x[agent - 1] = state
            gain[agent - 1] = g
            believed[agent - 1] = bel
            present[agent - 1] = True
        return cls(t=float(t), x0=np.asarray(x0, dtype=float), e=x - x0, gain=gain,
                   believed=believed, true=np.asarray(true, dtype=bool), present=present, x=x)

    @property
    def reported(self) -> np.ndarray:
        """Which agents reported, bool ``(N,)``."""
        if self.present is None:
            return np.ones(self.e.shape[0], dtype=bool)
        return np.asarray(self.present, dtype=bool)

    @property
    def states(self) -> np.ndarray:
        """Agent states ``(N, n)``."""
        return self.x0[None, :] + self.e if self.x is None else self.x

    @property
    def error_norm(self) -> np.ndarray:
        """``|x_i - x0|`` per agent, shape ``(N,)``; NaN for an absent agent."""
        return np.where(self.reported, np.linalg.norm(self.e, axis=1), np.nan)

    @property
    def relative_error(self) -> np.ndarray:
        """``|x_i - x0| / |x0|`` per agent (inf while ``x0 = 0``); NaN for an absent agent."""
        ref = float(np.linalg.norm(self.x0))
        with np.errstate(divide='ignore', invalid='ignore'):
            return self.error_norm / ref if ref > 0 else np.where(
                self.reported, np.inf, np.nan)


class TraceWriter:
    """Append-only writer of ``trace.csv`` that flushes after every record."""

    def __init__(self, path: Union[str, Path], n_state: int) -> None:
        self._path = Path(path)
        self._n = n_state
        self._fh: TextIO = open(self._path, 'w', newline='')
        self._fh.write(','.join(trace_columns(n_state)) + '\n')
        self._fh.flush()

    def write(self, record: TraceRecord) -> None:
        """Write the leader's row and one row per agent that reported, then flush."""
        n = self._n
        agents = np.flatnonzero(record.reported)
        block = np.empty((len(agents) + 1, 2 + 2 * n + 5))
        block[0] = [record.t, 0, *record.x0, *np.zeros(n), 0.0, 0.0, np.nan, 1, 1]
        block[1:, 0] = record.t
        block[1:, 1] = agents + 1
        block[1:, 2:2 + n] = record.states[agents]
        block[1:, 2 + n:2 + 2 * n] = record.e[agents]
        block[1:, -5] = record.error_norm[agents]
        block[1:, -4] = record.relative_error[agents]
        block[1:, -3] = record.gain[agents]
        block[1:, -2] = record.believed[agents]
        block[1:, -1] = record.true[agents]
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
