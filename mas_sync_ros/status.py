"""
The live status of a distributed run: the spawner's status line and the monitor's diagnostics.

It reads what the nodes already write into the run directory, so it needs no ROS in the
spawner: the clock's log (``logs/clock.log``: the run's horizon in its first line, then the
start-up barrier's ``waiting for N`` and ``all nodes discovered`` lines) and the monitor's
``summary.json`` (rewritten atomically every 3 s: sim time, largest error, unreachable agents,
missing records, lateness).  The real-time factor is measured here, over the last
:data:`RATE_WINDOW_S` wall seconds of summaries, so the discovery time does not bias the ETA.

On a terminal the line is rewritten in place (carriage return); otherwise one plain line is
printed every :data:`PLAIN_PERIOD_S` seconds (CI logs).

    status = RunStatus(run_dir)
    line = StatusLine(sys.stdout)
    while running:
        line.show(status.poll())
    line.close()

The monitor node publishes the same figures on ``/diagnostics``: :func:`run_diagnostics` turns
its summary (the dict it writes to ``summary.json``) and its last record into one
:class:`Diagnostic` for the run and one per agent, and the node only converts them to
``diagnostic_msgs/DiagnosticArray`` (``ros/messages.py``).  Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import re
import sys
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, TextIO, Tuple

from .core.metrics import degradation
from .core.tracefile import read_summary

#: Wall seconds of summaries over which the real-time factor is measured.
RATE_WINDOW_S = 15.0
#: Seconds between plain lines when the output is not a terminal.
PLAIN_PERIOD_S = 5.0
#: The clock's log lines this reads (nodes/clock.py).
CLOCK_HEADER = re.compile(r'h = ([0-9.eE+-]+) s, (\d+) ticks')
CLOCK_WAITING = re.compile(r'start-up: waiting for (\d+)')
CLOCK_DISCOVERED = re.compile(r'(?:all nodes discovered|starting) after ([0-9.]+) s')


class RateWindow:
    """
    Sim seconds per wall second over the last ``window_s`` wall seconds of samples.

    Parameters
    ----------
    window_s : float
        Width of the window [s, wall]; the oldest sample kept is the newest one at least
        this old, so the rate spans at least ``window_s`` once the run is that old.

    """

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self.window_s = window_s
        self._samples: List[Tuple[float, float]] = []  # (wall [s], sim time [s])

    def add(self, wall_s: float, sim_s: float) -> None:
        """Add the sim time ``sim_s`` [s] reached at wall time ``wall_s`` [s]."""
        self._samples.append((float(wall_s), float(sim_s)))
        while len(self._samples) > 2 and self._samples[1][0] < wall_s - self.window_s:
            self._samples.pop(0)

    def rate(self) -> Optional[float]:
        """Return the real-time factor (None: fewer than two samples, or no wall time)."""
        if len(self._samples) < 2:
            return None
        (w0, t0), (w1, t1) = self._samples[0], self._samples[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else None


def _duration(seconds: float) -> str:
    """Format a duration as ``1h02m``, ``3m05s`` or ``42s``."""
    s = int(round(max(0.0, seconds)))
    if s >= 3600:
        return f'{s // 3600}h{s % 3600 // 60:02d}m'
    if s >= 60:
        return f'{s // 60}m{s % 60:02d}s'
    return f'{s}s'


class RunStatus:
    """
    Follows a run directory and describes the run's progress in one line.

    Parameters
    ----------
    run_dir : path
        The run directory (``summary.json`` and ``logs/`` inside).
    clock : callable, optional
        Wall clock [s] (``time.monotonic``; tests pass their own).
    waiting_for : str, optional
        What else the start waits for (the user's plants), said until the run is under way.

    """

    def __init__(self, run_dir: Path, clock: Callable[[], float] = time.monotonic,
                 waiting_for: str = '') -> None:
        self.run_dir = Path(run_dir)
        #: What the start also waits for, said until the run is under way ('': nothing more).
        self.waiting_for = waiting_for
        self._clock = clock
        self._started = clock()
        self._started_epoch = time.time()
        self._clock_log_pos = 0
        self._clock_tail = ''
        self.horizon_s: Optional[float] = None
        self.waiting_total: Optional[int] = None
        self.waiting: Optional[int] = None
        self.discovered_s: Optional[float] = None
        self.summary: Optional[Dict] = None
        self._summary_mtime: Optional[float] = None
        self._rate = RateWindow()

    def _read_clock_log(self) -> None:
        path = self.run_dir / 'logs' / 'clock.log'
        try:
            with open(path, 'r', errors='replace') as fh:
                fh.seek(self._clock_log_pos)
                text = fh.read()
                self._clock_log_pos = fh.tell()
        except OSError:
            return
        # Whole lines only: a line the clock is still writing waits for the next poll.
        text, _, self._clock_tail = (self._clock_tail + text).rpartition('\n')
        for line in text.splitlines():
            m = CLOCK_HEADER.search(line)
            if m and self.horizon_s is None:
                self.horizon_s = float(m.group(1)) * int(m.group(2))
            m = CLOCK_WAITING.search(line)
            if m:
                self.waiting = int(m.group(1))
                self.waiting_total = max(self.waiting_total or 0, self.waiting)
            m = CLOCK_DISCOVERED.search(line)
            if m:
                self.discovered_s = float(m.group(1))

    def _read_summary(self) -> None:
        path = self.run_dir / 'summary.json'
        try:
            mtime = path.stat().st_mtime
            if mtime < self._started_epoch - 1.0 or mtime == self._summary_mtime:
                return  # an older run's, or not rewritten since
            summary = read_summary(self.run_dir, required=True)
        except (OSError, ValueError):  # RunDataError included
            return  # absent, damaged, or (not atomically written) mid-write: next time
        self._summary_mtime = mtime
        self.summary = summary
        t = summary.get('simulated_s')
        if t is not None:
            self._rate.add(self._clock(), float(t))

    def real_time_factor(self) -> Optional[float]:
        """Sim seconds per wall second over the last :data:`RATE_WINDOW_S` (None: unknown)."""
        return self._rate.rate()

    def poll(self) -> str:
        """Read what is new and return the status line."""
        self._read_clock_log()
        self._read_summary()
        return self.line()

    def _starting(self, wall: float) -> str:
        """Return the status line before the first record."""
        if self.discovered_s is not None:
            return (f'discovered after {self.discovered_s:.1f} s; waiting for the first '
                    f'samples ({_duration(wall)})')
        if self.waiting is not None and self.waiting_total:
            ready = self.waiting_total - self.waiting
            return (f'discovery: {ready}/{self.waiting_total} ready, waiting for '
                    f'{self.waiting} ({_duration(wall)})')
        return f'starting the nodes ({_duration(wall)})'

    def line(self) -> str:
        """Return the status line from what was read so far."""
        wall = self._clock() - self._started
        s = self.summary
        if s is None or s.get('simulated_s') is None:
            also = f'; waiting for {self.waiting_for}' if self.waiting_for else ''
            return self._starting(wall) + also
        t = float(s['simulated_s'])
        horizon = s.get('horizon_s') or self.horizon_s
        parts = [f't {t:.2f}/{horizon:g} s ({100 * t / horizon:.0f} %)' if horizon
                 else f't {t:.2f} s']
        rtf = self.real_time_factor()
        if rtf is not None:
            parts.append(f'rtf {rtf:.2f}')
            if horizon and rtf > 0:
                parts.append(f'ETA {_duration((horizon - t) / rtf)}')
        err = s.get('final_max_error')
        parts.append(f'max error {err:.3g}' if err is not None else 'max error -')
        unreachable = s.get('final_unreachable_agents')
        if unreachable is not None:
            parts.append(f'unreachable {unreachable}/{s.get("n_agents", "?")}')
        missing = sum(int(v) for v in s.get('missing_records') or ())
        parts.append(f'missing {missing}')
        late = (s.get('lateness') or {}).get('fraction')
        if late is not None:
            parts.append(f'late {100 * late:.2f} %')
        return '  '.join(parts)


class StatusLine:
    """
    Shows a status line: rewritten in place on a terminal, a plain line now and then otherwise.

    Parameters
    ----------
    stream : text stream
        Where to write (``sys.stdout``).
    tty : bool, optional
        Whether ``stream`` is a terminal (``stream.isatty()`` if not given).
    period_s : float
        Seconds between plain lines (not a terminal).
    prefix : str
        Put before each line.
    clock : callable, optional
        Wall clock [s].

    """

    def __init__(self, stream: Optional[TextIO] = None, tty: Optional[bool] = None,
                 period_s: float = PLAIN_PERIOD_S, prefix: str = '[status] ',
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.stream = sys.stdout if stream is None else stream
        isatty = getattr(self.stream, 'isatty', None)
        self.tty = bool(isatty and isatty()) if tty is None else tty
        self.period_s = period_s
        self.prefix = prefix
        self._clock = clock
        self._last: Optional[float] = None
        self._shown = ''
        self._open = False

    def show(self, text: str) -> None:
        """Show ``text`` (on a terminal at once; otherwise once per ``period_s``)."""
        now = self._clock()
        if self.tty:
            if text != self._shown:
                # Back to the line's start, clear it, write; the cursor stays at its start so
                # that another message printed meanwhile starts at column 0.
                self.stream.write(f'\r\x1b[K{self.prefix}{text}\r')
                self.stream.flush()
                self._shown, self._open = text, True
            return
        if self._last is None or now - self._last >= self.period_s:
            self.stream.write(f'{self.prefix}{text}\n')
            self.stream.flush()
            self._last, self._shown = now, text

    def close(self) -> None:
        """End the line on a terminal (it stays visible), so later output goes below it."""
        if self.tty and self._open:
            self.stream.write('\n')
            self.stream.flush()
            self._open = False


#: The status of each run directory :func:`show` follows.
_RUNS: Dict[Path, Tuple[RunStatus, StatusLine]] = {}


def show(run_dir: Path, waiting_for: str = '') -> None:
    """Update the live status line of the run in ``run_dir`` (the spawner's wait loop)."""
    key = Path(run_dir).resolve()
    if key not in _RUNS:
        _RUNS[key] = (RunStatus(key, waiting_for=waiting_for), StatusLine())
    status, line = _RUNS[key]
    try:
        line.show(status.poll())
    except Exception as exc:  # noqa: B902 - a status line never ends a run
        line.show(f'(status unavailable: {exc})')


def done(run_dir: Path) -> None:
    """End the status line of the run in ``run_dir`` (after the wait loop)."""
    entry = _RUNS.pop(Path(run_dir).resolve(), None)
    if entry is not None:
        entry[1].close()


# --- /diagnostics ---------------------------------------------------------------------------

#: Levels of a status: the values of ``diagnostic_msgs/DiagnosticStatus`` OK, WARN, ERROR.
OK, WARN, ERROR = 0, 1, 2
#: Names of the statuses: ``mas_sync_ros: run`` and ``mas_sync_ros: agent_07``.
DIAGNOSTIC_PREFIX = 'mas_sync_ros: '
RUN_STATUS_NAME = DIAGNOSTIC_PREFIX + 'run'


@dataclass(frozen=True)
class Diagnostic:
    """
    One status of ``/diagnostics``, as ``diagnostic_msgs/DiagnosticStatus`` holds it.

    Parameters
    ----------
    level : int
        :data:`OK`, :data:`WARN` or :data:`ERROR`.
    name : str
        What it is about (``mas_sync_ros: run``, ``mas_sync_ros: agent_07``).
    message : str
        One line on the level.
    hardware_id : str
        The run (scenario and seed), the same for every status of a run.
    values : tuple of (str, str)
        Key and value; numbers as float literals of :data:`DIAGNOSTIC_DIGITS` significant
        digits (``7.6``), ``nan`` when unknown, flags as ``1`` / ``0``, so that people and
        plotting tools read them as numbers.

    """

    level: int
    name: str
    message: str
    hardware_id: str
    values: Tuple[Tuple[str, str], ...]


def agent_status_name(agent_id: int) -> str:
    """Name of agent ``agent_id``'s status: ``mas_sync_ros: agent_07``."""
    return f'{DIAGNOSTIC_PREFIX}agent_{agent_id:02d}'


#: Significant digits of a number on /diagnostics: enough for any time or error a run
#: reports, few enough that a sum of ticks reads as it is (``7.6``, not
#: ``7.6000000000000005``).
DIAGNOSTIC_DIGITS = 12


def _num(value: Any) -> str:
    """Format a number as a value: a float literal of :data:`DIAGNOSTIC_DIGITS`, or ``nan``."""
    if value is None:
        return 'nan'
    value = float(value)
    return 'nan' if math.isnan(value) else repr(float(f'{value:.{DIAGNOSTIC_DIGITS}g}'))


def run_level(summary: Optional[Mapping[str, Any]], finished: bool) -> Tuple[int, str]:
    """
    Return the run's level and message, from its summary (the keys of ``summary.json``).

    ERROR when the run is degraded (:func:`~mas_sync_ros.core.metrics.degradation`: records
    missing, rejected messages, foreign writers, a silent fault injector, divergence, late
    inputs in lockstep or above the realtime limit; before the run has ended, being short of
    its horizon is not counted); WARN when it is not degraded but some agent-ticks had a late
    or missing input (realtime, within the limit); OK when it is clean.

    Parameters
    ----------
    summary : mapping or None
        The monitor's summary; None before the first record.
    finished : bool
        Whether the recording has ended (then a run short of its horizon stopped early).

    Returns
    -------
    (int, str)
        Level and message.

    """
    state = 'finished' if finished else 'running'
    if summary is None:
        return OK, 'waiting for the first record'
    judged = dict(summary) if finished else {**summary, 'horizon_s': None}
    degraded, reasons = degradation(judged)
    if degraded:
        return ERROR, f'{state}, degraded: ' + '; '.join(reasons)
    late = summary.get('lateness') or {}
    n_late, ticks = int(late.get('late_or_missing') or 0), int(late.get('agent_ticks') or 0)
    if n_late > 0:
        return WARN, (f'{state}, late: {n_late} of {ticks} agent-ticks '
                      f'({100 * n_late / ticks:.2f} %) had a late or missing input')
    return OK, f'{state}, clean'


def _run_values(summary: Mapping[str, Any], rtf: Optional[float]) -> Tuple[Tuple[str, str], ...]:
    late = summary.get('lateness') or {}
    fraction = late.get('fraction')
    foreign = summary.get('foreign_writers') or {}
    return (
        ('sim_time_s', _num(summary.get('simulated_s'))),
        ('horizon_s', _num(summary.get('horizon_s'))),
        ('real_time_factor', _num(rtf)),
        ('wall_time_s', _num(summary.get('wall_time_s'))),
        ('records', str(int(summary.get('records') or 0))),
        ('late_percent', _num(None if fraction is None else 100.0 * float(fraction))),
        ('late_agent_ticks', str(int(late.get('late_or_missing') or 0))),
        ('agent_ticks', str(int(late.get('agent_ticks') or 0))),
        ('missing_records', str(sum(int(v) for v in summary.get('missing_records') or ()))),
        ('rejected_messages', str(int(summary.get('rejected_messages') or 0))),
        ('foreign_writers', str(len(foreign))),
        ('foreign_writer_topics', ' '.join(sorted(foreign))),
        ('links_silent_s', _num(summary.get('links_silent_s'))),
        ('max_error', _num(summary.get('final_max_error'))),
        ('unreachable_agents', str(summary.get('final_unreachable_agents', 'nan'))),
        ('mode', str(summary.get('mode', ''))),
    )


def _agent_status(i: int, per_agent: Tuple[Sequence[int], Sequence[int], Sequence[Any]],
                  error_norm: float, believed: bool, true: bool,
                  hardware_id: str) -> Diagnostic:
    """Status of agent ``i + 1`` at the last record (0-based ``i``; ``per_agent``: below)."""
    missing, late, gains = per_agent
    n_missing = int(missing[i]) if i < len(missing) else 0
    n_late = int(late[i]) if i < len(late) else 0
    gain = gains[i] if i < len(gains) else None
    values = (('error_norm', _num(error_norm)), ('reachable', '1' if believed else '0'),
              ('reachable_true', '1' if true else '0'), ('gain', _num(gain)),
              ('missing_records', str(n_missing)), ('late_ticks', str(n_late)))
    where = 'reachable' if believed else 'not reachable'
    if math.isnan(error_norm):
        level, message = ERROR, 'no sample at the last record'
    elif not math.isfinite(error_norm):
        level, message = ERROR, f'{where}, diverged'
    elif n_missing or n_late:
        level, message = WARN, (f'{where}, {n_missing} records missing, '
                                f'{n_late} ticks with a late or missing input')
    else:
        level, message = OK, where
    return Diagnostic(level, agent_status_name(i + 1), message, hardware_id, values)


def run_diagnostics(summary: Optional[Mapping[str, Any]], *, hardware_id: str,
                    finished: bool = False, rtf: Optional[float] = None,
                    error_norm: Sequence[float] = (), believed: Sequence[bool] = (),
                    true: Sequence[bool] = ()) -> List[Diagnostic]:
    """
    Return the statuses of ``/diagnostics``: one for the run, then one per agent.

    Every figure is the summary's (what the monitor writes to ``summary.json``), except the
    real-time factor and the per-agent error norm and reachability, which are those of the
    monitor's last record (the last rows of ``trace.csv``).  The per-agent level: ERROR
    without a sample at the last record or with a non-finite error, WARN with missing records
    or late ticks so far, otherwise OK; unreachable alone is OK (the links decide it).

    Parameters
    ----------
    summary : mapping or None
        The monitor's summary (None before the first record: only the run's status).
    hardware_id : str
        The run's identity (scenario and seed).
    finished : bool
        Whether the recording has ended (see :func:`run_level`).
    rtf : float, optional
        Real-time factor, sim seconds per wall second (:class:`RateWindow`).
    error_norm : sequence of float
        Per agent, ``|x_i - x0|`` at the last record; NaN for an agent that did not report.
    believed : sequence of bool
        Per agent, its announced reachability at the last record.
    true : sequence of bool
        Per agent, the centralized reachability at the last record.

    Returns
    -------
    list of Diagnostic

    """
    level, message = run_level(summary, finished)
    values = _run_values(summary, rtf) if summary is not None else (
        ('real_time_factor', _num(rtf)),)
    out = [Diagnostic(level, RUN_STATUS_NAME, message, hardware_id, values)]
    if summary is None:
        return out
    # The summary's per-agent lists, read once: per agent they made a status of 1000
    # agents take 0.2 s (1000 x 1000 conversions), every second of the monitor's time.
    per_agent = (summary.get('missing_records') or (),
                 (summary.get('lateness') or {}).get('late_ticks') or (),
                 summary.get('final_applied_gains') or ())
    for i, err in enumerate(error_norm):
        out.append(_agent_status(i, per_agent, float(err), bool(believed[i]), bool(true[i]),
                                 hardware_id))
    return out
