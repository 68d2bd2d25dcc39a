#!/usr/bin/env python3
"""
Where a follower process's CPU goes per tick, callback by callback, in a real lockstep run.

    .venv/bin/python scripts/bench/profile_followers.py [--agents-per-process 1] [--horizon 6]
        [--scenario paper_manipulators_30] [--seed 1] [--keep DIR]

Runs the distributed system (the spawner, lockstep clock) with every follower's
``profile_callbacks`` parameter on: each follower process times the thread CPU of its
callbacks (``on_clock``, ``on_neighbour``, ``on_links``, ``on_leader``, ``on_deadline``,
``_handle``), of the stepper calls inside them and of sending the samples (``_send``,
inside the stepper calls: encoding and ``publish``), and writes the sums to its statistics
file at exit.  Printed:
per follower process and tick, the mean of each figure over the processes, in ms, and the
process CPU of the same window (first clock tick to exit): what is not under a callback
there is rclpy's executor and Fast DDS's threads.  py-spy on 34 processes sharing two cores
counts a descheduled thread as busy; thread CPU time does not.

Exit status: the spawner's (0 a complete run, 3 degraded: its figures are printed anyway).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
from typing import Dict, List, Optional, Sequence

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.spawner import build, plan, supervise

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_floor  # noqa: E402,I100  (the sibling script)

REPO = Path(__file__).resolve().parents[2]
#: Figures nested in another (printed indented, not added to the callbacks' total).
NESTED = ('stepper.', '_send')


def profiles(run_dir: Path) -> List[Dict[str, object]]:
    """One profile per follower process (a group writes its profile in each agent's file)."""
    seen, out = set(), []
    for path in sorted((run_dir / 'agents').glob('agent_*.json')):
        stats = json.loads(path.read_text())
        prof = stats.get('profile')
        if prof is None:
            continue
        key = json.dumps(prof, sort_keys=True)
        if key not in seen:
            seen.add(key)
            out.append({**prof, 'ticks': stats['controlled_ticks'] + 1})
    return out


def table(profs: Sequence[Dict[str, object]]) -> List[str]:
    """Lines of mean ms per process and tick, and calls per tick, per figure."""
    names = sorted({n for p in profs for n in p['calls']})
    per_tick = {n: [p['calls'].get(n, {'cpu_s': 0.0})['cpu_s'] / p['ticks'] for p in profs]
                for n in names}
    calls = {n: [p['calls'].get(n, {'count': 0})['count'] / p['ticks'] for p in profs]
             for n in names}
    windows = [p['process_cpu_s'] / p['ticks'] for p in profs if p['process_cpu_s']]
    lines = [f'{len(profs)} follower processes, {profs[0]["ticks"]} ticks each; ms of CPU per '
             'process and tick (calls per tick)']
    top = sum(sum(v) / len(v) for n, v in per_tick.items() if not n.startswith(NESTED))
    for n in sorted(names, key=lambda n: (n.startswith(NESTED), -sum(per_tick[n]))):
        indent = '    ' if n.startswith(NESTED) else '  '
        lines.append(f'{indent}{n:22s} {1e3 * sum(per_tick[n]) / len(profs):7.3f} ms '
                     f'({sum(calls[n]) / len(profs):.2f})')
    lines.append(f'  {"callbacks":22s} {1e3 * top:7.3f} ms')
    if windows:
        whole = sum(windows) / len(windows)
        lines.append(f'  {"process":22s} {1e3 * whole:7.3f} ms (executor and DDS threads: '
                     f'{1e3 * (whole - top):.3f} ms)')
    return lines


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run, collect, print."""
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[1])
    p.add_argument('--scenario', default='paper_manipulators_30')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--horizon', type=float, default=6.0, help='simulated seconds (default 6)')
    p.add_argument('--agents-per-process', type=int, default=1)
    p.add_argument('--keep', type=Path, default=None, help='run directory to keep')
    p.add_argument('--prefix', type=Path, default=REPO / 'install')
    p.add_argument('--no-run-key', action='store_true',
                   help="run without a run key (the spawner's default makes one)")
    args = p.parse_args(argv)
    if args.horizon <= 0 or args.agents_per_process < 1:
        p.error('--horizon must be > 0 and --agents-per-process >= 1')
    build.ensure_built(REPO, args.prefix)
    n_agents = load_scenario(args.scenario).n_agents
    with tempfile.TemporaryDirectory(prefix='mas_profile_') as tmp:
        out = args.keep or Path(tmp) / 'run'
        code = supervise.run(plan.RunConfig(args.prefix, args.scenario, n_agents, out,
                                            bench_floor.default_domain_id(), seed=args.seed,
                                            duration=None, per_process=args.agents_per_process,
                                            horizon=args.horizon,
                                            make_run_key=not args.no_run_key,
                                            parameters=(('profile_callbacks', 'true'),)))
        profs = profiles(out)
        if not profs:
            print('profile_followers: no follower wrote a profile', file=sys.stderr)
            return code or 1
        print('\n'.join(table(profs)))
    return code


if __name__ == '__main__':
    sys.exit(main())
