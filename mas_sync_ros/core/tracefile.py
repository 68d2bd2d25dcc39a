"""
The trace format shared by the simulator and the distributed monitor.

A run directory holds:

* ``trace.csv`` or ``trace.parquet``: one row per agent per recorded time, agent 0 being the
  leader, columns ``t, agent, x1..xn, e1..en, error_norm, relative_error, gain, reachable,
  reachable_true`` (``e = x_i - x0``; the leader's ``e`` is 0 and its gain is empty (CSV) or
  null (Parquet); an agent that did not report at a recorded time has no row then).  The CSV
  file is appended and flushed record by record, so an interrupted run keeps what it wrote
  (the monitor writes CSV for that reason); the Parquet file (pyarrow; ``t`` and the states
  float64, ``agent`` int64, the reachability columns int8) is written in row groups of
  :data:`PARQUET_ROW_GROUP_ROWS` rows and is readable once closed.  The simulator picks the
  format by size (:func:`choose_trace_format`); :func:`read_trace` reads either.
* ``links.json``: the link schedule that was used (replayable with ``links.model: scripted``).
* ``summary.json``: the figures of the run (see :mod:`mas_sync_ros.core.metrics`).

Both writers of a trace, the simulator (``core.metrics.write_run``) and the monitor node, build
a :class:`TraceRecord` per recorded time and hand it to :class:`TraceWriter`: the rows, their
columns and the formatting of every cell exist once, here, for both formats.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
import json
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, TextIO, Tuple, Union

import numpy as np

from .errors import RunDataError

TRACE_FILE = 'trace.csv'
PARQUET_TRACE_FILE = 'trace.parquet'
#: ``auto`` chooses by size (:func:`choose_trace_format`).
TRACE_FORMATS = ('auto', 'csv', 'parquet')
#: ``auto`` writes Parquet from this many rows (agents + 1 times records) on: below it CSV
#: costs a few seconds at most (about 20 us a row here) and stays readable as text.
AUTO_PARQUET_MIN_ROWS = 250_000
#: Rows per Parquet row group: what the writer holds in memory at most (about 30 MB for a
#: 4-state plant), whatever the number of records.
PARQUET_ROW_GROUP_ROWS = 262_144
#: Parquet column compression (zstd: a third smaller than snappy here at the same speed).
PARQUET_COMPRESSION = 'zstd'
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


def choose_trace_format(trace_format: str, n_rows: int) -> str:
    """
    Return ``'csv'`` or ``'parquet'`` for a trace of ``n_rows`` rows.

    ``auto``: Parquet from :data:`AUTO_PARQUET_MIN_ROWS` rows on, CSV below.
    """
    if trace_format not in TRACE_FORMATS:
        raise ValueError(f'trace format must be one of {TRACE_FORMATS}, got {trace_format!r}')
    if trace_format == 'auto':
        return 'parquet' if n_rows >= AUTO_PARQUET_MIN_ROWS else 'csv'
    return trace_format


def trace_file(trace_format: str) -> str:
    """Return the file name of a trace in the format ``'csv'`` or ``'parquet'``."""
    return PARQUET_TRACE_FILE if trace_format == 'parquet' else TRACE_FILE


def trace_path(run_dir: Union[str, Path]) -> Path:
    """Return a run directory's trace: ``trace.parquet`` if there is one, else ``trace.csv``."""
    run_dir = Path(run_dir)
    parquet = run_dir / PARQUET_TRACE_FILE
    return parquet if parquet.is_file() else run_dir / TRACE_FILE


def _record_block(record: TraceRecord, n: int) -> np.ndarray:
    """Return the rows of one record as floats ``(1 + reporting agents, 2 + 2 n + 5)``."""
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
    return block


def _csv_lines(block: np.ndarray) -> str:
    """
    Return the CSV text of a record's rows (``_record_block``), a newline after each.

    Every value as ``repr`` of its float (the shortest text that reads back exactly), the
    agent id and the two reachability columns as integers, NaN as an empty cell.  The rows
    go through ``tolist`` and ``map(repr, ...)`` once instead of one numpy scalar per cell:
    a 1000-agent record was a twentieth of a second of the monitor's time this way.
    """
    lines = []
    for row in block.tolist():
        lines.append(f'{row[0]!r},{int(row[1])},{",".join(map(repr, row[2:-2]))},'
                     f'{int(row[-2])},{int(row[-1])}')
    # 'nan' is the repr of NaN only (no other cell holds letters but 'inf'): empty cells.
    return '\n'.join(lines).replace('nan', '') + '\n'


def pyarrow_modules():
    """Return ``(pyarrow, pyarrow.parquet)``, or raise ImportError with what to install."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError as exc:  # an optional dependency, as matplotlib for report
        raise ImportError(f'{PARQUET_TRACE_FILE} needs pyarrow (scripts/setup_env.sh installs '
                          'it; pip install pyarrow)') from exc
    return pyarrow, pyarrow.parquet


class _ParquetSink:
    """Row groups of :data:`PARQUET_ROW_GROUP_ROWS` rows into one Parquet file."""

    def __init__(self, path: Path, n_state: int) -> None:
        self._pa, pq = pyarrow_modules()
        pa = self._pa
        names = trace_columns(n_state)
        types = ([pa.float64(), pa.int64()] + [pa.float64()] * (2 * n_state + 3)
                 + [pa.int8(), pa.int8()])
        self._schema = pa.schema([pa.field(c, ty) for c, ty in zip(names, types)])
        # No dictionary encoding: the states hardly repeat, and trying it doubled the time.
        self._writer = pq.ParquetWriter(str(path), self._schema, use_dictionary=False,
                                        compression=PARQUET_COMPRESSION)
        self._blocks: List[np.ndarray] = []
        self._rows = 0

    def add(self, block: np.ndarray) -> None:
        self._blocks.append(block)
        self._rows += len(block)
        if self._rows >= PARQUET_ROW_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        if not self._blocks:
            return
        pa = self._pa
        data = np.concatenate(self._blocks)
        self._blocks, self._rows = [], 0
        gain = data[:, -3]
        arrays = ([pa.array(data[:, 0]), pa.array(data[:, 1].astype(np.int64))]
                  + [pa.array(data[:, c]) for c in range(2, data.shape[1] - 3)]
                  + [pa.array(gain, mask=np.isnan(gain)),
                     pa.array(data[:, -2].astype(np.int8)),
                     pa.array(data[:, -1].astype(np.int8))])
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self._schema))

    def close(self) -> None:
        self._flush()
        self._writer.close()


class TraceWriter:
    """
    Append-only trace writer: ``*.parquet`` as Parquet, anything else as CSV.

    CSV is flushed after every record; Parquet is written a row group at a time and is
    complete once closed.
    """

    def __init__(self, path: Union[str, Path], n_state: int) -> None:
        self._path = Path(path)
        self._n = n_state
        self._parquet: Optional[_ParquetSink] = None
        self._fh: Optional[TextIO] = None
        if self._path.suffix == '.parquet':
            self._parquet = _ParquetSink(self._path, n_state)
        else:
            self._fh = open(self._path, 'w', newline='')
            self._fh.write(','.join(trace_columns(n_state)) + '\n')
            self._fh.flush()

    def write(self, record: TraceRecord) -> None:
        """Write the leader's row and one row per agent that reported (CSV: then flush)."""
        block = _record_block(record, self._n)
        if self._parquet is not None:
            self._parquet.add(block)
            return
        self._fh.write(_csv_lines(block))
        self._fh.flush()

    def close(self) -> None:
        """Close the file (Parquet: write what is buffered and the footer)."""
        if self._parquet is not None:
            self._parquet.close()
        else:
            self._fh.close()

    def __enter__(self) -> 'TraceWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


#: Largest arrays :func:`read_trace` builds, [bytes] (a 1000-agent, 6000-record run of a
#: 4-state plant needs 0.6 GB): beyond, the trace is refused with its size, not allocated.
MAX_TRACE_ARRAY_BYTES = 4 << 30
#: Summary keys the readers of a run use, with the JSON types they must have (None allowed
#: for all but ``n_agents``); other keys are not checked.
SUMMARY_TYPES = {
    'scenario': str, 'seed': int, 'mode': str, 'protocol': str, 'gain': str,
    'observer': bool, 'state_labels': list, 'n_agents': int, 'records': int,
    'horizon_s': float, 'simulated_s': float, 'record_period_s': float,
    'missing_records': list, 'diverged': bool, 'degraded': bool, 'degraded_reasons': list,
    'lateness': dict, 'reference_check': dict, 'foreign_writers': dict,
}


def _damaged(path: Path, why: str) -> RunDataError:
    return RunDataError(f'{path}: {why}')


def _csv_columns(path: Path) -> Tuple[List[str], Callable[[int], np.ndarray]]:
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
            rows = []
            for r in reader:
                if not r:
                    continue
                if len(r) != len(header):
                    raise _damaged(path, f'line {reader.line_num}: {len(r)} cells, the header '
                                   f'has {len(header)}')
                try:
                    rows.append([float(c) if c != '' else np.nan for c in r])
                except ValueError:
                    raise _damaged(path, f'line {reader.line_num}: a cell is not a number') \
                        from None
        except StopIteration:
            raise _damaged(path, 'empty (no header): not a trace') from None
        except (csv.Error, UnicodeDecodeError) as exc:
            raise _damaged(path, f'not a CSV trace ({exc})') from None
    data = np.array(rows, dtype=float).reshape(-1, len(header))
    return header, lambda k: data[:, k]


def _parquet_columns(path: Path) -> Tuple[List[str], Callable[[int], np.ndarray]]:
    pa, pq = pyarrow_modules()
    try:
        pf = pq.ParquetFile(str(path))
    except (pa.ArrowException, OSError) as exc:
        raise _damaged(path, f'not a Parquet trace ({exc})') from None
    header = list(pf.schema_arrow.names)

    def column(k: int) -> np.ndarray:  # read when needed: one column in memory at a time
        try:
            return pf.read(columns=[header[k]]).column(0).to_numpy().astype(float)
        except (pa.ArrowException, OSError, ValueError, TypeError) as exc:
            raise _damaged(path, f'column {header[k]!r} cannot be read ({exc})') from None

    return header, column


def read_trace(path: Union[str, Path], n_agents: Optional[int] = None) -> dict:
    """
    Read a trace (``trace.csv``, ``trace.parquet`` or a run directory holding one).

    Parameters
    ----------
    path : str or Path
        The trace, or its run directory.
    n_agents : int, optional
        The run's number of agents (``summary.json``'s): a larger agent id is refused.
        Without it, ids up to the most agents a scenario may have.

    Returns
    -------
    dict
        ``t (R,)``, ``x (R, N+1, n)``, ``e (R, N+1, n)``, ``error_norm (R, N+1)``,
        ``gain``, ``reachable``, ``reachable_true`` (each ``(R, N+1)``), ``columns``; missing
        rows (an agent that did not report) and empty gains are NaN.

    Raises
    ------
    RunDataError
        The file is not a trace: no header or not the trace's columns, no agent row, a cell
        that is not a number, a time that is not finite, an agent id that is not one of
        ``0..n_agents``, or arrays larger than :data:`MAX_TRACE_ARRAY_BYTES`.

    """
    from .scenario import MAX_AGENTS  # the bound of a scenario's agent count
    path = Path(path)
    if path.is_dir():
        path = trace_path(path)
    header, column = (_parquet_columns(path) if path.suffix == '.parquet'
                      else _csv_columns(path))
    n_state = sum(1 for h in header if h.startswith('x'))
    if n_state < 1 or header != trace_columns(n_state):
        raise _damaged(path, f'its columns are not a trace\'s ({", ".join(header[:4])}, ...)')
    t_col, agent_col = column(0), column(1)
    if not np.all(np.isfinite(t_col)):
        raise _damaged(path, f'row {int(np.argmin(np.isfinite(t_col))) + 1}: time '
                       'is not a finite number')
    limit = MAX_AGENTS if n_agents is None else int(n_agents)
    bad = ~((agent_col >= 0) & (agent_col <= limit) & (agent_col == np.round(agent_col)))
    if bad.any():
        k = int(np.argmax(bad))
        raise _damaged(path, f'row {k + 1}: agent id {agent_col[k]:g} is not one of 0..{limit}')
    if not np.any(agent_col > 0):
        raise _damaged(path, 'no agent row: the run recorded nothing')
    times = np.unique(t_col)
    n_agents = int(agent_col.max())
    size = len(times) * (n_agents + 1) * (2 * n_state + 5) * 8
    if size > MAX_TRACE_ARRAY_BYTES:
        raise _damaged(path, f'{len(times)} record times of {n_agents} agents need '
                       f'{size / 2**30:.1f} GiB of arrays (at most '
                       f'{MAX_TRACE_ARRAY_BYTES / 2**30:g} GiB)')
    ti = np.searchsorted(times, t_col)
    ai = agent_col.astype(int)
    shape = (len(times), n_agents + 1)
    out = {'t': times, 'columns': header}
    for name, first in (('x', 2), ('e', 2 + n_state)):
        arr = np.full(shape + (n_state,), np.nan)
        for k in range(n_state):
            arr[ti, ai, k] = column(first + k)
        out[name] = arr
    for k, name in enumerate(['error_norm', 'relative_error', 'gain', 'reachable',
                              'reachable_true']):
        arr = np.full(shape, np.nan)
        arr[ti, ai] = column(2 + 2 * n_state + k)
        out[name] = arr
    return out


def read_summary(run_dir: Union[str, Path], required: bool = False) -> Dict[str, Any]:
    """
    Read a run directory's ``summary.json`` and check the keys its readers use.

    Parameters
    ----------
    run_dir : str or Path
        The run directory.
    required : bool
        Whether a missing file is an error (else ``{}``).

    Returns
    -------
    dict
        The summary.

    Raises
    ------
    RunDataError
        The file is not JSON, not an object, or a key of :data:`SUMMARY_TYPES` has another
        type (``n_agents`` must be an agent count).

    """
    from .scenario import MAX_AGENTS
    path = Path(run_dir) / SUMMARY_FILE
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        if required:
            raise _damaged(path, 'not found (is it a run directory?)') from None
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        raise _damaged(path, f'cannot be read ({exc})') from None
    try:
        summary = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise _damaged(path, f'not valid JSON ({str(exc)[:80]})') from None
    if not isinstance(summary, dict):
        raise _damaged(path, f'must be a JSON object, got {type(summary).__name__}')
    for key, kind in SUMMARY_TYPES.items():
        value = summary.get(key)
        if value is None:
            continue
        ok = isinstance(value, (int, float)) if kind is float else isinstance(value, kind)
        if isinstance(value, bool) and kind is not bool:
            ok = False
        if not ok:
            raise _damaged(path, f'{key}: must be {kind.__name__}, got {value!r:.40}')
    n_agents = summary.get('n_agents')
    if n_agents is not None and not 1 <= n_agents <= MAX_AGENTS:
        raise _damaged(path, f'n_agents: {n_agents} is not one of 1..{MAX_AGENTS}')
    return summary


def read_run(run_dir: Union[str, Path]) -> Tuple[Dict[str, Any], dict]:
    """
    Return a run directory's summary (``{}`` without one) and its trace, checked together.

    The trace's agent ids are checked against the summary's ``n_agents``
    (:func:`read_trace`, :func:`read_summary`; both raise :class:`RunDataError`).
    """
    summary = read_summary(run_dir)
    return summary, read_trace(trace_path(run_dir), summary.get('n_agents'))
