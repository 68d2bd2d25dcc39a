#!/usr/bin/env python3
"""
How the README's by-hand 30-agent loop ends: every node's exit status and exit moment, per run.

    .venv/bin/python scripts/bench/bench_by_hand_end.py [--runs 10] [--horizon 2]
        [--prefix install] [--domain 42]

Each run starts the 34 installed executables as the README's loop does (clock, leader,
fault_injector, monitor, 30 followers; ``config/demo.yaml`` with ``horizon`` cut to
``--horizon``; the README's environment: the package's loopback profile,
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``), each in its own session in a fresh directory, and
waits for all to exit.  It prints per run: how many exited 0, the statuses of the others,
the spread of the exit moments (last minus first) and how many nodes said that Fast DDS's
participant teardown spun (``destroy_saved_node``) or dumped stacks.  Exit status 0 when
every run had 34/34 nodes exiting 0 within ``--spread`` seconds of each other, else 1.
"""

import argparse
import collections
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from mas_sync_ros.spawner import build
import yaml

REPO = Path(__file__).resolve().parents[2]
#: What destroy_saved_node (nodes/lifecycle.py) writes when the participant teardown spun.
SPIN_LINE = "Fast DDS's participant teardown is still running"
#: What faulthandler writes when it dumps a stuck process's stacks.
DUMP_LINE = 'Timeout ('
#: Followers of the README's loop.
FOLLOWERS = 30
NODES = ('clock', 'leader', 'fault_injector', 'monitor')
POLL_S = 0.05


def _environment(prefix: Path, domain: int) -> dict:
    env = build.package_environment(prefix, dict(os.environ))
    config = prefix.resolve() / 'mas_sync_ros' / 'share' / 'mas_sync_ros' / 'config'
    for key in ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER'):
        env.pop(key, None)
    env.update(ROS_DOMAIN_ID=str(domain), RMW_IMPLEMENTATION='rmw_fastrtps_cpp',
               ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               FASTRTPS_DEFAULT_PROFILES_FILE=str(config / 'fastdds_loopback.xml'))
    return env


def one_run(prefix: Path, work: Path, horizon: float, domain: int, timeout_s: float) -> dict:
    """Start the loop's 34 nodes in ``work``; return statuses, exit moments and log tells."""
    config = prefix.resolve() / 'mas_sync_ros' / 'share' / 'mas_sync_ros' / 'config'
    data = yaml.safe_load((config / 'demo.yaml').read_text())
    data['/**']['ros__parameters']['horizon'] = float(horizon)
    params = work / 'demo.yaml'
    params.write_text(yaml.safe_dump(data))
    env = _environment(prefix, domain)
    commands = [(n, [str(build.executable(prefix, n)), '--ros-args', '--params-file',
                     str(params)]) for n in NODES]
    commands += [(f'follower_{i}', [str(build.executable(prefix, 'follower')), '--ros-args',
                                    '--params-file', str(params), '-p', f'agent_id:={i}'])
                 for i in range(1, FOLLOWERS + 1)]
    procs, logs, ended = {}, {}, {}
    for name, argv in commands:
        logs[name] = work / f'{name}.log'
        with open(logs[name], 'wb') as out:
            procs[name] = subprocess.Popen(argv, cwd=work, env=env, stdout=out,
                                           stderr=subprocess.STDOUT, start_new_session=True)
    started = time.monotonic()
    try:
        while len(ended) < len(procs) and time.monotonic() - started < timeout_s:
            for name, proc in procs.items():
                if name not in ended and proc.poll() is not None:
                    ended[name] = time.monotonic()
            time.sleep(POLL_S)
    finally:
        for name, proc in procs.items():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    texts = {n: p.read_text(errors='replace') for n, p in logs.items()}
    return {'codes': {n: p.returncode if n in ended else None for n, p in procs.items()},
            'ended': ended, 'wall_s': time.monotonic() - started,
            'spun': sorted(n for n, t in texts.items() if SPIN_LINE in t),
            'dumped': sorted(n for n, t in texts.items() if DUMP_LINE in t)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=10)
    parser.add_argument('--horizon', type=float, default=2.0, help='sim seconds per run')
    parser.add_argument('--prefix', type=Path, default=REPO / 'install')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 42)))
    parser.add_argument('--spread', type=float, default=5.0,
                        help='largest accepted spread of the exit moments [s]')
    parser.add_argument('--timeout', type=float, default=240.0, help='per run [s]')
    parser.add_argument('--keep', type=Path, default=None,
                        help='keep each run directory under this one')
    args = parser.parse_args(argv)
    build.ensure_built(REPO, args.prefix)
    build.byte_compile(args.prefix)
    good = 0
    print('run | exited 0 | others | exit spread [s] | wall [s] | teardown spun | stacks dumped')
    for k in range(1, args.runs + 1):
        if args.keep is not None:
            work = args.keep / f'run_{k:02d}'
            work.mkdir(parents=True, exist_ok=True)
            res = one_run(args.prefix, work, args.horizon, args.domain, args.timeout)
        else:
            with tempfile.TemporaryDirectory(prefix='by_hand_') as tmp:
                res = one_run(args.prefix, Path(tmp), args.horizon, args.domain, args.timeout)
        codes = res['codes']
        zero = sum(c == 0 for c in codes.values())
        others = collections.Counter(c for c in codes.values() if c != 0)
        moments = list(res['ended'].values())
        spread = max(moments) - min(moments) if moments else float('nan')
        ok = zero == len(codes) and spread <= args.spread
        good += ok
        print(f'{k} | {zero}/{len(codes)} | {dict(others) or "-"} | {spread:.2f} | '
              f'{res["wall_s"]:.1f} | {",".join(res["spun"]) or "-"} | '
              f'{",".join(res["dumped"]) or "-"}', flush=True)
    print(f'{good} of {args.runs} runs: every node exited 0 within {args.spread:g} s of each '
          'other')
    return 0 if good == args.runs else 1


if __name__ == '__main__':
    sys.exit(main())
