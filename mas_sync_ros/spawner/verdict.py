"""
How a run is judged: the exit policy (pure), and the files it is judged from and written to.

:func:`exit_verdict` decides the exit status and the reasons from what the supervision saw
(:class:`Ending`), the spawner's own reasons and the monitor's summary's; it reads and writes
nothing.  The rest reads ``summary.json`` (:func:`summary_reasons`), checks a lockstep run
against the sampled simulation of its links (:func:`check_reference`) and puts the verdict
into the summary (:func:`merge_into_summary`).
"""

from __future__ import annotations

import json
from pathlib import Path
import sys
import time
from typing import Any, Dict, List, NamedTuple, Optional, Sequence

from ..core.codes import EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from ..core.difference import describe, DIFFERENCE_FORMULA, DIFFERENCE_NAME
from ..core.files import replace_json
from ..core.metrics import degradation, reference_reason
from ..core.reference import reference_check
from ..core.rundir import AGENTS_DIR, LEADER_FILE
from ..core.scenario import Scenario
from ..core.tracefile import read_summary as checked_summary, SUMMARY_FILE


class Ending(NamedTuple):
    """How the supervision of a run ended, as the exit policy needs it."""

    #: SIGINT / SIGTERM arrived.
    interrupted: bool = False
    #: The node whose death (or refused configuration) ended the run; None: none did.
    failed: Optional[str] = None
    #: The clock's exit status; None: no clock on this host, or it was still running.
    clock_status: Optional[int] = None

    @property
    def reached_end(self) -> bool:
        """Return whether the run ended as planned (then its results are judged)."""
        return (not self.interrupted and self.failed is None
                and self.clock_status in (0, None))


class Verdict(NamedTuple):
    """The exit status of a run and why (empty reasons: complete)."""

    status: int
    reasons: List[str]


def exit_verdict(ending: Ending, spawn_reasons: Sequence[str] = (),
                 monitor_reasons: Optional[Sequence[str]] = None) -> Verdict:
    """
    Return the exit status and the reasons of a run: the spawner's exit policy.

    Parameters
    ----------
    ending : Ending
        How the supervision ended.  Interrupted wins; then a failed node (or a clock that
        exited with a status) fails the run; judged are only runs that reached their end.
    spawn_reasons : sequence of str
        The spawner's own degradation reasons (dead followers, a dead injector).
    monitor_reasons : sequence of str, optional
        The degradation reasons of the run's summary (:func:`summary_reasons`); None on a
        host without the monitor, which judges its own processes only.

    """
    if ending.interrupted:
        return Verdict(EXIT_INTERRUPTED, ['interrupted'])
    if not ending.reached_end:
        return Verdict(EXIT_FAILED, [f'{ending.failed or "clock"} failed'])
    reasons = list(monitor_reasons or ()) + list(spawn_reasons)
    return Verdict(EXIT_DEGRADED if reasons else EXIT_OK, reasons)


#: What the status of a run is called in its verdict (``summary.json`` ``verdict.status``).
VERDICT_WORDS = {EXIT_OK: 'complete', EXIT_DEGRADED: 'degraded', EXIT_FAILED: 'failed',
                 EXIT_INTERRUPTED: 'interrupted'}


def verdict_record(status: int, reasons: Sequence[str],
                   reference: Optional[Dict[str, Any]]) -> Dict[str, Any]:
    """
    Return the run's verdict as ``summary.json`` keeps it (``verdict``).

    ``status``: the word of the exit status (complete, degraded, failed, interrupted);
    ``exit_status``; ``reasons`` (empty when complete); ``equal_to_simulation``: whether a
    lockstep run equals the sampled simulation of its links (None: not compared, a realtime
    run or one that did not reach its end) and ``largest_difference``, the reference check's
    figure in the project's one measure, named by ``difference_measure``
    (:mod:`mas_sync_ros.core.difference`: the relative error difference).
    """
    equal = None if reference is None else bool(reference.get('equal'))
    return {'status': VERDICT_WORDS.get(status, str(status)), 'exit_status': status,
            'reasons': list(reasons) if status != EXIT_OK else [],
            'equal_to_simulation': equal,
            'largest_difference': None if reference is None
            else reference.get('max_difference'),
            'difference_measure': f'{DIFFERENCE_NAME} {DIFFERENCE_FORMULA}'}


def verdict_line(verdict: Dict[str, Any], lateness: Optional[Dict[str, Any]] = None,
                 judged: bool = True) -> str:
    """
    Return the spawner's last line: ``[spawn] COMPLETE|DEGRADED|FAILED|INTERRUPTED: ...``.

    Every run ends with one, real time included: a complete lockstep run says it equals the
    simulation of its links, a complete realtime run how late its inputs were and that it
    was not compared; a host without the monitor (``judged`` False) that its processes
    ended as planned.
    """
    word = verdict['status'].upper()
    if verdict['status'] != 'complete':
        return f'[spawn] {word}: ' + '; '.join(verdict['reasons'] or ['(no reason given)'])
    if not judged:
        return ("[spawn] COMPLETE: this host's processes ended as planned (the host with the "
                'monitor judges the run)')
    if verdict['equal_to_simulation']:
        return ('[spawn] COMPLETE: reached the horizon, every agent-record in, equal to the '
                f'sampled simulation of its links ({describe(verdict["largest_difference"])})')
    late = lateness or {}
    ticks, n_late = int(late.get('agent_ticks') or 0), int(late.get('late_or_missing') or 0)
    shown = f'{n_late / ticks:.2%}' if ticks else 'no'
    return (f'[spawn] COMPLETE: reached the horizon, every agent-record in; {shown} of its '
            'agent-ticks had a late or missing input; a realtime run is not compared with a '
            'simulation')


def read_summary(out: Path) -> Dict[str, Any]:
    """Return ``out/summary.json``, checked; RunDataError (a ValueError) if damaged or absent."""
    return checked_summary(out, required=True)


def _write_summary(out: Path, summary: Dict[str, Any]) -> None:
    """Replace ``out/summary.json`` at once (a reader never sees half of it)."""
    replace_json(Path(out) / SUMMARY_FILE, summary)


def summary_reasons(out: Path) -> List[str]:
    """
    Return the degradation reasons of ``out/summary.json``; a run without one recorded nothing.

    Recomputed (:func:`~mas_sync_ros.core.metrics.degradation`) so that a monitor of an
    older install is judged the same.
    """
    if not (Path(out) / SUMMARY_FILE).is_file():
        return [f'no {SUMMARY_FILE}: the monitor recorded nothing']
    try:
        summary = read_summary(out)
    except ValueError as exc:
        return [str(exc)]
    return degradation(summary)[1]


def run_verdict(out: Path, spawn_reasons: Sequence[str] = ()) -> Verdict:
    """Return the verdict of a run that reached its end, judged from ``out/summary.json``."""
    return exit_verdict(Ending(), spawn_reasons, summary_reasons(out))


def check_reference(out: Path, scenario: Scenario, seed: int) -> Optional[Dict[str, Any]]:
    """
    Compare a lockstep run with the sampled simulation of its links; put it in the summary.

    :func:`~mas_sync_ros.core.reference.reference_check` of ``out`` against ``scenario`` as
    its nodes loaded it (:func:`mas_sync_ros.spawner.plan.node_scenario`), stored as
    ``reference_check`` in ``out/summary.json`` (a difference, or a check that could not be
    made, is then a degradation reason).  Returns the check, None for a run without a
    summary (:func:`summary_reasons` says so).
    """
    try:
        summary = read_summary(out)
    except (OSError, ValueError):
        return None
    started = time.monotonic()
    try:
        check = reference_check(out, scenario, seed)
    except ValueError as exc:  # ScenarioError included
        check = {'equal': False, 'error': str(exc)}
    check['wall_time_s'] = round(time.monotonic() - started, 3)
    summary['reference_check'] = check
    _write_summary(out, summary)
    if check['equal']:
        print(f'[spawn] equal to the sampled simulation of its links: '
              f'{describe(check["max_difference"])} over {check["agent_records"]} '
              f'agent-records ({check["wall_time_s"]:.1f} s to check)', flush=True)
    else:
        print(f'[spawn] {reference_reason(check)}', file=sys.stderr, flush=True)
    return check


def merge_plant_statistics(out: Path) -> Optional[Dict[str, Any]]:
    """
    Put the external-plant counts (``agents/agent_XX.json`` ``plant``) into the summary.

    ``summary.json`` ``plants`` maps each agent id (as text; ``0``: the leader's plant,
    ``agents/leader.json``) to its counts: states received, used, late, refused by reason,
    silent intervals, commands sent (only the agents whose statistics files are on this
    host).  Returns them, None when there are none.
    """
    plants = {}
    agents = Path(out) / AGENTS_DIR
    for path in [Path(out) / LEADER_FILE, *sorted(agents.glob('agent_*.json'))]:
        try:
            stats = json.loads(path.read_text(encoding='utf-8'))
        except (OSError, ValueError):
            continue
        if isinstance(stats, dict) and isinstance(stats.get('plant'), dict):
            plants[str(stats.get('agent_id'))] = stats['plant']
    if not plants:
        return None
    try:
        summary = read_summary(out)
    except (OSError, ValueError):
        return plants
    summary['plants'] = plants
    _write_summary(out, summary)
    return plants


def merge_into_summary(out: Path, reasons: Sequence[str], failures: List[dict],
                       verdict: Optional[Dict[str, Any]] = None) -> Optional[Dict[str, Any]]:
    """
    Put the final verdict (the monitor's reasons and the spawner's) into summary.json.

    Returns the summary as written (None when there is none to write into).
    """
    try:
        summary = read_summary(out)
    except (OSError, ValueError):
        return None
    summary.update(degraded=bool(reasons), degraded_reasons=list(reasons),
                   node_failures=failures)
    if verdict is not None:
        summary['verdict'] = verdict
    _write_summary(out, summary)
    return summary
