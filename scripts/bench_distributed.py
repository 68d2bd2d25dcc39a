#!/usr/bin/env python3
"""
Benchmark of a distributed lockstep run: real-time factor, CPU per process, messages/s.

    .venv/bin/python scripts/bench_distributed.py [--agents 30] [--horizon 5] [--prefix install]

Starts clock, leader, injector, monitor and the agents of ``paper_manipulators_30`` (or of
``clustered_manipulators`` for another N) at a 10 ms control period, reads every child's CPU
time from /proc while it runs, and prints the figures.  The real-time factor is the sim time
run divided by the wall time between t = 0 and the horizon (from the clock's log).
"""

import argparse
import os
from pathlib import Path
import re
import signal
import sys
import tempfile
import time

from mas_sync_ros import spawn
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.dds import loopback_environment

CLK_TCK = os.sysconf('SC_CLK_TCK')
REPO = Path(__file__).resolve().parents[1]


def cpu_seconds(pid):
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def log_time(line):
    m = re.search(r'\[(\d+\.\d+)\]', line)
    return float(m.group(1)) if m else None


def _raise_on_signal(signum, _frame):
    """SIGTERM/SIGINT unwind the stack, so the process group stops every child."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument('--agents', type=int, default=30)
    p.add_argument('--horizon', type=float, default=5.0)
    p.add_argument('--prefix', default=str(REPO / 'install'),
                   help='colcon install prefix (rebuilt from this repository when stale)')
    p.add_argument('--agents-per-process', type=int, default=1)
    args = p.parse_args()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_on_signal)
    if spawn.ensure_built(REPO, Path(args.prefix)):
        print('colcon build: done', file=sys.stderr)
    name = 'paper_manipulators_30' if args.agents == 30 else 'clustered_manipulators'
    sets = [] if args.agents == 30 else [f'agents={args.agents}']
    sc = load_scenario(name, sets)
    out = Path(tempfile.mkdtemp(prefix='mas_bench_'))
    env = spawn.package_environment(Path(args.prefix),
                                    loopback_environment(os.getpid() % 90 + 5, out / 'dds'))
    extra = ['-p', f'horizon:={args.horizon}']
    if args.agents != 30:
        extra += ['-p', f'agents:={args.agents}']
    cmds = spawn.node_commands(Path(args.prefix), name, sc.n_agents, 1, 'lockstep', out, extra,
                               args.agents_per_process)
    cpu = {}
    started = time.monotonic()
    with spawn.ProcessGroup(out / 'logs') as group:
        for n, argv in cmds:
            group.start(n, argv, env)
        clock = group.procs['clock']
        while clock.poll() is None and time.monotonic() - started < 1800:
            for n, proc in group.procs.items():
                c = cpu_seconds(proc.pid)
                if c is not None:
                    cpu[n] = c
            time.sleep(0.5)
        time.sleep(1.0)
        failed = {n: p.poll() for n, p in group.procs.items() if p.poll() not in (None, 0)}
    if failed or clock.returncode != 0:
        print(f'the run failed (exit status {failed or clock.returncode}); logs in '
              f'{out / "logs"}', file=sys.stderr)
        return 1
    log = (out / 'logs' / 'clock.log').read_text().splitlines()
    found = [line for line in log if 'all nodes discovered' in line]
    t_disc = log_time(found[0]) if found else None
    disc = re.search(r'after ([\d.]+) s', found[0]) if found else None
    t_end = next((log_time(line) for line in log if 'horizon reached' in line), None)
    ticks = round(args.horizon / sc.simulation.control_period)
    print(f'processes: {len(cmds)} ({sc.n_agents} agents), control period '
          f'{sc.simulation.control_period * 1e3:g} ms, horizon {args.horizon:g} s, '
          f'{ticks} ticks')
    if disc:
        print(f'discovery (every publisher and subscriber seen by the clock): {disc.group(1)} s')
    if t_disc and t_end:
        settle = 1.0
        wall = t_end - 0.5 - (t_disc + settle)
        print(f'wall time t=0 -> horizon: {wall:.2f} s; '
              f'real-time factor {args.horizon / wall:.3f}')
        pub = (sc.n_agents + 2) * ticks / wall
        fan = sum(2 + int((sc.topology.src == s).sum()) for s in range(sc.n_agents + 1))
        # Counted from the protocol (each participant publishes once per tick, to its
        # out-neighbours, the monitor and the clock), not sniffed from the wire.
        print(f'messages published: {pub:.0f}/s; deliveries: {fan * ticks / wall:.0f}/s '
              '(one sample per participant and tick, times its subscribers)')
    followers = [v for k, v in cpu.items() if k.startswith('agent')]
    total_wall = time.monotonic() - started
    print(f'follower processes: {len(followers)} ({args.agents_per_process} agents each)')
    print(f'CPU per follower process: mean {sum(followers) / len(followers):.2f} s over '
          f'{total_wall:.0f} s wall ({100 * sum(followers) / len(followers) / total_wall:.1f} % '
          'of a core, start-up included)')
    for k in ('clock', 'leader', 'monitor', 'fault_injector'):
        print(f'CPU {k}: {cpu.get(k, float("nan")):.2f} s')
    print(f'total CPU: {sum(cpu.values()):.1f} s; run directory {out}')
    return 0


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:
        print(f'interrupted ({exc}); every child was stopped', file=sys.stderr)
        sys.exit(130)
