#!/usr/bin/env python3
"""
A flood on one agent's state topic in a lockstep run: what it costs its neighbours (issue 21).

``python scripts/bench/bench_flood.py --prefix install [--rate 5000] [--pairs 2] [--horizon 10]``:
pairs of 3-agent lockstep counterexample_3 runs, one without and one with a rogue
(``test/support/rogue.py --flood RATE``) writing forged samples of agent 2 without the run id on
``/agent_02/state`` from about 1 s in.  Agent 1 hears agent 2.  Per run: exit status, wall
time, the agents' late ticks (a tick at which a live input was late or absent), what agent 1
refused, and the CPU its sample callback took per call (``profile_callbacks``).  Run it
under ``flock /tmp/mas_heavy.lock`` on a shared machine.
"""

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, supervise

ROGUE = Path(__file__).resolve().parents[2] / 'test' / 'support' / 'rogue.py'
#: Records the run has before the rogue starts (record period 0.05 s: 0.5 s of sim time).
RECORDS_BEFORE = 10

SPAWNER = """
from mas_sync_ros.spawner import plan, supervise
from pathlib import Path
import sys
sys.exit(supervise.run(plan.RunConfig(Path(sys.argv[1]), 'counterexample_3', 3, Path(sys.argv[2]),
                                      int(sys.argv[3]), duration=600, horizon=float(sys.argv[4]),
                                      parameters=(('profile_callbacks', 'true'),))))
"""


def one_run(prefix: Path, out: Path, domain: int, horizon: float, rate: float) -> dict:
    """Run once (with a flood when ``rate``); return the figures."""
    group = supervise.ProcessGroup(out.parent / f'{out.name}_logs')
    started = time.monotonic()
    with group:
        run = group.start('run', [sys.executable, '-c', SPAWNER, str(prefix), str(out),
                                  str(domain), str(horizon)], dict(os.environ))
        trace = out / 'trace.csv'
        while not (trace.exists() and len(trace.read_text().splitlines()) > 4 * RECORDS_BEFORE):
            if run.poll() is not None:
                break
            time.sleep(0.05)
        if rate:
            env = build.package_environment(prefix, loopback_environment(
                domain, out.parent / f'{out.name}_dds'))
            group.start('rogue', [sys.executable, str(ROGUE), '/agent_02/state', '--flood',
                                  str(rate)], env)
        code = run.wait(timeout=900)
    wall = time.monotonic() - started
    summary = json.loads((out / 'summary.json').read_text())
    stats = out / 'agents' / 'agent_01.json'
    # A follower killed at the end (still busy with the flood) wrote no statistics.
    agent1 = json.loads(stats.read_text()) if stats.exists() else {'rejected': None}
    calls = agent1.get('profile', {}).get('calls', {})
    neighbour = calls.get('on_neighbour', {'count': 0, 'cpu_s': 0.0})
    sent = ''
    log = out.parent / f'{out.name}_logs' / 'rogue.log'
    if log.exists():
        sent = next((line for line in log.read_text().splitlines() if 'sent' in line), '')
    late = summary['lateness']
    return {'flood': rate, 'exit': code, 'wall_s': round(wall, 1),
            'late_ticks': late['late_ticks'], 'agent_ticks': late['agent_ticks'],
            'late_fraction': late['fraction'], 'missing': summary['missing_records'],
            'equal': summary.get('reference_check', {}).get('equal'),
            'agent1_rejected': agent1['rejected'], 'agent1_dropped': agent1.get('dropped'),
            'agent1_sample_calls': neighbour['count'],
            'agent1_us_per_sample_call': (round(neighbour['cpu_s'] / neighbour['count'] * 1e6, 1)
                                          if neighbour['count'] else None),
            'agent1_process_cpu_s': agent1.get('profile', {}).get('process_cpu_s'),
            'rogue': sent}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--prefix', default='install')
    parser.add_argument('--rate', type=float, default=5000.0)
    parser.add_argument('--pairs', type=int, default=2)
    parser.add_argument('--horizon', type=float, default=10.0)
    parser.add_argument('--domain-id', type=int, default=(os.getpid() % 80) + 10)
    args = parser.parse_args()
    base = Path(tempfile.mkdtemp(prefix='bench_flood_'))
    for k in range(args.pairs):
        for rate in (0.0, args.rate):
            out = base / f'run_{k}_{int(rate)}'
            figures = one_run(Path(args.prefix), out, args.domain_id + (k % 2), args.horizon,
                              rate)
            print(json.dumps(figures), flush=True)
    print(f'runs in {base}')


if __name__ == '__main__':
    main()
