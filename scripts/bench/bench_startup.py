#!/usr/bin/env python3
"""
Start-up of a run against its floor: spawn -> "all nodes discovered", simple and server.

    .venv/bin/python scripts/bench/bench_startup.py [--sizes 5,34,100] [--discovery simple,server]
        [--horizon 0.5] [--prefix install]

For each size N (processes of the run without the discovery server) it measures, one after
the other:

- the **floor**: N bare rclpy processes started at once (each imports rclpy, numpy and yaml,
  calls ``rclpy.init()``, creates one node and prints the wall time; the project's loopback
  DDS environment; no discovery is waited for): the time from the start to the last node;
- the project's **spawn -> discovered** for each ``--discovery`` mode: the spawner started as
  a user starts it (``python -m mas_sync_ros.spawner``, lockstep, ``--horizon`` sim seconds),
  from its start to the wall stamp of the clock's "all nodes discovered" line, with the
  run's exit status (0: it reached its horizon equal to the sampled simulation).

The layouts: N = 5 is paper_manipulators_30 with its 30 agents in one ``follower_group``
(4 + 1 processes), N = 34 the same one agent per process, any other N
``clustered_manipulators`` with N - 4 agents one per process (100: 96 agents).  Prints one
table (seconds and the ratio to the floor), the eth0 tx counter before and after and the load
average; the figures go to ``OUT/startup.json``.  Every child is stopped by PID whatever
happens; exit status 0 when every run ended with status 0, 1 otherwise, 130 if interrupted.
"""

import argparse
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

from mas_sync_ros.ros.dds import DISCOVERY_MODES, loopback_environment
from mas_sync_ros.spawner import build

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_floor  # noqa: E402,I100  (the sibling script)
import procstat  # noqa: E402,I100  (the sibling module)

REPO = Path(__file__).resolve().parents[2]
#: The infrastructure processes of a run: clock, leader, fault injector, monitor.
INFRA_PROCESSES = 4
#: The line a floor process prints once its node exists, and the clock's at t = 0 discovery.
MARK_NODE = 'STARTUP node '
MARK_DISCOVERED = 'all nodes discovered'
#: Longest wait for the floor's processes and for one project run, [s].
FLOOR_TIMEOUT_S = 300.0
RUN_TIMEOUT_S = 600.0
POLL_S = 0.25

BARE_PROCESS = """
import time
import numpy  # noqa: F401  (what every node of the project imports)
import rclpy
import yaml  # noqa: F401
rclpy.init()
node = rclpy.create_node('startup_floor_%d')
print('STARTUP node %%.6f' %% time.time(), flush=True)
try:
    time.sleep(3600)
except KeyboardInterrupt:
    pass
"""


def layout(n_processes: int) -> Dict[str, object]:
    """Return the scenario, agents and agents per process of a run of ``n_processes``."""
    followers = n_processes - INFRA_PROCESSES
    if followers < 1:
        raise ValueError(f'{n_processes} processes: a run has at least {INFRA_PROCESSES + 1}')
    agents = 30 if n_processes <= 34 else followers
    return {'scenario': 'paper_manipulators_30' if agents == 30 else 'clustered_manipulators',
            'agents': agents, 'per_process': math.ceil(agents / followers)}


def run_floor(n: int, out: Path, domain_id: int) -> float:
    """Start ``n`` bare rclpy processes at once; return seconds until the last has its node."""
    env = loopback_environment(domain_id, out / 'dds')
    with bench_floor.children(out / 'logs') as group:
        started = time.time()
        for i in range(n):
            group.start(f'bare_{i:03d}', [sys.executable, '-c', BARE_PROCESS % i], env)
        stamps: Dict[str, float] = {}
        while len(stamps) < n:
            if time.time() - started > FLOOR_TIMEOUT_S:
                raise bench_floor.RunFailed(f'floor: {len(stamps)} of {n} nodes after '
                                            f'{FLOOR_TIMEOUT_S:g} s')
            for name, proc in group.procs.items():
                if name in stamps:
                    continue
                text = bench_floor._read(out / 'logs' / f'{name}.log')
                found = re.search(MARK_NODE + r'([\d.]+)', text)
                if found:
                    stamps[name] = float(found.group(1))
                elif proc.poll() is not None:
                    raise bench_floor.RunFailed(f'floor: {name} exited with {proc.poll()}:\n'
                                                f'    {bench_floor._tail(out / "logs" / name)}')
            time.sleep(POLL_S)
    return max(stamps.values()) - started


def run_spawn(prefix: Path, n: int, discovery: str, horizon: float, out: Path,
              domain_id: int) -> Dict[str, object]:
    """Run the spawner for a run of ``n`` processes; return its start-up and exit status."""
    spec = layout(n)
    argv = [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(prefix),
            '--scenario', str(spec['scenario']), '--agents', str(spec['agents']),
            '--agents-per-process', str(spec['per_process']), '--horizon', str(horizon),
            '--domain-id', str(domain_id), '--discovery', discovery, '--out', str(out / 'run')]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(REPO), os.environ.get('PYTHONPATH')) if p))
    with bench_floor.children(out) as group:
        started = time.time()
        proc = group.start('spawn', argv, env)
        try:
            status = proc.wait(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            status = None
    clock_log = bench_floor._read(out / 'run' / 'logs' / 'clock.log')
    found = [line for line in clock_log.splitlines() if MARK_DISCOVERED in line]
    stamp = re.search(r'\[(\d+\.\d+)\]', found[0]) if found else None
    spawn_log = bench_floor._read(out / 'spawn.log')
    return {'discovery': discovery, 'processes': n + (discovery == 'server'), **spec,
            'discovered_s': float(stamp.group(1)) - started if stamp else None,
            'exit_status': status, 'equal': 'equal to the sampled simulation' in spawn_log,
            'out': str(out)}


def _f(value: Optional[float], spec: str) -> str:
    return 'n/a' if value is None else format(value, spec)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark; return the exit status."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--sizes', default='5,34,100',
                   help='processes per run (without the server), comma-separated')
    p.add_argument('--discovery', default=','.join(DISCOVERY_MODES),
                   help='discovery modes to run, comma-separated (simple,server)')
    p.add_argument('--no-floor', action='store_true', help='skip the floor')
    p.add_argument('--horizon', type=float, default=0.5, help='sim seconds of each run')
    p.add_argument('--prefix', default=str(REPO / 'install'),
                   help='colcon install prefix (rebuilt from this repository when stale)')
    p.add_argument('--out', default=None, help='directory of the runs (default: a temporary one)')
    args = p.parse_args(argv)
    try:
        sizes = [int(v) for v in args.sizes.split(',') if v.strip()]
        for n in sizes:
            layout(n)
        modes = [m.strip() for m in args.discovery.split(',') if m.strip()]
        unknown = [m for m in modes if m not in DISCOVERY_MODES]
        if unknown or not sizes:
            raise ValueError(f'--discovery: {",".join(unknown)} is not one of '
                             f'{",".join(DISCOVERY_MODES)}' if unknown else '--sizes: none')
    except ValueError as exc:
        print(f'bench_startup: error: {exc}', file=sys.stderr)
        return 2
    for sig in (bench_floor.signal.SIGINT, bench_floor.signal.SIGTERM):
        bench_floor.signal.signal(sig, bench_floor.raise_on_signal)
    prefix = Path(args.prefix)
    try:
        if build.ensure_built(REPO, prefix):
            print('colcon build: done', file=sys.stderr)
    except RuntimeError as exc:
        print(f'bench_startup: error: {exc}', file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='mas_startup_'))
    out.mkdir(parents=True, exist_ok=True)
    tx0, load0 = bench_floor.eth0_tx_packets(), procstat.load_average()
    print(f'load average before: {load0}; results in {out}', flush=True)
    rows: List[Dict[str, object]] = []
    failed = False
    offset = 0
    for n in sizes:
        row: Dict[str, object] = {'processes': n, 'runs': []}
        rows.append(row)
        if not args.no_floor:
            offset += 1
            try:
                row['floor_s'] = run_floor(n, out / f'floor_{n}',
                                           bench_floor.default_domain_id(offset))
                print(f'[floor] {n} bare rclpy processes: last node after '
                      f'{row["floor_s"]:.1f} s', flush=True)
            except bench_floor.RunFailed as exc:
                failed = True
                print(f'bench_startup: error: {exc}', file=sys.stderr, flush=True)
        for mode in modes:
            offset += 1
            r = run_spawn(prefix, n, mode, args.horizon, out / f'{mode}_{n}',
                          bench_floor.default_domain_id(offset))
            row['runs'].append(r)
            failed |= r['exit_status'] != 0
            print(f'[{mode}] {r["processes"]} processes: spawn -> discovered '
                  f'{_f(r["discovered_s"], ".1f")} s, exit {r["exit_status"]}, '
                  f'equal {r["equal"]}', flush=True)
    print('\nprocesses  floor s  ' + '  '.join(f'{m + " s":>8}  x floor' for m in modes))
    for row in rows:
        floor = row.get('floor_s')
        cells = []
        for r in row['runs']:
            ratio = r['discovered_s'] / floor if floor and r['discovered_s'] else None
            cells.append(f'{_f(r["discovered_s"], ".1f"):>8}  {_f(ratio, ".2f"):>7}')
        print(f'{row["processes"]:>9}  {_f(floor, ".1f"):>7}  ' + '  '.join(cells))
    tx1 = bench_floor.eth0_tx_packets()
    print(f'\nload average before: {load0}; after: {procstat.load_average()}')
    if tx0 is not None and tx1 is not None:
        print(f'eth0 tx packets: {tx0} -> {tx1} ({tx1 - tx0:+d})')
    (out / 'startup.json').write_text(json.dumps(rows, indent=1))
    return 1 if failed else 0


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:
        print(f'bench_startup: interrupted ({exc}); every child was stopped', file=sys.stderr)
        sys.exit(130)
