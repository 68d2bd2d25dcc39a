"""
Figures and comparisons of a run directory (simulator or distributed: one trace format).

``mas-sync report RUN_DIR`` writes PNGs answering what the paper's figures answer;
``mas-sync compare RUN_A RUN_B`` reports their largest relative error difference.
Plotting is kept here, apart from the computation in :mod:`mas_sync_ros.core`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List, Mapping, NamedTuple, Optional, Sequence, Union

import numpy as np

from ..core.difference import (common_records, describe, DIFFERENCE_FORMULA, DIFFERENCE_NAME,
                               error_difference, largest)
from ..core.tracefile import read_run, read_summary

#: Default agent of the reachability-vs-error figure (the paper's Fig. 8 shows agent 21).
DEFAULT_AGENT = 21
#: Default tolerance of ``compare`` (the lockstep-vs-simulator contract).
DEFAULT_TOLERANCE = 1e-6
#: Error floor on log axes (an exact zero cannot be drawn).
LOG_FLOOR = 1e-12


def pyplot():
    """Return pyplot on the Agg backend (imported when a figure is drawn)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _summary(run_dir: Path) -> dict:
    return read_summary(run_dir)


def run_title(run_dir: Path) -> str:
    s = _summary(run_dir)
    if not s:
        return run_dir.name
    kind = ' | observer' if s.get('observer') else ''
    return f"{s.get('scenario')}{kind} | {s.get('mode')} | {s.get('protocol')}/" \
        f"{s.get('gain')} | seed {s.get('seed')}"


def axis_words(run_dir: Path) -> Dict[str, str]:
    """Axis words: tracking a leader, or estimating an external system (observers)."""
    if _summary(run_dir).get('observer'):
        return {'error': 'estimation error', 'err_sym': '|x_hat_i - x_0|',
                'leader': 'external system x_0', 'agent_state': 'estimate x_hat',
                'ref_title': 'external system (observed) trajectory'}
    return {'error': 'tracking error', 'err_sym': '|x_i - x_0|', 'leader': 'leader state x_0',
            'agent_state': 'state x', 'ref_title': 'leader (reference) trajectory'}


def grid_shape(n: int) -> tuple:
    """Rows and columns for ``n`` panels: 5 x 6 for 30, near-square otherwise."""
    if n == 30:
        return 5, 6
    cols = math.ceil(math.sqrt(n))
    return math.ceil(n / cols), cols


def report(run_dir: Path, out_dir: Optional[Path] = None, agent: Optional[int] = None,
           against: Union[None, Path, Sequence[Path]] = None) -> List[Path]:
    """
    Write the figures of ``run_dir`` into ``out_dir`` (default ``run_dir/report``).

    ``agent``: the agent of the reachability figure (default `DEFAULT_AGENT`, or agent 1 in
    a run with fewer agents); one the run does not have is a ``ValueError``.
    ``against``: one run directory or several (e.g. the same links under the other
    protocols), drawn with ``run_dir`` in one figure, ``versus.png``.
    """
    plt = pyplot()
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / 'report'
    summary, tr = read_run(run_dir)
    n = tr['error_norm'].shape[1] - 1
    if agent is None:
        k = DEFAULT_AGENT if DEFAULT_AGENT <= n else 1
    elif 1 <= agent <= n:
        k = agent
    else:
        raise ValueError(f'--agent {agent}: the run has agents 1..{n}')
    out.mkdir(parents=True, exist_ok=True)
    page = _Page(plt, out, run_title(run_dir), axis_words(run_dir), tr['t'])
    written = [_errors_grid(page, tr), _unreachable(page, tr), _agent_reachability(page, tr, k),
               _gains(page, tr)]
    labels = _state_labels(summary, tr)
    written += [_leader(page, tr, labels), _agent_states(page, tr, k, labels)]
    if against is not None:
        others = [Path(against)] if isinstance(against, (str, Path)) else \
            [Path(a) for a in against]
        written.append(versus([run_dir] + others, out / 'versus.png')[0])
    return written


class _Page(NamedTuple):
    """What every figure of a report shares: pyplot, the folder, title, words, times."""

    plt: object
    out: Path
    title: str
    words: Dict[str, str]
    t: np.ndarray


def _errors_grid(page: _Page, tr) -> Path:
    """Draw every agent's error, one panel each (errors_grid.png)."""
    plt, t, words = page.plt, page.t, page.words
    err = tr['error_norm'][:, 1:]
    n = err.shape[1]
    rows, cols = grid_shape(n)
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 1.7 * rows), sharex=True,
                             sharey=True, squeeze=False)
    for i in range(rows * cols):
        ax = axes[i // cols][i % cols]
        if i >= n:
            ax.axis('off')
            continue
        ax.semilogy(t, np.maximum(err[:, i], LOG_FLOOR), lw=0.8)
        ax.set_title(f'agent {i + 1}', fontsize=8)
        ax.tick_params(labelsize=7)
    fig.supxlabel('time [s]')
    fig.supylabel(f"{words['error']} {words['err_sym']}")
    fig.suptitle(page.title, fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / 'errors_grid.png', plt)


def _unreachable(page: _Page, tr) -> Path:
    """Draw how many agents have no path from the leader over time (unreachable.png)."""
    plt = page.plt
    true = tr['reachable_true'][:, 1:]
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.step(page.t, np.nansum(true == 0, axis=1), where='post', lw=0.8)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('agents without a path from the leader')
    ax.set_ylim(0, true.shape[1])
    ax.set_title(page.title, fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / 'unreachable.png', plt)


def _agent_reachability(page: _Page, tr, k: int) -> Path:
    """Draw agent ``k``'s true and announced reachability and error (agent_<k>.png)."""
    plt, t, words = page.plt, page.t, page.words
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4), sharex=True)
    a1.step(t, tr['reachable_true'][:, k], where='post', label='true (BFS)', lw=1.0)
    a1.step(t, tr['reachable'][:, k], where='post', label='announced (Algorithm 1)', lw=0.8,
            ls='--')
    a1.set_ylabel('reachable')
    a1.set_yticks([0, 1])
    a1.legend(fontsize=7, loc='upper right')
    a2.semilogy(t, np.maximum(tr['error_norm'][:, k], LOG_FLOOR), lw=0.8)
    a2.set_xlabel('time [s]')
    a2.set_ylabel(words['error'])
    a1.set_title(f'agent {k}: {page.title}', fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / f'agent_{k}.png', plt)


def _gains(page: _Page, tr) -> Path:
    """Draw every agent's applied coupling gain (gains.png)."""
    plt = page.plt
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(page.t, tr['gain'][:, 1:], lw=0.6)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('coupling gain (applied)')
    ax.set_title(page.title, fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / 'gains.png', plt)


def _state_labels(summary: Mapping, tr) -> List[str]:
    """Return the state's labels: the summary's, else the trace's column names."""
    n = tr['x'].shape[2]
    labels = summary.get('state_labels') or []
    if len(labels) != n or not all(isinstance(v, str) for v in labels):
        labels = tr['columns'][2:2 + n]
    return labels


def _leader(page: _Page, tr, labels: Sequence[str]) -> Path:
    """Draw the leader's state, component by component, and its norm (leader.png)."""
    plt, t, words = page.plt, page.t, page.words
    x0 = tr['x'][:, 0]
    fig, ax = plt.subplots(figsize=(7, 3))
    for c in range(x0.shape[1]):
        ax.plot(t, x0[:, c], lw=0.8, label=labels[c])
    ax.plot(t, np.linalg.norm(x0, axis=1), 'k', lw=1.2, label='|x_0|')
    ax.set_xlabel('time [s]')
    ax.set_ylabel(words['leader'])
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(f"{words['ref_title']}: {page.title}", fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / 'leader.png', plt)


def _agent_states(page: _Page, tr, k: int, labels: Sequence[str]) -> Path:
    """Draw one agent's state (or estimate) beside the leader's (states_agent_<k>.png)."""
    plt, t, words = page.plt, page.t, page.words
    x0, xk = tr['x'][:, 0], tr['x'][:, k]
    fig, axes = plt.subplots(x0.shape[1], 1, figsize=(7, 1.4 * x0.shape[1] + 0.6),
                             sharex=True, squeeze=False)
    for c in range(x0.shape[1]):
        ax = axes[c][0]
        ax.plot(t, x0[:, c], 'k', lw=1.0, label='x_0')
        ax.plot(t, xk[:, c], lw=0.8, ls='--', label=f"agent {k}'s {words['agent_state']}")
        ax.set_ylabel(labels[c], fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=7, loc='upper left')
    axes[-1][0].set_xlabel('time [s]')
    axes[0][0].set_title(f"agent {k}'s {words['agent_state']} and x_0\n{page.title}",
                         fontsize=9)
    fig.tight_layout()
    return _save(fig, page.out / f'states_agent_{k}.png', plt)


#: Line styles of the runs of one versus figure, in order (cycled beyond four).
VERSUS_STYLES = ('-', '--', ':', '-.')


def versus(run_dirs: Sequence[Path], path: Path) -> tuple:
    """
    Draw the largest error over agents of several runs in one figure (log axis).

    Returns
    -------
    tuple
        The PNG's path and the legend labels, one per run (scenario, mode, protocol/gain,
        seed), in ``run_dirs`` order.

    """
    plt = pyplot()
    words = axis_words(Path(run_dirs[0]))
    fig, ax = plt.subplots(figsize=(7, 3.2))
    labels = []
    for k, run in enumerate(run_dirs):
        trace = read_run(run)[1]
        labels.append(run_title(Path(run)))
        ax.semilogy(trace['t'], np.maximum(np.nanmax(trace['error_norm'][:, 1:], axis=1),
                                           LOG_FLOOR), VERSUS_STYLES[k % len(VERSUS_STYLES)],
                    lw=1.0, label=labels[-1])
    ax.set_xlabel('time [s]')
    ax.set_ylabel(f"largest {words['error']} over agents")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, Path(path), plt), labels


def _save(fig, path: Path, plt) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def difference_floor(values: np.ndarray) -> float:
    """
    Return the floor of a log plot of ``values``: a decade below the smallest positive one.

    A zero (two equal runs) cannot be drawn on a log axis; it is drawn at the floor, which
    the plot marks.  1e-300 without a positive value.
    """
    positive = values[np.isfinite(values) & (values > 0)]
    if positive.size == 0:
        return 1e-300
    return float(10.0 ** (np.floor(np.log10(positive.min())) - 1))


def compare(run_a: Path, run_b: Path, tolerance: float = DEFAULT_TOLERANCE,
            plot: Optional[Path] = None) -> Dict[str, object]:
    """
    Compare two runs by the relative error difference over their common records.

    The measure is :func:`~mas_sync_ros.core.difference.error_difference` (``run_b`` the
    reference), the one the spawner's reference check reports.  Records are matched by time
    (to 1e-9 s); an agent missing in either run at a time is left out there and counted.

    Returns
    -------
    dict
        ``runs`` (each run's scenario, mode, protocol/gain and seed), ``measure`` and
        ``formula``, ``max_difference`` per agent (1..N), ``leader_difference``,
        ``overall`` (the largest, leader included), ``agent`` and ``t_s`` where it is
        (agent 0: the leader), ``tolerance``, ``equal`` (overall <= tolerance),
        ``common_records``, ``missing`` and ``time_span_s``.

    """
    a = read_run(run_a)[1]
    b = read_run(run_b)[1]
    if a['e'].shape[1:] != b['e'].shape[1:]:
        raise ValueError('the runs have different numbers of agents or states')
    ia, ib = common_records(a['t'], b['t'])
    if not len(ia):
        raise ValueError('the runs have no record time in common')
    diff = error_difference(a['e'][ia, 1:], b['e'][ib, 1:], a['x'][ia, 0], b['x'][ib, 0])
    missing = int(np.isnan(diff).sum())
    per_agent = np.max(np.where(np.isnan(diff), -np.inf, diff), axis=0)
    worst = largest(diff)
    if worst is None:
        raise ValueError('the runs have no agent-record in common')
    if plot is not None:
        plot_difference(a['t'][ia], diff, tolerance, Path(plot))
    return {'runs': [run_title(Path(run_a)), run_title(Path(run_b))],
            'measure': DIFFERENCE_NAME, 'formula': DIFFERENCE_FORMULA,
            'max_difference': [float(v) if np.isfinite(v) else None for v in per_agent[1:]],
            'leader_difference': float(per_agent[0]) if np.isfinite(per_agent[0]) else None,
            'overall': worst.value, 'agent': worst.agent,
            't_s': float(a['t'][ia[worst.record]]),
            'tolerance': tolerance, 'equal': bool(worst.value <= tolerance),
            'common_records': len(ia), 'missing': missing,
            'time_span_s': [float(a['t'][ia[0]]), float(a['t'][ia[-1]])]}


def compare_line(result: Dict[str, object]) -> str:
    """
    Return ``compare``'s verdict line on :func:`compare`'s result.

    ``largest relative error difference |e_a - e_b| / max(1, |x0|) 1.01e-14 (agent 30 at
    12.4 s); tolerance 1e-06: EQUAL``.
    """
    if not result['overall']:  # no agent-record differs: there is no place to name
        where = 'every agent-record alike'
    else:
        who = 'the leader' if result['agent'] == 0 else f"agent {result['agent']}"
        where = f"{who} at {result['t_s']:g} s"
    return (f"{describe(result['overall'])} ({where}); tolerance {result['tolerance']:g}: "
            f"{'EQUAL' if result['equal'] else 'DIFFERENT'}")


def difference_labels(floor: float, tolerance: float) -> Dict[str, str]:
    """Return the legend of difference.png: the measure, the tolerance and the floor."""
    return {'difference': f'largest {DIFFERENCE_NAME} {DIFFERENCE_FORMULA} of the record '
                          '(the leader and every agent)',
            'tolerance': f'tolerance {tolerance:g}',
            'floor': f'floor {floor:.0e}: a difference of 0 is drawn here'}


def plot_difference(t: np.ndarray, diff: np.ndarray, tolerance: float,
                    path: Path) -> List[str]:
    """
    Draw difference.png: the largest difference over agents per record, tolerance and floor.

    ``diff`` is :func:`~mas_sync_ros.core.difference.error_difference` at the record times
    ``t`` [s].  A zero cannot be drawn on the log axis: it is drawn at the floor
    (:func:`difference_floor`), which is marked and labelled.  Returns the legend's texts.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 3))
    per_record = np.max(np.where(np.isnan(diff), -np.inf, diff), axis=1)
    floor = difference_floor(per_record)
    labels = difference_labels(floor, tolerance)
    # A record with every agent missing is not drawn (at the floor it would read as equal).
    drawn = np.where(np.isfinite(per_record), np.maximum(per_record, floor), np.nan)
    ax.semilogy(t, drawn, lw=0.8, label=labels['difference'])
    ax.axhline(tolerance, color='r', ls='--', lw=0.8, label=labels['tolerance'])
    ax.axhline(floor, color='0.5', ls=':', lw=0.8, label=labels['floor'])
    ax.set_xlabel('time [s]')
    ax.set_ylabel('dimensionless')  # the legend names the measure (too long for the axis)
    legend = ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path, plt)
    return [text.get_text() for text in legend.get_texts()]
