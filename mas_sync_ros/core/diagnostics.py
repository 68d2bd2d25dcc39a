"""
The statuses of ``/diagnostics``: the run's and every agent's, from the monitor's summary.

The monitor node publishes them: :func:`run_diagnostics` turns its summary (the dict it
writes to ``summary.json``) and its last record into one :class:`Diagnostic` for the run and
one per agent, and the node only converts them to ``diagnostic_msgs/DiagnosticArray``
(``ros/messages.py``).  :class:`RateWindow` measures the real-time factor they report (and
the spawner's status line, and the live view).  Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, List, Mapping, Optional, Sequence, Tuple

from .metrics import degradation

#: Wall seconds of summaries over which the real-time factor is measured.
RATE_WINDOW_S = 15.0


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
