"""
Start a distributed run: clock, leader, fault injector, monitor and N followers.

Each node is its own process, started as ``ros2 run mas_sync_ros <node>`` starts it: the
installed executable ``<prefix>/lib/mas_sync_ros/<node>`` with ``--ros-args``, in the
environment that sourcing the install prefix gives, plus the loopback-only DDS environment
of :mod:`mas_sync_ros.dds`.  Every child gets its own process group and is stopped by PID
(SIGINT, then SIGTERM, then SIGKILL) when the run ends, fails or is interrupted.

    python -m mas_sync_ros.spawn --prefix install --agents 30 --out runs/demo
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence

from .core.errors import ScenarioError
from .core.scenario import load_scenario
from .dds import loopback_environment

PACKAGE = 'mas_sync_ros'
#: Grace periods when stopping children, [s].
SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 3.0
SIGKILL_WAIT_S = 5.0
#: ``simulation.max_delay_ticks`` of a realtime run unless given: a sample one control period
#: late is still used (the gain cap is computed for that delay), an older one is absent.
REALTIME_MAX_DELAY_TICKS = 1


def package_environment(prefix: Path, base: Dict[str, str]) -> Dict[str, str]:
    """Return what sourcing ``prefix/setup.bash`` gives an ament_python package, without bash."""
    env = dict(base)
    prefix = prefix.resolve()
    site = prefix / PACKAGE / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}' \
        / 'site-packages'
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(site), env.get('PYTHONPATH')) if p)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix / PACKAGE), env.get('AMENT_PREFIX_PATH')) if p)
    return env


def executable(prefix: Path, node: str) -> Path:
    """Return the installed node executable that ``ros2 run`` would start."""
    return prefix.resolve() / PACKAGE / 'lib' / PACKAGE / node


#: Sources whose change makes :func:`ensure_built` rebuild (relative to the repository).
BUILD_INPUTS = (PACKAGE, 'setup.py', 'setup.cfg', 'package.xml')


def _build_inputs(repo: Path):
    """Source files of the package (byte-code caches left out: importing rewrites them)."""
    for name in BUILD_INPUTS:
        path = repo / name
        for f in [path] if path.is_file() else path.rglob('*'):
            if f.is_file() and '__pycache__' not in f.parts:
                yield f


def ensure_built(repo: Path, prefix: Path) -> bool:
    """
    Build the package with colcon into ``prefix`` when any source is newer than the install.

    Returns whether it built.  Raises RuntimeError with colcon's output if the build fails.
    """
    repo, prefix = Path(repo).resolve(), Path(prefix).resolve()
    stamp = prefix / PACKAGE / 'share' / PACKAGE / 'package.xml'
    if stamp.exists():
        newest = stamp.stat().st_mtime
        stale = any(f.stat().st_mtime > newest for f in _build_inputs(repo))
        if not stale:
            return False
    colcon = Path(sys.executable).parent / 'colcon'
    log_dir = repo / 'log'
    log_dir.mkdir(exist_ok=True)
    proc = subprocess.run([str(colcon if colcon.exists() else 'colcon'), 'build',
                           '--base-paths', str(repo), '--install-base', str(prefix),
                           '--build-base', str(prefix.parent / 'build')],
                          cwd=repo, capture_output=True, text=True)
    (log_dir / 'colcon_build.txt').write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        raise RuntimeError(f'colcon build failed:\n{proc.stdout}{proc.stderr}')
    stamp.touch()
    return True


class ProcessGroup:
    """Children started in their own sessions, stopped by PID."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: Dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: Sequence[str], env: Dict[str, str]) -> subprocess.Popen:
        """Start one child with stdout and stderr to ``log_dir/name.log``."""
        log = open(self.log_dir / f'{name}.log', 'w')
        proc = subprocess.Popen(list(argv), env=env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        self.procs[name] = proc
        return proc

    def stop(self, name: str) -> Optional[int]:
        """Stop one child (SIGINT, SIGTERM, SIGKILL to its process group); its exit code."""
        proc = self.procs.get(name)
        if proc is None:
            return None
        for sig, grace in ((signal.SIGINT, SIGINT_GRACE_S), (signal.SIGTERM, SIGTERM_GRACE_S),
                           (signal.SIGKILL, SIGKILL_WAIT_S)):
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                continue
        return proc.poll()

    def stop_all(self) -> None:
        """
        Stop every child: SIGINT to all, wait; SIGTERM to those left, wait; then SIGKILL.

        Each step signals all remaining children at once, so hung children cost one grace
        period together, not one each.
        """
        for sig, grace in ((signal.SIGINT, SIGINT_GRACE_S), (signal.SIGTERM, SIGTERM_GRACE_S),
                           (signal.SIGKILL, SIGKILL_WAIT_S)):
            left = [p for p in self.procs.values() if p.poll() is None]
            if not left:
                return
            for proc in left:
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            for proc in left:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def node_commands(prefix: Path, scenario: str, n_agents: int, seed: int, mode: str,
                  out: Path, extra: Sequence[str] = (), per_process: int = 1) -> List[tuple]:
    """``(name, argv)`` of every node of a run, in start order."""
    common = ['-p', f'scenario:={scenario}', '-p', f'seed:={seed}', *extra]
    if mode == 'realtime':
        common += ['-p', 'max_lag_ticks:=1']
        if 'max_delay_ticks' not in parameter_overrides(extra):
            common += ['-p', f'max_delay_ticks:={REALTIME_MAX_DELAY_TICKS}']
    cmds = [
        ('clock', [str(executable(prefix, 'clock')), '--ros-args', '-p', f'mode:={mode}',
                   *common]),
        ('monitor', [str(executable(prefix, 'monitor')), '--ros-args', '-p',
                     f'run_dir:={out}', '-p', f'mode_label:=distributed-{mode}', *common]),
        ('fault_injector', [str(executable(prefix, 'fault_injector')), '--ros-args', '-p',
                            f'run_dir:={out}', *common]),
        # In lockstep the leader publishes one tick ahead (a hop less per tick).
        ('leader', [str(executable(prefix, 'leader')), '--ros-args', '-p',
                    f'lead_ticks:={1 if mode == "lockstep" else 0}', *common]),
    ]
    if per_process > 1:
        for first in range(1, n_agents + 1, per_process):
            last = min(first + per_process - 1, n_agents)
            cmds.append((f'agents_{first:03d}_{last:03d}', [
                str(executable(prefix, 'follower_group')), '--ros-args', '-p',
                f'first_agent:={first}', '-p', f'last_agent:={last}', '-p',
                f'run_dir:={out / "agents"}', *common]))
        return cmds
    for i in range(1, n_agents + 1):
        cmds.append((f'agent_{i:02d}', [str(executable(prefix, 'follower')), '--ros-args',
                                        '-r', f'__ns:=/agent_{i:02d}', '-p', f'agent_id:={i}',
                                        '-p', f'run_dir:={out / "agents"}', *common]))
    return cmds


#: Node parameters that override scenario keys the gain design depends on.
DESIGN_PARAMETERS = ('agents', 'control_period', 'max_delay_ticks')


def parameter_overrides(extra: Sequence[str]) -> Dict[str, str]:
    """Return the ``-p name:=value`` pairs of an argument list as a dict."""
    pairs = {}
    for flag, arg in zip(extra, list(extra)[1:]):
        if flag == '-p' and ':=' in arg:
            name, value = arg.split(':=', 1)
            pairs[name] = value
    return pairs


def warm_design_cache(scenario: str, mode: str, extra: Sequence[str] = ()) -> None:
    """
    Fill the gain design cache for the scenario exactly as the nodes will load it.

    Every follower then reads its design from the cache and none imports scipy.  Raises
    ScenarioError or ValueError for a scenario whose design fails.
    """
    from .core.design import CACHE_ENV, cache_dir, warm_cache
    os.environ.setdefault(CACHE_ENV, str(cache_dir()))
    given = parameter_overrides(extra)
    if mode == 'realtime':
        given.setdefault('max_delay_ticks', str(REALTIME_MAX_DELAY_TICKS))
    sets = [f'{k}={given[k]}' for k in DESIGN_PARAMETERS
            if k in given and given[k] not in ('0', '0.0', '-1')]
    warm_cache(load_scenario(scenario, sets + ['mode=sampled']))


def run(prefix: Path, scenario: str, n_agents: int, seed: int, mode: str, out: Path,
        duration: Optional[float], domain_id: int, extra: Sequence[str] = (),
        per_process: int = 1) -> int:
    """Start every node, wait for the clock to reach the horizon (or ``duration``), stop all."""
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    warm_design_cache(scenario, mode, extra)
    env = package_environment(prefix, loopback_environment(domain_id, out / 'dds'))
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    try:
        with ProcessGroup(out / 'logs') as group:
            for name, argv in node_commands(prefix, scenario, n_agents, seed, mode, out, extra,
                                            per_process):
                group.start(name, argv, env)
            print(f'[spawn] {len(group.procs)} processes on ROS_DOMAIN_ID={domain_id}, logs in '
                  f'{out / "logs"}', flush=True)
            clock = group.procs['clock']
            failed = None
            while not interrupted:
                if clock.poll() == 0:
                    break
                # Any node (the clock included) that exits with an error ends the run.
                failed = next((n for n, p in group.procs.items()
                               if p.poll() not in (None, 0)), None)
                if failed:
                    log = (out / 'logs' / f'{failed}.log').read_text().strip().splitlines()
                    print(f'[spawn] {failed} exited with status {group.procs[failed].poll()}:'
                          f'\n  ' + '\n  '.join(log[-5:]), file=sys.stderr, flush=True)
                    break
                if duration is not None and time.monotonic() - started > duration:
                    print('[spawn] duration reached', flush=True)
                    break
                time.sleep(0.2)
            code = clock.poll()
            # Let the last samples reach the monitor before stopping everyone.
            time.sleep(1.0)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    print(f'[spawn] stopped after {time.monotonic() - started:.1f} s; run directory {out}',
          flush=True)
    if interrupted:
        return 130
    if failed:
        return 1
    return 0 if code in (0, None) else 1


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line of the spawner."""
    p = argparse.ArgumentParser(description='Start a distributed mas_sync_ros run.')
    p.add_argument('--prefix', default='install', help='colcon install prefix')
    p.add_argument('--build-from', default=None, metavar='REPO',
                   help='(re)build the package from this source tree into --prefix first, '
                   'when any source is newer than the install')
    p.add_argument('--scenario', default='paper_manipulators_30')
    p.add_argument('--agents', type=int, default=None,
                   help="number of followers (default: the scenario's)")
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--duration', type=float, default=None,
                   help='stop after this many wall seconds (default: at the horizon)')
    p.add_argument('--horizon', type=float, default=None, help='sim seconds to run')
    p.add_argument('--real-time-factor', type=float, default=None,
                   help='realtime mode: sim seconds per wall second (default 1; about 0.2 '
                   'suits 30 processes on 2 cores)')
    p.add_argument('--max-delay-ticks', type=int, default=None,
                   help='oldest usable sample in control periods (the gain cap is computed '
                   "for this delay; default: the scenario's in lockstep, "
                   f'{REALTIME_MAX_DELAY_TICKS} in realtime)')
    p.add_argument('--out', default='runs/distributed')
    p.add_argument('--domain-id', type=int, default=None)
    p.add_argument('--agents-per-process', type=int, default=1,
                   help='host this many followers per process (one node each)')
    args = p.parse_args(argv)
    if args.build_from is not None:
        try:
            if ensure_built(Path(args.build_from), Path(args.prefix)):
                print('[spawn] colcon build', flush=True)
        except RuntimeError as exc:
            print(f'spawn: error: {exc}', file=sys.stderr)
            return 1
    try:
        sc = load_scenario(args.scenario)
        fixed = 'generate' not in sc.raw
        if args.agents is not None and fixed and args.agents != sc.n_agents:
            raise ScenarioError(f'--agents: scenario {sc.name} has a fixed graph of '
                                f'{sc.n_agents} agents; give that number or none')
        if args.agents is not None and not fixed:
            sc = load_scenario(args.scenario, [f'agents={args.agents}'])
    except ScenarioError as exc:
        print(f'spawn: error: {exc}', file=sys.stderr)
        return 2
    extra = []
    if args.real_time_factor is not None:
        if args.mode != 'realtime':
            print('spawn: error: --real-time-factor needs --mode realtime', file=sys.stderr)
            return 2
        extra += ['-p', f'real_time_factor:={args.real_time_factor}']
    if args.horizon is not None:
        extra += ['-p', f'horizon:={args.horizon}']
    if args.max_delay_ticks is not None:
        extra += ['-p', f'max_delay_ticks:={args.max_delay_ticks}']
    if not fixed:
        extra += ['-p', f'agents:={sc.n_agents}']
    # Fill the gain design cache once, here, so that no follower computes the design or
    # imports scipy (the children inherit the cache directory); a failing design is a
    # scenario error.
    try:
        warm_design_cache(args.scenario, args.mode, extra)
    except ScenarioError as exc:
        print(f'spawn: error: {exc}', file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f'spawn: error: scenario {sc.name}: {exc}', file=sys.stderr)
        return 2
    domain = args.domain_id if args.domain_id is not None else (os.getpid() % 90) + 5
    return run(Path(args.prefix), args.scenario, sc.n_agents, args.seed, args.mode,
               Path(args.out), args.duration, domain, extra, args.agents_per_process)


if __name__ == '__main__':
    sys.exit(main())
