#!/usr/bin/env python3
"""
Soak run: a long realtime run of grouped agents, with every process's memory and CPU sampled.

Starts ``mas_sync_ros.spawner.cli`` (realtime clock, ``--agents-per-process`` followers per
process, the horizon ``--minutes`` long at a real-time factor of 1), reads ``VmRSS`` and the
CPU time of the spawner and of every process under it from ``/proc`` every ``--period``
seconds, and prints per process the resident size at the first sample once the run is
under way, at the last one and its growth, with the mean CPU use; then whether any record
was lost (the monitor's ``missing_records`` in ``summary.json``), the run's degradation
verdict and the spawner's exit status.  A script, not a test:

    .venv/bin/python scripts/bench/soak.py [--minutes 10] [--agents-per-process 10] \
        [--out runs/soak]

Exit status: 0 when no record was lost and the spawner exited 0, 1 otherwise, 2 for bad
arguments.  The samples go to ``OUT/soak.json``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
import procstat  # noqa: E402,I100  (the sibling module)

REPO = Path(__file__).resolve().parents[2]


def descendants(root: int) -> List[int]:
    """Return ``root`` and every process under it."""
    parents = procstat.process_table()
    found, frontier = [root], [root]
    while frontier:
        frontier = [p for p, pp in parents.items() if pp in frontier and p not in found]
        found += frontier
    return found


def sample(pid: int) -> Optional[Tuple[float, float]]:
    """Return ``(resident size [MB], CPU time [s])`` of a process, or None if it is gone."""
    rss = procstat.rss_mb(pid)  # None too while it exits (a zombie has no resident set)
    cpu = procstat.cpu_seconds(pid)
    if rss is None or cpu is None:
        return None
    return rss, cpu


def label(pid: int) -> str:
    """Name a process by its executable and its agent range."""
    argv = procstat.cmdline(pid) or ['']
    name = Path(argv[0]).name if argv and argv[0] else str(pid)
    if 'python' in name and len(argv) > 2:
        name = argv[2] if argv[1] == '-m' else Path(argv[1]).name
    params = dict(a.split(':=', 1) for a in argv if ':=' in a)
    if 'first_agent' in params:
        name += f' {params["first_agent"]}-{params.get("last_agent", "?")}'
    elif 'agent_id' in params:
        name += f' {params["agent_id"]}'
    return name


def records_under_way(run_dir: Path) -> bool:
    """Whether the monitor has written records (the clock is ticking)."""
    trace = run_dir / 'trace.csv'
    return trace.exists() and trace.stat().st_size > 4096


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument('--minutes', type=float, default=10.0, help='run length, [min]')
    p.add_argument('--agents-per-process', type=int, default=10)
    p.add_argument('--scenario', default='paper_manipulators_30')
    p.add_argument('--period', type=float, default=10.0, help='sampling period, [s]')
    # A new directory per soak (a run never overwrites another: the spawner refuses one).
    p.add_argument('--out', default=str(REPO / 'runs' / f'soak-{time.strftime("%Y%m%d-%H%M%S")}'),
                   help='run directory (default: a new runs/soak-<time>)')
    p.add_argument('--prefix', default=str(REPO / 'install'), help='colcon install prefix')
    p.add_argument('--seed', type=int, default=1)
    args = p.parse_args(argv)
    if not args.minutes > 0 or args.agents_per_process < 1 or not args.period > 0:
        print('soak: error: --minutes and --period must be > 0, --agents-per-process >= 1',
              file=sys.stderr)
        return 2
    out = Path(args.out).resolve()
    horizon = args.minutes * 60.0
    cmd = [sys.executable, '-m', 'mas_sync_ros.spawner', '--build-from', str(REPO),
           '--prefix', args.prefix, '--scenario', args.scenario, '--mode', 'realtime',
           '--real-time-factor', '1.0', '--horizon', f'{horizon:g}', '--seed', str(args.seed),
           '--agents-per-process', str(args.agents_per_process), '--out', str(out),
           '--duration', f'{horizon + 180:g}']
    print('[soak] ' + ' '.join(cmd), flush=True)
    spawner = subprocess.Popen(cmd, cwd=REPO, start_new_session=True)
    samples: Dict[int, List[Tuple[float, float, float]]] = {}
    names: Dict[int, str] = {}
    started = time.monotonic()
    under_way_at: Optional[float] = None
    try:
        while spawner.poll() is None:
            now = time.monotonic() - started
            if under_way_at is None and records_under_way(out):
                under_way_at = now
            for pid in descendants(spawner.pid):
                got = sample(pid)
                if got is None:
                    continue
                names.setdefault(pid, label(pid))
                samples.setdefault(pid, []).append((now, *got))
            deadline = time.monotonic() + args.period
            while spawner.poll() is None and time.monotonic() < deadline:
                time.sleep(0.2)
    except KeyboardInterrupt:
        os.killpg(spawner.pid, signal.SIGINT)  # the spawner stops its nodes by PID
        spawner.wait(timeout=60)
        return 130
    status = spawner.wait()
    print(f'[soak] spawner exited {status} after {time.monotonic() - started:.0f} s; '
          f'records from {under_way_at if under_way_at is not None else float("nan"):.0f} s',
          flush=True)
    rows = []
    print(f'{"process":28s} {"pid":>7s} {"samples":>7s} {"RSS first [MB]":>14s} '
          f'{"RSS last [MB]":>13s} {"growth [MB]":>11s} {"2nd half [MB]":>13s} '
          f'{"RSS max [MB]":>12s} {"CPU [%]":>8s}')
    for pid, series in sorted(samples.items(), key=lambda kv: names[kv[0]]):
        # From the first sample once the run is under way (start-up is not growth).
        steady = [s for s in series if under_way_at is None or s[0] >= under_way_at] or series
        t0, rss0, cpu0 = steady[0]
        t1, rss1, cpu1 = steady[-1]
        cpu_pct = 100.0 * (cpu1 - cpu0) / (t1 - t0) if t1 > t0 else float('nan')
        rss_max = max(s[1] for s in steady)
        # Growth over the second half alone: what a warm-up does not explain.
        mid = steady[len(steady) // 2]
        late_growth = rss1 - mid[1]
        rows.append({'process': names[pid], 'pid': pid, 'samples': len(steady),
                     'rss_first_mb': rss0, 'rss_last_mb': rss1, 'growth_mb': rss1 - rss0,
                     'growth_second_half_mb': late_growth, 'rss_max_mb': rss_max,
                     'cpu_percent': cpu_pct,
                     'series': [list(s) for s in series]})
        print(f'{names[pid]:28s} {pid:7d} {len(steady):7d} {rss0:14.1f} {rss1:13.1f} '
              f'{rss1 - rss0:+11.2f} {late_growth:+13.2f} {rss_max:12.1f} {cpu_pct:8.1f}')
    summary_path = out / 'summary.json'
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    missing = summary.get('missing_records')
    lost = None if missing is None else int(sum(missing))
    print(f'[soak] records: {summary.get("records")} records of {summary.get("n_agents")} '
          f'agents; agent-records lost: {lost}; degraded: {summary.get("degraded")} '
          f'{summary.get("degraded_reasons") or ""}')
    (out / 'soak.json').write_text(json.dumps({
        'command': cmd, 'spawner_status': status, 'under_way_at_s': under_way_at,
        'processes': rows, 'agent_records_lost': lost,
        'degraded': summary.get('degraded'),
        'degraded_reasons': summary.get('degraded_reasons')}, indent=1))
    return 0 if lost == 0 and status == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
