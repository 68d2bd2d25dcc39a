#!/usr/bin/env python3
"""
Benchmark of the centralized simulator: prints wall times, ratios and peak memory.

    .venv/bin/python scripts/bench/bench_simulator.py [--repeat 3] [--sizes 100,300,1000]
        [--big 10000] [--big-horizon 30]

Figures:

* the paper's 30-agent scenario (30 s at 10 ms), sampled, and the generated clustered
  network at larger N (sampled, 30 s): median wall time of ``--repeat`` runs of
  ``simulate()`` (trace writing excluded);
* the continuous mode of ``paper_manipulators_30`` (ntm and plain, fixed and adaptive gain,
  30 s) beside a plain implementation of the same model measured in the same process:
  one ``solve_ivp`` (RK45, the scenario's rtol and atol, error coordinates) per link
  segment with a dense coupling matrix (:func:`plain_continuous`); the ratio is the figure to
  track, the absolute times move with the machine's load;
* ``--big`` agents (``clustered_manipulators``, ``--big-horizon`` s) as ``mas-sync simulate``
  runs them, all in (loading, simulation, trace, summary), in a child process each for the
  ``auto`` trace format and for CSV (``--big-csv``), with the child's peak RSS.  ``--big 0``
  skips them.
"""

import argparse
import json
import os
from pathlib import Path
import resource
import statistics
import subprocess
import sys
import tempfile
import time

from mas_sync_ros.core.graph import mapped_weights, reachable
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np

#: The continuous cases compared with the plain implementation.
CONTINUOUS_CASES = (('ntm', 'fixed'), ('plain', 'fixed'), ('ntm', 'adaptive'),
                    ('plain', 'adaptive'))
#: Relative agreement the plain implementation's final error must have with the simulator's
#: for its time to count (it is the same model, integrated by another method).
PLAIN_AGREEMENT_RTOL = 1e-4


def timed(scenario, repeat):
    walls = []
    for _ in range(repeat):
        res = simulate(scenario, seed=1)
        walls.append(res.wall_time_s)
    return statistics.median(walls), res


def plain_continuous(sc, seed=1):
    """
    Integrate the continuous closed loop plainly: ``solve_ivp`` RK45 per link segment.

    State ``[x0, e_1..e_N, gamma]``; ``xi = G e`` with ``G = W - diag(W 1 + iota)`` built
    densely per segment; records by ``t_eval``.  Returns (wall time [s], final largest
    error norm).
    """
    from scipy.integrate import solve_ivp
    start = time.perf_counter()
    sim, ctl, topo, plant = sc.simulation, sc.control, sc.topology, sc.plant
    n_agents, n = topo.n_agents, plant.n
    from mas_sync_ros.core.design import scenario_design
    design = scenario_design(sc)
    inj = design.injection(plant.B)
    w_omega = design.omega_weight
    schedule = sc.link_schedule(seed)
    x0 = sc.initial.leader.copy()
    e = sc.initial.follower_states(n_agents, seed) - x0
    y = np.concatenate([x0, e.ravel(), np.full(n_agents, ctl.gamma0)])
    src0, dst0 = np.maximum(topo.src, 1) - 1, topo.dst - 1
    record_times = np.arange(int(round(sim.horizon / sim.record_period)) + 1) \
        * sim.record_period
    records = []
    for t0, t1, live in schedule.segments(sim.horizon):
        weights, iota = mapped_weights(topo, live, reachable(topo, live), ctl.protocol)
        g = np.zeros((n_agents, n_agents))
        np.add.at(g, (dst0, src0), weights)
        g -= np.diag(g.sum(axis=1) + iota)

        def rhs(_t, yv, g=g):
            xr = yv[:n]
            er = yv[n:n + n_agents * n].reshape(n_agents, n)
            zeta = design.output(g @ er)
            if ctl.gain == 'fixed':
                gain, rate = np.full(n_agents, ctl.kappa), np.zeros(n_agents)
            else:
                rate = np.einsum('mi,ij,mj->m', zeta, w_omega, zeta)
                gain = yv[n + n_agents * n:] + rate
            dx0 = plant.A @ xr + plant.nonlinearity(xr)
            de = er @ plant.A.T + plant.nonlinearity_diff(xr, er) + gain[:, None] * (
                zeta @ inj.T)
            return np.concatenate([dx0, de.ravel(), rate])

        inside = record_times[(record_times >= t0) & (record_times < t1)]
        sol = solve_ivp(rhs, (t0, t1), y, method='RK45', rtol=sim.rtol, atol=sim.atol,
                        t_eval=np.append(inside, t1))
        records.append(sol.y[:, :-1])
        y = sol.y[:, -1]
    final = np.linalg.norm(y[n:n + n_agents * n].reshape(n_agents, n), axis=1).max()
    return time.perf_counter() - start, float(final)


#: The child of a ``--big`` run: ``mas-sync simulate`` as the command line runs it, then its
#: own peak RSS as the last line.
CHILD = ('import json, resource, sys; from mas_sync_ros.tool.cli import main; '
         'rc = main(sys.argv[1:]);'
         ' print(json.dumps({"peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF)'
         '.ru_maxrss / 1024})); sys.exit(rc)')


def big_run(agents, horizon, trace_format):
    """Run ``mas-sync simulate clustered_manipulators`` for ``agents`` in a child process."""
    with tempfile.TemporaryDirectory(prefix='bench_big_') as tmp:
        out = Path(tmp) / 'run'
        start = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, '-c', CHILD, 'simulate', 'clustered_manipulators', '--set',
             f'agents={agents}', '--set', f'horizon={horizon:g}', '--trace-format',
             trace_format, '--out', str(out), '--quiet'],
            capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise RuntimeError(f'the {agents}-agent run failed: {proc.stderr}')
        lines = proc.stdout.strip().splitlines()
        peak = json.loads(lines[-1])['peak_rss_mib']
        summary = json.loads((out / 'summary.json').read_text())
        trace = next(p for p in out.iterdir() if p.name.startswith('trace.'))
        return {'wall_s': wall, 'simulation_s': summary['wall_time_s'], 'peak_mib': peak,
                'trace': trace.name, 'trace_mb': trace.stat().st_size / 1e6,
                'final_max_error': summary['final_max_error']}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--sizes', default='100,300,1000')
    parser.add_argument('--big', type=int, default=10000,
                        help='agents of the all-in run (0: none)')
    parser.add_argument('--big-horizon', type=float, default=30.0)
    parser.add_argument('--big-csv', action='store_true',
                        help='also the all-in run with --trace-format csv (minutes)')
    parser.add_argument('--no-continuous', action='store_true')
    args = parser.parse_args()
    rows = [('paper_manipulators_30', ['mode=sampled'], 30)]
    rows += [('clustered_manipulators', ['mode=sampled', f'agents={n}'], int(n))
             for n in args.sizes.split(',') if n]
    print(f'{"scenario":24s} {"mode":10s} {"N":>5s} {"wall [s]":>9s} {"ticks/s":>9s} '
          f'{"agent-ticks/s":>14s}')
    for name, sets, n in rows:
        sc = load_scenario(name, sets)
        wall, res = timed(sc, 1 if n >= 1000 else args.repeat)
        ticks = round(sc.simulation.horizon / sc.simulation.control_period)
        print(f'{name:24s} {sc.simulation.mode:10s} {n:5d} {wall:9.3f} {ticks / wall:9.0f} '
              f'{ticks * n / wall:14.3g}', flush=True)
    if not args.no_continuous:
        print('\ncontinuous paper_manipulators_30, 30 s: simulator vs plain solve_ivp RK45 '
              f'(medians of {args.repeat})')
        print(f'{"protocol":8s} {"gain":9s} {"simulator [s]":>13s} {"plain [s]":>10s} '
              f'{"ratio":>6s} {"final error":>12s} {"plain final":>12s}')
        for protocol, gain in CONTINUOUS_CASES:
            sc = load_scenario('paper_manipulators_30', ['mode=continuous',
                                                         f'protocol={protocol}',
                                                         f'gain={gain}'])
            ours, plain, mine, theirs = [], [], None, None
            for _ in range(args.repeat):  # interleaved: both see the same load
                res = simulate(sc, seed=1)
                ours.append(res.wall_time_s)
                mine = float(res.error_norm[-1].max())
                wall, theirs = plain_continuous(sc)
                plain.append(wall)
            if abs(theirs - mine) > PLAIN_AGREEMENT_RTOL * abs(mine):
                raise RuntimeError(f'the plain implementation disagrees: {theirs} vs {mine}')
            a, b = statistics.median(ours), statistics.median(plain)
            print(f'{protocol:8s} {gain:9s} {a:13.2f} {b:10.2f} {a / b:6.2f} {mine:12.6g} '
                  f'{theirs:12.6g}', flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f'peak RSS of this process: {peak:.0f} MiB')
    if args.big:
        print(f'\nmas-sync simulate clustered_manipulators --set agents={args.big} --set '
              f'horizon={args.big_horizon:g}, all in (child process)')
        formats = ['auto'] + (['csv'] if args.big_csv else [])
        for fmt in formats:
            r = big_run(args.big, args.big_horizon, fmt)
            print(f'--trace-format {fmt:7s}: {r["wall_s"]:.1f} s wall (simulation '
                  f'{r["simulation_s"]:.1f} s), peak RSS {r["peak_mib"]:.0f} MiB, '
                  f'{r["trace"]} {r["trace_mb"]:.0f} MB, final_max_error '
                  f'{r["final_max_error"]!r}', flush=True)


if __name__ == '__main__':
    main()
