#!/usr/bin/env python3
"""
Benchmark of the centralized simulator: prints wall times and throughput.

    .venv/bin/python scripts/bench_simulator.py [--repeat 3] [--sizes 100,300,1000]

Figures: the paper's 30-agent scenario (30 s at 10 ms, sampled and continuous), and the
generated clustered network at larger N (sampled, 30 s at 10 ms).  Wall time is the median
of ``--repeat`` runs of ``simulate()`` (trace writing excluded); peak RSS of the process.
"""

import argparse
import resource
import statistics

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate


def timed(scenario, repeat):
    walls = []
    for _ in range(repeat):
        res = simulate(scenario, seed=1)
        walls.append(res.wall_time_s)
    return statistics.median(walls), res


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--sizes', default='100,300,1000')
    args = parser.parse_args()
    rows = [('paper_manipulators_30', ['mode=sampled'], 30),
            ('paper_manipulators_30', ['mode=continuous'], 30)]
    rows += [('clustered_manipulators', ['mode=sampled', f'agents={n}'], int(n))
             for n in args.sizes.split(',') if n]
    print(f'{"scenario":24s} {"mode":10s} {"N":>5s} {"wall [s]":>9s} {"ticks/s":>9s} '
          f'{"agent-ticks/s":>14s}')
    for name, sets, n in rows:
        sc = load_scenario(name, sets)
        wall, res = timed(sc, 1 if n >= 1000 else args.repeat)
        ticks = round(sc.simulation.horizon / sc.simulation.control_period)
        rate = f'{ticks / wall:9.0f}' if sc.simulation.mode == 'sampled' else f'{"-":>9s}'
        agent_rate = (f'{ticks * n / wall:14.3g}' if sc.simulation.mode == 'sampled'
                      else f'{"-":>14s}')
        print(f'{name:24s} {sc.simulation.mode:10s} {n:5d} {wall:9.3f} {rate} {agent_rate}',
              flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'peak RSS: {peak:.0f} MiB')


if __name__ == '__main__':
    main()
