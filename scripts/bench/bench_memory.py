#!/usr/bin/env python3
"""
Resident memory of one follower process against a bare rclpy node on the same environment.

    .venv/bin/python scripts/bench/bench_memory.py [--cache cold|warm] [--wait 5] \
        [--prefix install]

Starts the installed ``follower`` executable (agent 1 of ``paper_manipulators_30``, waiting
for a clock that never comes) and a bare rclpy process (one node, one publisher, spinning),
each on a ROS_DOMAIN_ID of its own, with the project's package and loopback DDS
environment; after ``--wait`` seconds reads ``VmRSS``, ``RssAnon``, ``RssFile`` and
``RssShmem`` from ``/proc/PID/status`` and whether any scipy library is mapped, prints both
and the ratio, and stops both by PID.  ``--cache`` selects the design cache the follower
finds (``MAS_SYNC_CACHE_DIR`` set to a fresh directory): ``cold`` leaves it empty, ``warm``
fills it first, as the spawner does.

    .venv/bin/python scripts/bench/bench_memory.py --runs [--scenarios all] [--layouts 1,10]

``--runs``: the follower processes during real lockstep runs instead, of every packaged
scenario (or ``--scenarios a,b``) in every layout of ``--layouts`` (agents per process; 1:
the ``follower`` executable, more: ``follower_group``), ``--horizon`` sim seconds each: the
largest VmRSS any follower process reached (sampled from ``/proc`` every 0.5 s) and the
run's exit status, one line per run, then the largest of all against ``--limit`` (80 MB).
Exit status 1 when a run failed or a follower process exceeded the limit.
"""

import argparse
import os
from pathlib import Path
import signal
import sys
import tempfile
import time

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, plan, supervise

REPO = Path(__file__).resolve().parents[2]
STATUS_KEYS = ('VmRSS', 'RssAnon', 'RssFile', 'RssShmem', 'VmHWM')
#: Environment variable naming the design cache directory (mas_sync_ros.core.design).
CACHE_ENV = 'MAS_SYNC_CACHE_DIR'
#: Longest wait for one ``--runs`` run, [s].
RUN_TIMEOUT_S = 300.0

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


def run_sizes(prefix, scenario, per_process, horizon, out, domain):
    """Run ``scenario`` in lockstep; return (largest follower VmRSS in MB, exit status)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_floor  # the sibling script: ProcSampler, children
    sc = load_scenario(scenario)
    config = plan.RunConfig(prefix, scenario, sc.n_agents, out, domain, horizon=horizon,
                            per_process=per_process)
    plan.warm_design_cache(config)
    build.byte_compile(prefix)
    cmds = plan.node_commands(config)
    env = build.node_environment(build.package_environment(
        prefix, loopback_environment(domain, out / 'dds')))
    followers = [n for n, _ in cmds if n.startswith('agent')]
    with bench_floor.children(out / 'logs') as group:
        for name, argv in cmds:
            group.start(name, argv, env)
        sampler = bench_floor.ProcSampler({n: p.pid for n, p in group.procs.items()})
        clock = group.procs['clock']
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while clock.poll() is None and time.monotonic() < deadline:
            sampler.sample()
            time.sleep(bench_floor.SAMPLE_PERIOD_S)
        sampler.sample()
        status = clock.poll()
    return sampler.max_rss(followers), status


def main_runs(args, prefix):
    """Measure the followers' memory in real runs (``--runs``); return the exit status."""
    from mas_sync_ros.core.scenario import packaged_scenarios
    scenarios = (packaged_scenarios() if args.scenarios == 'all'
                 else [s for s in args.scenarios.split(',') if s])
    layouts = [int(k) for k in args.layouts.split(',') if k.strip()]
    worst, failed = 0.0, False
    domain = args.domain_id if args.domain_id is not None else (os.getpid() % 80) + 5
    with tempfile.TemporaryDirectory(prefix='bench_memory_') as tmp:
        for scenario in scenarios:
            for k in layouts:
                domain = domain % 90 + 5
                rss, status = run_sizes(prefix, scenario, k, args.horizon,
                                        Path(tmp) / f'{scenario}_{k}', domain)
                failed |= status != 0 or rss is None
                worst = max(worst, rss or 0.0)
                print(f'{scenario:>26}  {k:>3} per process  largest follower VmRSS '
                      f'{rss or 0.0:6.1f} MB  clock exit {status}', flush=True)
    print(f'largest follower VmRSS of all runs: {worst:.1f} MB (limit {args.limit:g} MB)')
    return 1 if failed or worst > args.limit else 0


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
    p.add_argument('--runs', action='store_true',
                   help='measure the followers during lockstep runs (see above)')
    p.add_argument('--scenarios', default='all', help='with --runs: comma-separated, or all')
    p.add_argument('--layouts', default='1,10', help='with --runs: agents per process')
    p.add_argument('--horizon', type=float, default=2.0, help='with --runs: sim seconds')
    p.add_argument('--limit', type=float, default=80.0, help='with --runs: MB')
    args = p.parse_args()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_on_signal)
    prefix = Path(args.prefix)
    if build.ensure_built(REPO, prefix):
        print('colcon build: done', file=sys.stderr)
    if args.runs:
        sys.exit(main_runs(args, prefix))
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
        env_f = build.package_environment(
            prefix, loopback_environment(domain, tmp / 'dds_f', base))
        env_b = build.package_environment(
            prefix, loopback_environment(domain + 1, tmp / 'dds_b', base))
        follower = [str(build.executable(prefix, 'follower')), '--ros-args',
                    '-r', f'__ns:=/agent_{args.agent_id:02d}',
                    '-p', f'agent_id:={args.agent_id}', '-p', f'scenario:={args.scenario}']
        with supervise.ProcessGroup(tmp / 'logs') as group:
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
