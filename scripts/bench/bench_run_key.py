#!/usr/bin/env python3
"""
What a run key costs (issue 30): CPU per tick of a lockstep run with and without one.

    .venv/bin/python scripts/bench/bench_run_key.py [--rounds 4] [--layouts 1,10]
        [--horizon 5] [--prefix install] [--json FILE]

Each round runs the 30 agents of ``paper_manipulators_30`` in lockstep (10 ms), for each
layout (agents per process) once without a key and once with one (every node given the same
0600 key file), the two in alternating order, one right after the other
(``bench_distributed.run_project``).  It prints per layout and condition the CPU time of all
the run's processes per tick from t = 0 to the clock's exit (the figure: on these 2 cores a
lockstep run is CPU-bound, and CPU time moves less with the machine's load than the rate),
the ticks per second, and the paired ratio keyed / unkeyed of both, per round and on average.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import sys
import tempfile
from typing import Dict, List, Optional, Sequence

from mas_sync_ros.core.runkey import write_run_key
from mas_sync_ros.spawner import build

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_distributed  # noqa: E402,I100  (the sibling script)
import bench_floor  # noqa: E402,I100

REPO = Path(__file__).resolve().parents[2]
CONDITIONS = ('off', 'key')


def cpu_ms_per_tick(row: dict) -> float:
    """CPU milliseconds of all the run's processes per tick (t = 0 to the clock's exit)."""
    return 1e3 * sum(row['window_cpu_s'].values()) / row['ticks']


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark; return the exit status."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--rounds', type=int, default=4)
    p.add_argument('--layouts', type=bench_distributed.parse_layouts, default=[1, 10])
    p.add_argument('--horizon', type=float, default=5.0, help='sim seconds of each run')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--prefix', default=str(REPO / 'install'))
    p.add_argument('--out', default=None)
    p.add_argument('--json', default=None, help='write the figures here')
    args = p.parse_args(argv)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, bench_floor.raise_on_signal)
    prefix = Path(args.prefix)
    if build.ensure_built(REPO, prefix):
        print('colcon build: done', file=sys.stderr)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='mas_bench_key_'))
    out.mkdir(parents=True, exist_ok=True)
    key_file = out / 'run.key'
    if not key_file.exists():
        write_run_key(key_file)
    domain = (os.getpid() % 90) + 5
    rows: Dict[int, List[Dict[str, dict]]] = {k: [] for k in args.layouts}
    for r in range(args.rounds):
        for k in args.layouts:
            order = CONDITIONS if (r + k) % 2 == 0 else CONDITIONS[::-1]
            pair = {}
            for c in order:
                domain = domain % 90 + 5 + 1
                pair[c] = bench_distributed.run_project(
                    prefix, 30, k, 'lockstep', args.horizon, out / f'r{r}_k{k}_{c}', domain,
                    seed=args.seed, run_key_file=str(key_file) if c == 'key' else '')
            rows[k].append(pair)
            ratio = cpu_ms_per_tick(pair['key']) / cpu_ms_per_tick(pair['off'])
            print(f'round {r} layout {k}: ' + ', '.join(
                f'{c} {cpu_ms_per_tick(pair[c]):.3f} ms CPU/tick, '
                f'{pair[c]["ticks_per_s"]:.1f} ticks/s' for c in CONDITIONS)
                + f'; key/off CPU {ratio:.3f}', flush=True)
    summary = {}
    print('\nlayout  CPU ms/tick off  key   ratio (mean, min..max)   ticks/s off  key')
    for k, pairs in rows.items():
        cpu = {c: [cpu_ms_per_tick(p[c]) for p in pairs] for c in CONDITIONS}
        rate = {c: [p[c]['ticks_per_s'] for p in pairs] for c in CONDITIONS}
        ratios = [a / b for a, b in zip(cpu['key'], cpu['off'])]
        summary[k] = {'cpu_ms_per_tick': cpu, 'ticks_per_s': rate, 'cpu_ratios': ratios}
        mean = {c: statistics.fmean(cpu[c]) for c in CONDITIONS}
        print(f'{k:6d}  {mean["off"]:15.3f}  {mean["key"]:5.3f}'
              f'   {statistics.fmean(ratios):.3f} ({min(ratios):.3f}..{max(ratios):.3f})'
              f'          {statistics.fmean(rate["off"]):6.1f} '
              f'{statistics.fmean(rate["key"]):6.1f}')
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
