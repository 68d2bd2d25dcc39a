"""
Run directories: one run each, never overwritten by another.

Every writer of a run directory (the spawner, the monitor, the fault injector, the followers'
statistics, ``mas-sync simulate --out``) checks, before it writes anything, that the files it
is going to write are not there yet, and refuses with one line
(:class:`~mas_sync_ros.core.errors.RunDirectoryError`, exit 2) when they are: a second run
into the same place never cuts, rewrites or mixes with the first.  A run given no directory
gets a new one (:func:`new_run_dir`, ``runs/<name>-<time>``), and ``runs/latest`` points
at the newest (:func:`point_latest`).
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path
import re
import shutil
import sys
from typing import Iterable, List, Optional, Union

from .errors import RunDirectoryError
from .tracefile import LINKS_FILE, PARQUET_TRACE_FILE, SUMMARY_FILE, TRACE_FILE

#: The monitor's files in a run directory (the bag is a folder).
MONITOR_FILES = (TRACE_FILE, PARQUET_TRACE_FILE, SUMMARY_FILE, 'bag')
#: The fault injector's file.
INJECTOR_FILES = (LINKS_FILE,)
#: The followers' statistics: ``agents/agent_<id>.json``.
AGENTS_DIR = 'agents'
#: The spawner's own files and folders (``spawn.json``, the nodes' logs, the scenario with its
#: ``--set`` overrides; its DDS profiles in ``dds/`` are no record of a run).
SPAWNER_FILES = ('spawn.json', 'logs', 'scenario.yaml')
#: Everything a run leaves: a directory holding any of these holds a run.
RUN_FILES = MONITOR_FILES + INJECTOR_FILES + (AGENTS_DIR,) + SPAWNER_FILES
#: The link to the newest run made with a default directory, in that directory's parent.
LATEST_LINK = 'latest'
#: How a default run directory is named: ``<name>-<local time>`` (``-2``, ``-3``, ... when
#: that one exists: two runs started in the same second).
STAMP_FORMAT = '%Y%m%d-%H%M%S'
#: Tries for a free default name within one second, at most.
MAX_SAME_SECOND_RUNS = 1000


#: The leader's counts of its external plant (``plant:=external``).
LEADER_FILE = f'{AGENTS_DIR}/leader.json'


def agent_file(agent_id: int) -> str:
    """Return the path of agent ``agent_id``'s statistics inside a run directory."""
    return f'{AGENTS_DIR}/agent_{agent_id:02d}.json'


def existing(run_dir: Union[str, Path], names: Iterable[str]) -> List[str]:
    """Return those of ``names`` (paths relative to ``run_dir``) that exist there."""
    root = Path(run_dir)
    return [n for n in names if os.path.lexists(root / n)]


#: How a node is given another run directory (the refusal says it).
NODE_HOW = 'give every node of the run the same new -p run_dir:=DIR'
#: How a follower is restarted into the run it belongs to (its refusal says it too).
RESTART_HOW = (NODE_HOW + ' (a follower restarted into its own run under way: add -p '
               'restarted:=true)')


def refuse_existing(run_dir: Union[str, Path], names: Iterable[str], how: str = NODE_HOW,
                    what: str = 'run_dir') -> None:
    """
    Raise RunDirectoryError when any of ``names`` exists in ``run_dir``.

    Parameters
    ----------
    run_dir : str or Path
        The run directory a writer is about to write into.
    names : iterable of str
        The files and folders it writes (relative paths).
    how : str
        How the user gives another directory (``--out DIR`` on a command line).
    what : str
        The setting that named ``run_dir``: the message starts with it.

    """
    found = existing(run_dir, names)
    if found:
        shown = ', '.join(found[:4]) + (', ...' if len(found) > 4 else '')
        raise RunDirectoryError(f'{what}: {run_dir} holds a run already ({shown}); nothing '
                                f'was written: {how}')


def forget_unstarted(run_dir: Union[str, Path], names: Iterable[str]) -> None:
    """
    Remove ``names`` from ``run_dir``: what a node made for a run that never started.

    A run refused before its start (another configuration, a node that could not start)
    leaves no file that would make the same ``run_dir`` refuse the next try; the directory
    itself goes too when that leaves it empty.
    """
    root = Path(run_dir)
    for name in names:
        path = root / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    try:
        root.rmdir()  # only if empty
    except OSError:
        pass


def new_run_dir(parent: Union[str, Path], name: str,
                now: Optional[datetime.datetime] = None) -> Path:
    """
    Make and return a new, empty run directory ``parent/<name>-<time>``.

    Parameters
    ----------
    parent : str or Path
        Where run directories go (``runs``), made if needed.
    name : str
        The run's name (its scenario's).
    now : datetime.datetime, optional
        The time in the name (default: now, local time).

    Notes
    -----
    Made with ``mkdir`` (not there before), so two runs never get the same one: in the
    same second the second gets ``-2``.

    """
    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    safe = re.sub(r'[^A-Za-z0-9_.-]+', '_', name).strip('.') or 'run'
    stem = f'{safe}-{(now or datetime.datetime.now()).strftime(STAMP_FORMAT)}'
    for k in range(1, MAX_SAME_SECOND_RUNS + 1):
        path = parent / (stem if k == 1 else f'{stem}-{k}')
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise RunDirectoryError(f'run_dir: {parent}: no free name {stem}-N left')


def main(argv: Optional[List[str]] = None) -> int:
    """
    ``python -m mas_sync_ros.core.rundir PARENT NAME``: make a new run directory, print it.

    ``PARENT/latest`` then points at it (scripts/run_demo.sh takes its directory so).
    """
    parent, name = (sys.argv[1:] if argv is None else argv)[:2]
    path = new_run_dir(parent, name)
    point_latest(path)
    print(path)
    return 0


def point_latest(run_dir: Union[str, Path]) -> Path:
    """
    Point ``<parent>/latest`` at ``run_dir`` (a relative symbolic link); return the link.

    Replaced at once (a new link renamed over the old one), never a half-made link; a
    ``latest`` that is not a link (a directory of the user's) is left alone.
    """
    run_dir = Path(run_dir)
    link = run_dir.parent / LATEST_LINK
    if link.exists() and not link.is_symlink():
        return link
    tmp = run_dir.parent / f'.{LATEST_LINK}.{os.getpid()}'
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(run_dir.name)
    tmp.replace(link)
    return link


if __name__ == '__main__':
    raise SystemExit(main())
