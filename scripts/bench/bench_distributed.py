#!/usr/bin/env python3
"""
Benchmark of the distributed system against the lockstep floor of bare rclpy, per layout.

    .venv/bin/python scripts/bench/bench_distributed.py [--layouts 1,10,30] [--horizon 5]
        [--ticks 1500] [--no-realtime] [--realtime-layouts 1,10] [--realtime-horizon 10]
        [--prefix install] [--plant internal|nodes]

For each layout (agents per process) it runs the floor (``scripts/bench/bench_floor.py``: a bare
rclpy barrier with the project's message pattern, environment, QoS, executor and process
layout) and then the project's lockstep run of ``paper_manipulators_30`` (or of
``clustered_manipulators`` for another ``--agents``) at a 10 ms control period, one after the
other, and prints floor ticks/s, project ticks/s (sim ticks / wall between t = 0 and the
horizon, from the clock's log), the project's real-time factor and the ratio project/floor:
the ratio is the figure to track, as absolute rates move with the machine's load.  Per
layout it also prints the largest follower-process VmRSS (sampled from /proc while it runs)
and the mean CPU per follower process over the run.

With ``--realtime`` (the default) it then runs the project with the realtime clock at factor
1.0 for each of ``--realtime-layouts`` (agents per process; default 1 and 10), simulates
the same links centrally (``mas-sync simulate --schedule RUN/links.json``, sampled mode, the
run's delay bound) and prints ``mas-sync compare``'s largest error
difference, the final largest error of both, and the fraction of agent-ticks late or missing
when the run's ``summary.json`` reports ``lateness``.

With ``--scale 300,1000,3000`` it instead runs ``clustered_manipulators`` with that many
agents, ``--scale-per-process`` (100) per ``follower_group`` process, ``--horizon`` sim
seconds in lockstep, through the spawner as a user starts it, and prints per size: the wall
time all in (spawner start to exit), spawn -> "all nodes discovered", the clock's real-time
factor, the largest and mean VmRSS of the follower processes and of any process, the
machine's free memory at its lowest, and the spawner's reference check (equal to the sampled
simulation of the run's links, largest difference).

Exit status: 0 when every run completed, 1 when one failed (the others still run), 130 when
interrupted; every child is stopped in every case.
"""

import argparse
import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

from mas_sync_ros.core.difference import describe
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, plan, supervise

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_floor  # noqa: E402,I100  (the sibling script)
from bench_floor import ProcSampler, RunFailed  # noqa: E402,I100
import procstat  # noqa: E402,I100  (the sibling module)

REPO = Path(__file__).resolve().parents[2]
#: What the clock logs at t = 0 discovery and at the horizon.
MARK_DISCOVERED = 'all nodes discovered'
MARK_HORIZON = 'horizon reached'
#: The clock's defaults: wall seconds from discovery to t = 0, and from the last tick to the
#: 'horizon reached' line.
SETTLE_S = 1.0
HORIZON_LINGER_S = 0.5
#: The real-time factor's reference period, [s].
PERIOD_S = 0.01


def log_time(line: str) -> Optional[float]:
    """Wall time stamp ``[1734....123]`` of a ROS log line."""
    m = re.search(r'\[(\d+\.\d+)\]', line)
    return float(m.group(1)) if m else None


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


def _tail(path: Path, lines: int = 8) -> str:
    text = _read(path).strip().splitlines()
    return '\n    '.join(text[-lines:]) if text else '(empty log)'


def run_project(prefix: Path, n_agents: int, per_process: int, mode: str, horizon: float,
                out: Path, domain_id: int, live: Optional[plan.LiveAddress] = None, seed: int = 1,
                timeout_s: float = 1800.0, real_time_factor: Optional[float] = None,
                run_key_file: str = '', plant: str = 'internal') -> dict:
    """
    Run the project once (``plan.node_commands``); return its figures.

    Returns
    -------
    dict
        ``processes, ticks, wall_s`` (t = 0 to the horizon, from the clock's log),
        ``ticks_per_s, real_time_factor, discovery_s, follower_max_rss_mb,
        follower_cpu_percent`` (mean per follower process from t = 0 to the clock's exit),
        ``cpu_s`` per process, ``window_cpu_s`` per process (from t = 0 to the clock's
        exit), ``out``.  With ``run_key_file`` every node is given that key.

    Raises
    ------
    RunFailed
        When any node exits with an error or before the clock, or the run times out.

    """
    name, sets, sc = bench_floor.bench_scenario(n_agents)
    out.mkdir(parents=True, exist_ok=True)
    env = build.node_environment(build.package_environment(prefix, loopback_environment(
        domain_id, out / 'dds')))
    config = plan.RunConfig(prefix, name, sc.n_agents, out, domain_id, seed=seed, mode=mode,
                            horizon=horizon, agents=sc.n_agents if sets else None,
                            real_time_factor=real_time_factor, per_process=per_process,
                            live=live, run_key_file=run_key_file or None, plant=plant)
    try:  # what supervise.run does: no follower computes the design or imports scipy
        plan.warm_design_cache(config)
    except ValueError as exc:
        raise RunFailed(f'project: the gain design of {sc.name} failed: {exc}')
    cmds = plan.node_commands(config)
    logs = out / 'logs'
    clock_log = logs / 'clock.log'
    print(f'[project] {mode}, {len(cmds)} processes ({per_process} agents each), '
          f'ROS_DOMAIN_ID={domain_id}, run directory {out}', flush=True)
    started = time.monotonic()
    discovered_at = None
    with bench_floor.children(logs) as group:
        for n, argv in cmds:
            group.start(n, argv, env)
        sampler = ProcSampler({n: p.pid for n, p in group.procs.items()})
        clock = group.procs['clock']
        while clock.poll() is None:
            # Status 0: a node that ended its part by itself (the monitor once its final
            # record is complete), as the spawner counts it.
            failed = {n: p.poll() for n, p in group.procs.items()
                      if n != 'clock' and p.poll() not in (None, 0)}
            if failed:
                n = next(iter(failed))
                raise RunFailed(f'project: {n} exited with status {failed[n]} before the '
                                f'clock finished:\n    {_tail(logs / f"{n}.log")}')
            if time.monotonic() - started > timeout_s:
                raise RunFailed(f'project: the clock did not finish in {timeout_s:g} s:\n    '
                                f'{_tail(clock_log)}')
            sampler.sample()
            now = time.monotonic()
            if discovered_at is None and MARK_DISCOVERED in _read(clock_log):
                discovered_at = now
            if sampler.window_start is None and discovered_at is not None and \
                    now - discovered_at >= SETTLE_S:
                sampler.start_window()
            time.sleep(bench_floor.SAMPLE_PERIOD_S)
        sampler.end_window()
        # Let the last samples reach the monitor before everyone is stopped.
        supervise.await_monitor(group.procs.get(supervise.MONITOR_NODE), lambda: False)
        failed = {n: p.poll() for n, p in group.procs.items() if p.poll() not in (None, 0)}
        if failed:
            raise RunFailed(f'project: exit status {failed}; clock log:\n    '
                            f'{_tail(clock_log)}')
    lines = _read(clock_log).splitlines()
    found = [line for line in lines if MARK_DISCOVERED in line]
    t_disc = log_time(found[0]) if found else None
    disc = re.search(r'after ([\d.]+) s', found[0]) if found else None
    t_end = next((log_time(line) for line in lines if MARK_HORIZON in line), None)
    if t_disc is None or t_end is None:
        raise RunFailed(f'project: no discovery or horizon line in the clock log:\n    '
                        f'{_tail(clock_log)}')
    ticks = round(horizon / sc.simulation.control_period)
    # The clock says how long t = 0 to the horizon took (t = 0 may come later than the
    # settle time after discovery: the clock also waits for its foreign-writer window).
    told = next((re.search(r': ([\d.]+) s wall from t = 0', line) for line in lines
                 if MARK_HORIZON in line), None)
    wall = float(told.group(1)) if told else t_end - HORIZON_LINGER_S - (t_disc + SETTLE_S)
    records = len(_read(out / 'trace.csv').splitlines()) - 1
    if records < 1 or not (out / 'summary.json').exists():
        summary = '' if (out / 'summary.json').exists() else ' and no summary.json'
        raise RunFailed(f'project: the clock ran {ticks} ticks in {wall:.2f} s, but the '
                        f'monitor wrote {max(records, 0)} records{summary}:\n'
                        f'    {_tail(logs / "monitor.log")}')
    followers = [n for n, _ in cmds if n.startswith('agent')]
    return {'processes': len(cmds), 'agents_per_process': per_process, 'ticks': ticks,
            'wall_s': wall, 'ticks_per_s': ticks / wall, 'real_time_factor': horizon / wall,
            'discovery_s': float(disc.group(1)) if disc else None,
            'follower_processes': len(followers),
            'follower_max_rss_mb': sampler.max_rss(followers),
            'follower_cpu_percent': sampler.window_cpu_percent(followers),
            'cpu_s': dict(sampler.cpu), 'window_cpu_s': _window_cpu(sampler), 'out': str(out)}


def _window_cpu(sampler: ProcSampler) -> Dict[str, float]:
    """CPU seconds of each process over the sampler's window (t = 0 to the clock's exit)."""
    if sampler.window_start is None or sampler.window_end is None:
        return {}
    (_, c0), (_, c1) = sampler.window_start, sampler.window_end
    return {n: c1[n] - c0.get(n, 0.0) for n in c1}


def _children_of(pid: int) -> Dict[str, int]:
    """``{name: pid}`` of the direct children of ``pid`` (by ``/proc/*/stat``)."""
    found = {}
    for child, parent in procstat.process_table().items():
        if parent != pid:
            continue
        cmd = procstat.cmdline(child)
        if cmd is None:
            continue
        words = [w for w in cmd if w]
        first = next((w.split(':=')[1] for w in words if w.startswith('first_agent:=')), None)
        name = Path(words[1]).name if len(words) > 1 else str(child)
        found[f'agents_{first}' if first else name] = child
    return found


def run_scale(prefix: Path, n_agents: int, per_process: int, horizon: float, out: Path,
              domain_id: int, seed: int = 1, timeout_s: float = 1800.0) -> dict:
    """
    Run ``clustered_manipulators`` of ``n_agents`` through the spawner; return its figures.

    ``wall_s`` (all in), ``discovered_s`` (spawn -> all discovered), ``real_time_factor``,
    ``follower_max_rss_mb``, ``follower_mean_rss_mb`` (of each follower process's largest),
    ``max_rss_mb`` (any process), ``min_available_mb``, ``exit_status``,
    ``reference_check`` (from ``summary.json``).
    """
    argv = [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(prefix),
            '--scenario', 'clustered_manipulators', '--agents', str(n_agents),
            '--agents-per-process', str(per_process), '--horizon', str(horizon),
            '--seed', str(seed), '--domain-id', str(domain_id), '--out', str(out / 'run')]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(REPO), os.environ.get('PYTHONPATH')) if p))
    print(f'[scale] {n_agents} agents, {per_process} per process: {" ".join(argv[2:])}',
          flush=True)
    rss: Dict[str, float] = {}
    low = procstat.mem_available_mb()
    with bench_floor.children(out) as group:
        started = time.time()
        proc = group.start('spawn', argv, env)
        while proc.poll() is None and time.time() - started < timeout_s:
            for name, pid in _children_of(proc.pid).items():
                value = procstat.rss_mb(pid)
                if value is not None:
                    rss[name] = max(value, rss.get(name, 0.0))
            free = procstat.mem_available_mb()
            if free is not None and (low is None or free < low):
                low = free
            time.sleep(1.0)
        status = proc.poll()
        wall = time.time() - started
    clock_log = _read(out / 'run' / 'logs' / 'clock.log')
    found = [line for line in clock_log.splitlines() if MARK_DISCOVERED in line]
    rtf = re.findall(r'real-time factor ([0-9.]+)', clock_log)
    summary = _summary(out / 'run')
    groups = [v for k, v in rss.items() if k.startswith('agents_')]
    return {'agents': n_agents, 'per_process': per_process, 'exit_status': status,
            'wall_s': wall, 'discovered_s': (log_time(found[0]) - started) if found else None,
            'real_time_factor': float(rtf[-1]) if rtf else None,
            'follower_processes': len(groups),
            'follower_max_rss_mb': max(groups) if groups else None,
            'follower_mean_rss_mb': sum(groups) / len(groups) if groups else None,
            'max_rss_mb': max(rss.values()) if rss else None,
            'max_rss_process': max(rss, key=rss.get) if rss else None,
            'min_available_mb': low, 'reference_check': summary.get('reference_check'),
            'out': str(out)}


def print_scale(rows: List[dict]) -> None:
    """Print the ``--scale`` figures."""
    print('\nagents  processes  wall s (all in)  spawn->discovered s  RTF    follower RSS MB '
          '(max / mean)  largest process MB  lowest free MB  equal (max difference)  exit')
    for r in rows:
        check = r.get('reference_check') or {}
        equal = (f"{check.get('equal')} ({_f(check.get('max_difference'), '.2g')})"
                 if check else 'n/a')
        print(f"{r['agents']:>6}  {r['follower_processes']:>4} x {r['per_process']:<3}  "
              f"{r['wall_s']:>15.1f}  {_f(r['discovered_s'], '.1f'):>19}  "
              f"{_f(r['real_time_factor'], '.3f'):>5}  "
              f"{_f(r['follower_max_rss_mb'], '.0f'):>9} / "
              f"{_f(r['follower_mean_rss_mb'], '.0f'):<9}"
              f"  {_f(r['max_rss_mb'], '.0f'):>9} ({r['max_rss_process']})  "
              f"{_f(r['min_available_mb'], '.0f'):>14}  {equal:>22}  {r['exit_status']}")


def mas_sync() -> List[str]:
    """Return the command line of ``mas-sync`` in this interpreter's environment."""
    exe = Path(sys.executable).parent / 'mas-sync'
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'mas_sync_ros.tool']


def _summary(run: Path) -> dict:
    try:
        return json.loads((run / 'summary.json').read_text())
    except (OSError, ValueError) as exc:
        raise RunFailed(f'{run / "summary.json"}: {exc}')


def run_realtime_check(prefix: Path, horizon: float, out: Path, domain_id: int,
                       seed: int = 1, per_process: int = 1, plant: str = 'internal') -> dict:
    """
    Realtime run at factor 1.0 (30 agents, ``per_process`` each) against the simulation.

    Returns
    -------
    dict
        The run's figures (as :func:`run_project`) plus ``max_error_difference`` (``mas-sync
        compare``'s largest relative error difference), ``common_records``, ``missing_records``,
        ``final_max_error_run``, ``final_max_error_sim`` and ``late_fraction`` (None when
        ``summary.json`` has no ``lateness``).

    """
    run_dir, sim_dir = out / 'distributed', out / 'simulated'
    result = run_project(prefix, 30, per_process, 'realtime', horizon, run_dir, domain_id,
                         seed=seed, real_time_factor=1.0, plant=plant)
    links = run_dir / 'links.json'
    if not links.exists():
        raise RunFailed(f'realtime: {links} was not written')
    # The lockstep simulation of the same links, with the gain cap of the run's delay bound.
    delay = _summary(run_dir).get('max_delay_ticks', 0)
    sim = subprocess.run(mas_sync() + ['simulate', bench_floor.SCENARIO, '--seed', str(seed),
                                       '--set', f'horizon={horizon}', '--set', 'mode=sampled',
                                       '--set', f'max_delay_ticks={delay}',
                                       '--schedule', str(links), '--out', str(sim_dir),
                                       '--quiet'], capture_output=True, text=True)
    if sim.returncode != 0:
        raise RunFailed(f'mas-sync simulate failed ({sim.returncode}):\n{sim.stdout}'
                        f'{sim.stderr}')
    cmp = subprocess.run(mas_sync() + ['compare', str(run_dir), str(sim_dir), '--json'],
                         capture_output=True, text=True)
    # compare exits 1 when the runs differ beyond its tolerance (expected for realtime) and 3
    # when the realtime run misses records (it is then degraded, which the figures show).
    if cmp.returncode not in (0, 1, 3):
        raise RunFailed(f'mas-sync compare failed ({cmp.returncode}):\n{cmp.stdout}'
                        f'{cmp.stderr}')
    print('[realtime] mas-sync compare: ' + ' / '.join(cmp.stdout.strip().splitlines()[:2]),
          flush=True)
    compared = json.loads(cmp.stdout.strip().splitlines()[-1])
    run_summary, sim_summary = _summary(run_dir), _summary(sim_dir)
    lateness = run_summary.get('lateness')
    late = lateness.get('fraction') if isinstance(lateness, dict) else None
    result.update(max_error_difference=float(compared['overall']),
                  common_records=compared['common_records'],
                  missing_records=compared['missing'],
                  final_max_error_run=run_summary.get('final_max_error'),
                  final_max_error_sim=sim_summary.get('final_max_error'),
                  lateness=lateness, late_fraction=late, sim_dir=str(sim_dir))
    return result


def _f(value, spec: str) -> str:
    return 'n/a' if value is None else format(value, spec)


def _cell(row: dict, key: str, field: str, spec: str) -> str:
    """One figure of a table row: 'FAILED' when that run failed, 'n/a' when not run."""
    if row.get(key) is None:
        return 'FAILED' if row.get(f'{key}_failed') else 'n/a'
    return _f(row[key].get(field), spec)


def print_table(rows: List[dict]) -> None:
    """Print the per-layout figures."""
    print()
    print('agents/proc  processes  floor ticks/s  project ticks/s  project RTF  '
          'project/floor')
    for r in rows:
        fl, pr = r.get('floor'), r.get('project')
        ratio = pr['ticks_per_s'] / fl['ticks_per_s'] if fl and pr else None
        procs = (pr or fl or {}).get('processes')
        print(f"{r['layout']:>11}  {_f(procs, 'd'):>9}  "
              f"{_cell(r, 'floor', 'ticks_per_s', '.1f'):>13}  "
              f"{_cell(r, 'project', 'ticks_per_s', '.1f'):>15}  "
              f"{_cell(r, 'project', 'real_time_factor', '.3f'):>11}  "
              f"{_f(ratio, '.3f'):>13}")
    print()
    print('agents/proc  follower max VmRSS MB (floor / project)  '
          'mean CPU per follower process, % of a core (floor / project)')
    for r in rows:
        print(f"{r['layout']:>11}  {_cell(r, 'floor', 'follower_max_rss_mb', '.0f'):>18} / "
              f"{_cell(r, 'project', 'follower_max_rss_mb', '.0f'):<18}  "
              f"{_cell(r, 'floor', 'follower_cpu_percent', '.1f'):>29} / "
              f"{_cell(r, 'project', 'follower_cpu_percent', '.1f')}")


def parse_layouts(text: str) -> List[int]:
    """Return the layouts of ``--layouts 1,10,30``."""
    try:
        values = [int(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a comma-separated list of integers: {text!r}')
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError('layouts must be positive integers')
    return values


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark; return the exit status."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--agents', type=int, default=30)
    p.add_argument('--layouts', type=parse_layouts, default=[1, 10, 30],
                   help='agents per process, comma-separated (default 1,10,30)')
    p.add_argument('--plant', choices=('internal', 'nodes'), default='internal',
                   help="the project's plants: in the followers (default) or plant nodes "
                   "behind ros2_control's topics (spawn --plant nodes), one per follower "
                   'process')
    p.add_argument('--agents-per-process', type=int, default=None,
                   help='one layout only (same as --layouts K)')
    p.add_argument('--horizon', type=float, default=5.0,
                   help='sim seconds of each lockstep project run')
    p.add_argument('--ticks', type=int, default=1500, help='ticks measured by the floor')
    p.add_argument('--warmup', type=int, default=50, help='floor ticks before measuring')
    p.add_argument('--no-floor', action='store_true', help='run the project only')
    p.add_argument('--floor-leader-lead', type=int, choices=(0, 1), default=0,
                   help="floor's leader publishes this many ticks ahead (0: pins wait for "
                   "the leader's tick k; the project's lockstep leader uses 1)")
    p.add_argument('--realtime', action=argparse.BooleanOptionalAction, default=True,
                   help='also run realtime at factor 1.0 (30 agents, --realtime-layouts) and '
                   'compare it with the sampled simulation of the same links')
    p.add_argument('--realtime-layouts', default='1,10',
                   help='agents per process of the realtime runs (comma-separated)')
    p.add_argument('--realtime-horizon', type=float, default=10.0,
                   help='sim seconds of the realtime run')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--scale', type=parse_layouts, default=None, metavar='N[,N...]',
                   help='instead: clustered_manipulators runs of N agents (see above)')
    p.add_argument('--scale-per-process', type=int, default=100,
                   help='with --scale: agents per follower_group process')
    p.add_argument('--prefix', default=str(REPO / 'install'),
                   help='colcon install prefix (rebuilt from this repository when stale)')
    p.add_argument('--out', default=None,
                   help='directory for every run (default: a new temporary directory)')
    args = p.parse_args(argv)
    layouts = [args.agents_per_process] if args.agents_per_process else args.layouts
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, bench_floor.raise_on_signal)
    prefix = Path(args.prefix)
    try:
        if build.ensure_built(REPO, prefix):
            print('colcon build: done', file=sys.stderr)
    except RuntimeError as exc:
        print(f'bench_distributed: error: {exc}', file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='mas_bench_'))
    out.mkdir(parents=True, exist_ok=True)
    tx0 = bench_floor.eth0_tx_packets()
    load0 = procstat.load_average()
    print(f'load average before: {load0}; results in {out}', flush=True)
    rows: List[Dict] = []
    errors: List[str] = []
    offset = 0
    if args.scale:
        for i, n in enumerate(args.scale):
            rows.append(run_scale(prefix, n, args.scale_per_process, args.horizon,
                                  out / f'scale_{n}_{i}', bench_floor.default_domain_id(i + 1),
                                  args.seed))
            print_scale(rows[-1:])
        print_scale(rows)
        tx1 = bench_floor.eth0_tx_packets()
        print(f'\nload average before: {load0}; after: {procstat.load_average()}')
        if tx0 is not None and tx1 is not None:
            print(f'eth0 tx packets: {tx0} -> {tx1} ({tx1 - tx0:+d})')
        (out / 'scale.json').write_text(json.dumps(rows, indent=1, default=str))
        return 0 if all(r['exit_status'] == 0 for r in rows) else 1

    def domain() -> int:
        # A fresh domain for every run: a stopped run's participants may linger ~20 s.
        nonlocal offset
        offset += 1
        return bench_floor.default_domain_id(offset)

    for i, k in enumerate(layouts):
        row = {'layout': k}
        rows.append(row)
        # A layout given twice (another sample of it) runs in directories of its own.
        tag = f'{k:02d}' if k not in layouts[:i] else f'{k:02d}_{i}'
        if not args.no_floor:
            try:
                row['floor'] = bench_floor.run_floor(
                    k, args.ticks, args.warmup, domain(), out / f'floor_{tag}',
                    leader_lead=args.floor_leader_lead, n_agents=args.agents)
            except RunFailed as exc:
                row['floor_failed'] = True
                errors.append(str(exc))
                print(f'bench_distributed: error: {exc}', file=sys.stderr, flush=True)
        try:
            pr = run_project(prefix, args.agents, k, 'lockstep', args.horizon,
                             out / f'project_{tag}', domain(), seed=args.seed,
                             plant=args.plant)
            row['project'] = pr
            print(f"[project] {pr['ticks']} ticks in {pr['wall_s']:.2f} s: "
                  f"{pr['ticks_per_s']:.1f} ticks/s, real-time factor "
                  f"{pr['real_time_factor']:.3f} (discovery {_f(pr['discovery_s'], '.1f')} s)",
                  flush=True)
        except RunFailed as exc:
            row['project_failed'] = True
            errors.append(str(exc))
            print(f'bench_distributed: error: {exc}', file=sys.stderr, flush=True)
    realtime_runs = []
    if args.realtime:
        for k in [int(v) for v in args.realtime_layouts.split(',') if v.strip()]:
            try:
                realtime_runs.append(run_realtime_check(
                    prefix, args.realtime_horizon, out / f'realtime_{k:02d}', domain(),
                    args.seed, k, args.plant))
            except RunFailed as exc:
                errors.append(str(exc))
                print(f'bench_distributed: error: {exc}', file=sys.stderr, flush=True)
    print_table(rows)
    for realtime in realtime_runs:
        late = realtime['late_fraction']
        print(f"\nrealtime, factor 1.0, 30 agents in {realtime['processes']} processes, "
              f'{args.realtime_horizon:g} s: the clock ran at factor '
              f"{realtime['real_time_factor']:.3f}")
        print(f"  {describe(realtime['max_error_difference'])} vs the sampled simulation of "
              f"the same links ({realtime['common_records']} common records, "
              f"{realtime['missing_records']} agent-records missing)")
        print(f"  final largest error: run {_f(realtime['final_max_error_run'], '.4g')}, "
              f"simulation {_f(realtime['final_max_error_sim'], '.4g')}")
        print(f"  agent-ticks late or missing: {_f(late, '.4f')}")
    print(f'\nload average before: {load0}; after: {procstat.load_average()} '
          f'({os.cpu_count()} cores; absolute rates move with load, the ratio less)')
    tx1 = bench_floor.eth0_tx_packets()
    if tx0 is not None and tx1 is not None:
        print(f'eth0 tx packets: {tx0} -> {tx1} ({tx1 - tx0:+d})')
    (out / 'bench.json').write_text(json.dumps({'layouts': rows, 'realtime': realtime_runs,
                                                'errors': errors}, indent=1, default=str))
    print(f'figures in {out / "bench.json"}')
    if errors:
        print(f'bench_distributed: {len(errors)} run(s) failed (see above)', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    try:
        sys.exit(main())
    except KeyboardInterrupt as exc:
        print(f'bench_distributed: interrupted ({exc}); every child was stopped',
              file=sys.stderr)
        sys.exit(130)
