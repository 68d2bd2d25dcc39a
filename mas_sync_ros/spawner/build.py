"""
The installed package the spawner starts: colcon build, byte code, executables, environment.

Each node is started as ``ros2 run mas_sync_ros <node>`` starts it: the installed executable
``<prefix>/lib/mas_sync_ros/<node>`` in the environment that sourcing the install prefix
gives (:func:`package_environment`), without bash.
"""

from __future__ import annotations

import compileall
import os
from pathlib import Path
import subprocess
import sys
from typing import Dict, Iterator

from ..core.codes import NODE_ENVIRONMENT

PACKAGE = 'mas_sync_ros'
#: Sources whose change makes :func:`ensure_built` rebuild (relative to the repository).
BUILD_INPUTS = (PACKAGE, 'config', 'setup.py', 'setup.cfg', 'package.xml')


def package_environment(prefix: Path, base: Dict[str, str]) -> Dict[str, str]:
    """Return what sourcing ``prefix/setup.bash`` gives an ament_python package, without bash."""
    env = dict(base)
    prefix = prefix.resolve()
    site = site_packages(prefix)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(site), env.get('PYTHONPATH')) if p)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix / PACKAGE), env.get('AMENT_PREFIX_PATH')) if p)
    return env


def node_environment(env: Dict[str, str]) -> Dict[str, str]:
    """Return ``env`` with :data:`NODE_ENVIRONMENT` where the caller has not set it."""
    return {**NODE_ENVIRONMENT, **env}


def site_packages(prefix: Path) -> Path:
    """Return the install's ``site-packages`` directory of this Python (the package's home)."""
    return (prefix.resolve() / PACKAGE / 'lib'
            / f'python{sys.version_info[0]}.{sys.version_info[1]}' / 'site-packages')


def byte_compile(prefix: Path) -> bool:
    """
    Write the byte code of the installed package, where it is missing or stale.

    ``colcon build`` (``setup.py install``) writes none when ``PYTHONDONTWRITEBYTECODE`` is
    set, as it is in this project's containers, and the nodes inherit it: then every node
    process compiled the package's ~30 modules from source at start-up (~0.1-0.15 s of CPU
    each, measured here), 100 processes at once on 2 cores.  Up-to-date files are left alone
    (compileall compares the source's mtime), so this costs ~50 ms when nothing changed.
    Returns False when the install is not writable (the nodes then compile, as before).
    """
    try:
        return bool(compileall.compile_dir(str(site_packages(prefix) / PACKAGE), quiet=2))
    except OSError:
        return False


def executable(prefix: Path, node: str) -> Path:
    """Return the installed node executable that ``ros2 run`` would start."""
    return prefix.resolve() / PACKAGE / 'lib' / PACKAGE / node


def _build_inputs(repo: Path) -> Iterator[Path]:
    """Source files of the package (byte-code caches left out: importing rewrites them)."""
    for name in BUILD_INPUTS:
        path = repo / name
        for f in [path] if path.is_file() else path.rglob('*'):
            if f.is_file() and '__pycache__' not in f.parts:
                yield f


def built_for_this_python(prefix: Path) -> bool:
    """
    Whether the install's node executables start this process's environment's Python.

    colcon writes the building interpreter into their shebang (``#!<venv>/bin/python``) and
    installs into ``lib/pythonX.Y/``; an install made from another venv (``VENV=``, another
    Python) would start that one, or nothing if it is gone.
    """
    try:
        with open(executable(prefix, 'clock'), 'rb') as f:
            first = f.readline()
    except OSError:
        return False
    if not first.startswith(b'#!'):
        return False
    interpreter = Path(first[2:].decode(errors='replace').split()[0])
    return interpreter.parent.parent.resolve() == Path(sys.prefix).resolve()


def ensure_built(repo: Path, prefix: Path) -> bool:
    """
    Build the package with colcon into ``prefix`` when any source is newer than the install.

    Also when the install was made by another environment's Python
    (:func:`built_for_this_python`).  Returns whether it built.  Raises RuntimeError with
    colcon's output if the build fails.
    """
    repo, prefix = Path(repo).resolve(), Path(prefix).resolve()
    stamp = prefix / PACKAGE / 'share' / PACKAGE / 'package.xml'
    if stamp.exists() and built_for_this_python(prefix):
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
