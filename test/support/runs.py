"""
What the system tests share to start a run and to judge it.

A domain id of each test's own, the spawner's command line of a 3-agent lockstep
counterexample_3 run, waiting until a run is under way, such a run with an intruder beside
it, and the check that a lockstep run equals the centralized sampled simulation.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import List, Sequence

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, supervise
import numpy as np

#: Lockstep distributed run vs the centralized sampled simulation, on every error norm.
LOCKSTEP_TOLERANCE = 1e-6


def domain(offset: int) -> int:
    """Return a ROS domain id in 5..94 of this test process; ``offset`` separates the tests."""
    return (os.getpid() + offset) % 90 + 5


def wait_under_way(run_dir: Path, records: int = 20, timeout_s: float = 90.0) -> None:
    """Wait until the monitor of a run has written ``records`` records (the clock is ticking)."""
    trace = run_dir / 'trace.csv'
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if trace.exists() and len(trace.read_text().splitlines()) > 4 * records:
            return
        time.sleep(0.1)
    raise AssertionError(f'{run_dir} did not get under way')


def spawn_argv(install: Path, out: Path, domain: int, horizon: float) -> List[str]:
    """Command line of a 3-agent lockstep counterexample_3 run in its own spawner process."""
    return [sys.executable, '-m', 'mas_sync_ros.spawner', '--prefix', str(install),
            '--scenario', 'counterexample_3', '--seed', '1', '--horizon', str(horizon),
            '--domain-id', str(domain), '--out', str(out)]


def simulated(name: str, seed: int, sets: Sequence[str]):
    """Return the sampled simulation of scenario ``name`` with overrides ``sets``."""
    return simulate(load_scenario(name, list(sets) + ['mode=sampled']), seed=seed)


def assert_matches_simulator(run_dir: Path, res) -> None:
    """Assert that a run's trace equals the simulation ``res`` to :data:`LOCKSTEP_TOLERANCE`."""
    tr = read_trace(run_dir / 'trace.csv')
    np.testing.assert_allclose(tr['t'], res.t)
    assert not np.isnan(tr['error_norm']).any(), 'an agent did not report'
    np.testing.assert_allclose(tr['error_norm'][:, 1:], res.error_norm, rtol=0,
                               atol=LOCKSTEP_TOLERANCE)
    np.testing.assert_array_equal(tr['reachable'][:, 1:].astype(bool), res.believed)


def run_with_intruder(prefix: Path, tmp_path: Path, out: Path, domain: int, horizon: float,
                      name: str, code: str, timeout_s: float) -> int:
    """
    Run the 3-agent lockstep run; once it is under way, start ``python -c code`` beside it.

    The intruder, ``name`` in the logs of ``tmp_path / 'logs'``, runs on the run's domain with
    the package's environment until the run ends.  Returns the spawner's exit status.
    """
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', spawn_argv(prefix, out, domain, horizon), dict(os.environ))
        wait_under_way(out)
        env = build.package_environment(prefix, loopback_environment(domain, tmp_path / 'dds'))
        group.start(name, [sys.executable, '-c', code], env)
        return run.wait(timeout=timeout_s)


def wait_for_line(log: Path, text: str, timeout_s: float) -> None:
    """Wait until the log file ``log`` has a line with ``text`` (AssertionError after the time)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f'no {text!r} in {log} after {timeout_s:g} s')


def fresh_shell_environment() -> dict:
    """Return the environment of a new user's shell: no ROS or venv settings of this session."""
    venv = str(Path(sys.executable).parents[1])
    drop = ('ROS_', 'RMW_', 'FASTRTPS_', 'AMENT_', 'COLCON_', 'MAS_SYNC_')
    env = {k: v for k, v in os.environ.items() if not k.startswith(drop) and k not in (
        'PYTHONPATH', 'VIRTUAL_ENV', 'LD_LIBRARY_PATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE',
        'OPENBLAS_NUM_THREADS')}
    env['PATH'] = os.pathsep.join(p for p in env.get('PATH', '').split(os.pathsep)
                                  if not p.startswith(venv))
    return env


def clone_of_this_tree(dest: Path) -> None:
    """Copy the repository's files as they are (tracked and new, not ignored) to ``dest``."""
    repo = Path(__file__).resolve().parents[2]
    names = subprocess.run(['git', 'ls-files', '-co', '--exclude-standard'], cwd=repo,
                           capture_output=True, text=True, check=True).stdout.splitlines()
    for name in names:
        src = repo / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    # This session's venv is the clone's (setup_env.sh finds it up to date: same files).
    (dest / '.venv').symlink_to(Path(sys.executable).parents[1])
