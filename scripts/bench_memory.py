#!/usr/bin/env python3
"""
Resident memory of one follower process against a bare rclpy node on the same environment.

    .venv/bin/python scripts/bench_memory.py [--cache cold|warm] [--wait 5] [--prefix install]

Starts the installed ``follower`` executable (agent 1 of ``paper_manipulators_30``, waiting
for a clock that never comes) and a bare rclpy process (one node, one publisher, spinning),
each on a ROS_DOMAIN_ID of its own, with the project's package and loopback DDS
environment; after ``--wait`` seconds reads ``VmRSS``, ``RssAnon``, ``RssFile`` and
``RssShmem`` from ``/proc/PID/status`` and whether any scipy library is mapped, prints both
and the ratio, and stops both by PID.  ``--cache`` selects the design cache the follower
finds (``MAS_SYNC_CACHE_DIR`` set to a fresh directory): ``cold`` leaves it empty, ``warm``
fills it first, as the spawner does.
"""

import argparse
import os
from pathlib import Path
import signal
import sys
import tempfile
import time

from mas_sync_ros import spawn
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.dds import loopback_environment

REPO = Path(__file__).resolve().parents[1]
STATUS_KEYS = ('VmRSS', 'RssAnon', 'RssFile', 'RssShmem', 'VmHWM')
#: Environment variable naming the design cache directory (mas_sync_ros.core.design).
CACHE_ENV = 'MAS_SYNC_CACHE_DIR'

BARE_NODE = """
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('bare')
pub = node.create_publisher(JointState, 'state', 10)
executor = EventsExecutor()
executor.add_node(node)
never = Future()
try:
    while rclpy.ok():
        executor.spin_until_future_complete(never, timeout_sec=0.1)
except KeyboardInterrupt:
    pass
"""


def proc_status(pid):
    """``{key: kB}`` of :data:`STATUS_KEYS` from ``/proc/PID/status`` (empty if it is gone)."""
    out = {}
    try:
        text = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return out
    for line in text.splitlines():
        key, _, value = line.partition(':')
        if key in STATUS_KEYS:
            out[key] = int(value.split()[0])
    return out


def maps_scipy(pid):
    """Whether any file of scipy is mapped into the process."""
    try:
        return '/site-packages/scipy/' in Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return None


def _raise_on_signal(signum, _frame):
    """SIGTERM/SIGINT unwind the stack, so the process group stops every child."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _fmt(status):
    return '  '.join(f'{k} {status.get(k, 0) / 1024:6.1f} MB' for k in STATUS_KEYS)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument('--prefix', default=str(REPO / 'install'),
                   help='colcon install prefix (rebuilt from this repository when stale)')
    p.add_argument('--scenario', default='paper_manipulators_30')
    p.add_argument('--agent-id', type=int, default=1)
    p.add_argument('--wait', type=float, default=5.0, help='seconds before reading /proc')
    p.add_argument('--cache', choices=('cold', 'warm'), default='warm')
    p.add_argument('--domain-id', type=int, default=None)
    args = p.parse_args()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_on_signal)
    prefix = Path(args.prefix)
    if spawn.ensure_built(REPO, prefix):
        print('colcon build: done', file=sys.stderr)
    domain = args.domain_id if args.domain_id is not None else (os.getpid() % 80) + 5
    with tempfile.TemporaryDirectory(prefix='bench_memory_') as tmp:
        tmp = Path(tmp)
        cache_dir = tmp / 'cache'
        cache_dir.mkdir()
        if args.cache == 'warm':
            try:
                from mas_sync_ros.core.design import warm_cache
            except ImportError:  # a tree without the design cache
                print('no design cache in this tree: warm = cold', file=sys.stderr)
            else:
                os.environ[CACHE_ENV] = str(cache_dir)
                warm_cache(load_scenario(args.scenario))
        base = dict(os.environ, **{CACHE_ENV: str(cache_dir)})
        env_f = spawn.package_environment(
            prefix, loopback_environment(domain, tmp / 'dds_f', base))
        env_b = spawn.package_environment(
            prefix, loopback_environment(domain + 1, tmp / 'dds_b', base))
        follower = [str(spawn.executable(prefix, 'follower')), '--ros-args',
                    '-r', f'__ns:=/agent_{args.agent_id:02d}',
                    '-p', f'agent_id:={args.agent_id}', '-p', f'scenario:={args.scenario}']
        with spawn.ProcessGroup(tmp / 'logs') as group:
            pf = group.start('follower', follower, env_f)
            pb = group.start('bare', [sys.executable, '-c', BARE_NODE], env_b)
            time.sleep(args.wait)
            rows = []
            for name, proc in (('follower', pf), ('bare rclpy', pb)):
                if proc.poll() is not None:
                    log = (tmp / 'logs' / f'{name.split()[0]}.log').read_text()
                    sys.exit(f'{name} exited with {proc.returncode}:\n{log[-2000:]}')
                rows.append((name, proc.pid, proc_status(proc.pid), maps_scipy(proc.pid)))
            group.stop_all()
    print(f'scenario {args.scenario}, agent {args.agent_id}, cache {args.cache}, '
          f'after {args.wait:.1f} s, ROS_DOMAIN_ID {domain}/{domain + 1}')
    for name, pid, status, scipy in rows:
        print(f'{name:>10} (pid {pid}): {_fmt(status)}  scipy mapped: {scipy}')
    f_rss, b_rss = rows[0][2].get('VmRSS', 0), rows[1][2].get('VmRSS', 0)
    if b_rss:
        print(f'follower / bare rclpy VmRSS: {f_rss / b_rss:.2f} '
              f'({(f_rss - b_rss) / 1024:+.1f} MB)')


if __name__ == '__main__':
    main()
