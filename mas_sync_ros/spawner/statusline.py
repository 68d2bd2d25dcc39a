"""
The spawner's live status line of a distributed run.

It reads what the nodes already write into the run directory, so it needs no ROS in the
spawner: the clock's log (``logs/clock.log``: the run's horizon in its first line, then the
start-up barrier's ``waiting for N`` and ``all nodes discovered`` lines) and the monitor's
``summary.json`` (rewritten atomically every 3 s: sim time, largest error, unreachable agents,
missing records, lateness).  The real-time factor is measured here
(:class:`~mas_sync_ros.core.diagnostics.RateWindow`, over the last
:data:`~mas_sync_ros.core.diagnostics.RATE_WINDOW_S` wall seconds of summaries), so the
discovery time does not bias the ETA.

On a terminal the line is rewritten in place (carriage return); otherwise one plain line is
printed every :data:`PLAIN_PERIOD_S` seconds (CI logs).

    status = RunStatus(run_dir)
    line = StatusLine(sys.stdout)
    while running:
        line.show(status.poll())
    line.close()
"""

from __future__ import annotations

from pathlib import Path
import re
import sys
import time
from typing import Callable, Dict, Optional, TextIO, Tuple

from ..core.diagnostics import RateWindow
from ..core.tracefile import read_summary

#: Seconds between plain lines when the output is not a terminal.
PLAIN_PERIOD_S = 5.0
#: The clock's log lines this reads (nodes/clock.py).
CLOCK_HEADER = re.compile(r'h = ([0-9.eE+-]+) s, (\d+) ticks')
CLOCK_WAITING = re.compile(r'start-up: waiting for (\d+)')
CLOCK_DISCOVERED = re.compile(r'(?:all nodes discovered|starting) after ([0-9.]+) s')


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
        """Sim seconds per wall second over the rate window (None: unknown)."""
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
