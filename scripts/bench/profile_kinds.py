#!/usr/bin/env python3
"""
Where a lockstep run's CPU goes, per kind of process and per thread, beside the floor's.

    .venv/bin/python scripts/bench/profile_kinds.py [--window 8] [--horizon 12] [--no-py-spy]
        [--prefix install] [--out DIR]

Runs the floor (``bench_floor.py``, one agent per process, 34 processes) and then the project
(``bench_distributed.run_project``, lockstep, one agent per process).  Once each is ticking
(the floor's "measuring" mark; the project's clock discovered + 2 s) it reads every
process's threads from ``/proc`` at the start and end of a ``--window`` of wall seconds
(CPU time and context switches of each thread) and runs ``py-spy record --native`` on one
process of each kind over the same window.  Printed per kind and tick (the ticks of the
window from the run's own rate): CPU [ms] of the main thread and of the other threads
(Fast DDS's receive, event and flow threads), wake-ups (voluntary context switches) of both,
and py-spy's split of the main thread's samples into ours (a ``mas_sync_ros`` or script
frame innermost of the named layers), rclpy's (``rclpy/`` Python or ``_rclpy``/``librcl``
native code) and DDS's (``rmw``, ``fastrtps``/``fastdds``/``eprosima`` native code), and the
rest (Python itself, numpy; attributed by the innermost named layer above them).

py-spy pauses a process for each sample (``--nonblocking`` cannot unwind native code), which
slows the sampled process: its CPU is still read from ``/proc``; with ``--no-py-spy`` the
CPU figures are undisturbed.
"""

from __future__ import annotations

import argparse
import collections
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time
from typing import Callable, Dict, List, Optional, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_distributed  # noqa: E402,I100  (the sibling scripts)
import bench_floor  # noqa: E402,I100
import procstat  # noqa: E402,I100

REPO = Path(__file__).resolve().parents[2]
#: Seconds after the project's "all nodes discovered" before its window opens.
PROJECT_SETTLE_S = 2.0
#: py-spy's sampling rate [Hz].
PY_SPY_RATE = 100
#: Layers of a stack, innermost match first: (name, substrings of a frame).
LAYERS = (('dds', ('fastrtps', 'fastdds', 'eprosima', 'librmw_fastrtps', 'rmw_fastrtps')),
          ('rclpy', ('rclpy/', '_rclpy', 'librcl.', 'librcl_', 'rcl_', 'librmw.')),
          ('ours', ('mas_sync_ros', 'bench_floor', 'scripts/bench')))


def kind_of(argv: List[str]) -> Optional[str]:
    """Return the kind of a run's process from its command line (None: not a node)."""
    if '--role' in argv:
        return argv[argv.index('--role') + 1]
    for arg in argv[:2]:
        name = Path(arg).name
        if name in ('clock', 'leader', 'fault_injector', 'monitor', 'follower',
                    'follower_group'):
            return name
    return None


def descendants(root: int) -> List[int]:
    """Every process below ``root``."""
    parents = procstat.process_table()
    kids = collections.defaultdict(list)
    for pid, ppid in parents.items():
        kids[ppid].append(pid)
    out, todo = [], [root]
    while todo:
        for pid in kids.get(todo.pop(), []):
            out.append(pid)
            todo.append(pid)
    return out


def thread_stats(pid: int) -> Dict[int, Tuple[str, float, int, int]]:
    """``{tid: (comm, cpu_s, voluntary, involuntary switches)}`` of a process's threads."""
    out = {}
    try:
        tids = [int(t.name) for t in Path(f'/proc/{pid}/task').iterdir() if t.name.isdigit()]
    except OSError:
        return out
    for tid in tids:
        stat = procstat.read_text(f'/proc/{pid}/task/{tid}/stat')
        status = procstat.read_text(f'/proc/{pid}/task/{tid}/status')
        if not stat or not status:
            continue
        comm = stat[stat.index('(') + 1:stat.rindex(')')]
        fields = stat.rsplit(')', 1)[1].split()
        cpu = (int(fields[procstat.STAT_UTIME]) + int(fields[procstat.STAT_STIME])) \
            / procstat.CLOCK_TICKS
        pairs = (line.partition(':\t') for line in status.splitlines())
        switches = {k: int(v) for k, _, v in pairs
                    if k in ('voluntary_ctxt_switches', 'nonvoluntary_ctxt_switches')}
        out[tid] = (comm, cpu, switches.get('voluntary_ctxt_switches', 0),
                    switches.get('nonvoluntary_ctxt_switches', 0))
    return out


def layer_of(stack: List[str]) -> str:
    """Return the innermost named layer of a stack (frames outermost first)."""
    for frame in reversed(stack):
        for name, marks in LAYERS:
            if any(m in frame for m in marks):
                return name
    return 'other'


def py_spy_split(path: Path) -> Dict[str, int]:
    """Count the samples of a py-spy raw file per layer."""
    counts: Dict[str, int] = collections.Counter()
    for line in path.read_text(errors='replace').splitlines():
        stack, _, n = line.rpartition(' ')
        if not stack or not n.isdigit():
            continue
        frames = stack.split(';')
        counts[layer_of(frames[1:] if frames[0].startswith(('process', 'thread')) else
                        frames)] += int(n)
    return counts


class Window(threading.Thread):
    """Reads the run's processes at the start and end of a window; py-spy in between."""

    def __init__(self, started: Callable[[], bool], window_s: float, out: Path,
                 py_spy: bool) -> None:
        super().__init__(daemon=True)
        self.started, self.window_s, self.out, self.py_spy = started, window_s, out, py_spy
        self.result: Optional[dict] = None
        self.error: Optional[str] = None
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()

    def run(self) -> None:
        while not self.started():
            if self._halt.wait(0.2):
                return
        me = os.getpid()
        pids = {}
        for pid in descendants(me):
            kind = kind_of([a for a in (procstat.cmdline(pid) or []) if a])
            if kind is not None:
                pids[pid] = kind
        spies = []
        if self.py_spy:
            seen = set()
            for pid, kind in sorted(pids.items()):
                if kind in seen:
                    continue
                seen.add(kind)
                raw = self.out / f'py-spy-{kind}.txt'
                spies.append((kind, raw, subprocess.Popen(
                    [str(Path(sys.executable).parent / 'py-spy'), 'record', '--pid', str(pid),
                     '--duration', str(int(self.window_s)), '--rate', str(PY_SPY_RATE),
                     '--native', '--format', 'raw', '--output', str(raw)],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)))
        t0 = time.monotonic()
        before = {pid: thread_stats(pid) for pid in pids}
        self._halt.wait(self.window_s)
        after = {pid: thread_stats(pid) for pid in pids}
        wall = time.monotonic() - t0
        for _kind, _raw, proc in spies:
            proc.wait(timeout=60)
        per_kind = collections.defaultdict(lambda: collections.Counter())
        for pid, kind in pids.items():
            agg = per_kind[kind]
            agg['processes'] += 1
            for tid, (comm, cpu, vol, invol) in after[pid].items():
                _, cpu0, vol0, invol0 = before[pid].get(tid, (comm, 0.0, 0, 0))
                part = 'main' if tid == pid else 'other'
                agg[f'{part}_cpu_s'] += cpu - cpu0
                agg[f'{part}_wakeups'] += vol - vol0
                agg[f'{part}_preempted'] += invol - invol0
                if part == 'other':
                    agg[f'thread:{comm.rstrip("0123456789.")}'] += cpu - cpu0
        spy = {kind: py_spy_split(raw) for kind, raw, _p in spies if raw.exists()}
        self.result = {'wall_s': wall, 'kinds': {k: dict(v) for k, v in per_kind.items()},
                       'py_spy': spy}


def report(label: str, res: dict, ticks_per_s: float) -> List[str]:
    """Lines per kind: per-process figures per tick."""
    ticks = ticks_per_s * res['wall_s']
    lines = [f'{label}: {ticks_per_s:.1f} ticks/s, window {res["wall_s"]:.1f} s '
             f'({ticks:.0f} ticks)',
             '  kind (processes) | main CPU ms/tick | other threads CPU ms/tick | '
             'main wake-ups/tick | other wake-ups/tick | py-spy main: ours / rclpy / dds / '
             'other']
    for kind, agg in sorted(res['kinds'].items()):
        n = agg['processes']
        per = n * ticks
        spy = res['py_spy'].get(kind, {})
        total = sum(spy.values()) or 1
        split = ' / '.join(f'{100 * spy.get(k, 0) / total:.0f} %'
                           for k in ('ours', 'rclpy', 'dds', 'other')) if spy else '-'
        lines.append(f'  {kind} ({n}) | {1e3 * agg["main_cpu_s"] / per:.3f} | '
                     f'{1e3 * agg["other_cpu_s"] / per:.3f} | {agg["main_wakeups"] / per:.1f} | '
                     f'{agg["other_wakeups"] / per:.1f} | {split}')
        threads = sorted(((k[7:], v) for k, v in agg.items() if k.startswith('thread:')),
                         key=lambda kv: -kv[1])
        lines.append('      other threads: ' + ', '.join(
            f'{name or "?"} {1e3 * v / per:.3f}' for name, v in threads[:5]))
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--window', type=float, default=8.0, help='wall seconds measured')
    parser.add_argument('--horizon', type=float, default=12.0, help="the project's sim s")
    parser.add_argument('--ticks', type=int, default=1500, help="the floor's ticks")
    parser.add_argument('--prefix', type=Path, default=REPO / 'install')
    parser.add_argument('--out', type=Path, default=None)
    parser.add_argument('--no-py-spy', action='store_true')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 0))
                        or None, help='ROS_DOMAIN_ID of both runs (default: $ROS_DOMAIN_ID)')
    args = parser.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix='profile_kinds_')) if args.out is None else args.out
    out.mkdir(parents=True, exist_ok=True)
    bench_distributed.build.ensure_built(REPO, args.prefix)
    bench_distributed.build.byte_compile(args.prefix)
    lines = []
    floor_dir = out / 'floor'
    floor_dir.mkdir(exist_ok=True)
    w = Window(lambda: bench_floor.MARK_MEASURING in bench_floor._read(
        floor_dir / 'logs' / 'clock.log'), args.window, floor_dir, not args.no_py_spy)
    w.start()
    floor = bench_floor.run_floor(1, ticks=args.ticks, out=floor_dir, domain_id=args.domain)
    w.stop()
    w.join()
    if w.result is None:
        print('the floor ended before its window', file=sys.stderr)
        return 1
    lines += report('floor', w.result, floor['ticks_per_s'])
    proj_dir = out / 'project'
    clock_log = proj_dir / 'logs' / 'clock.log'
    seen = {}

    def project_started() -> bool:
        if 'at' not in seen and bench_distributed.MARK_DISCOVERED in \
                bench_distributed._read(clock_log):
            seen['at'] = time.monotonic()
        return 'at' in seen and time.monotonic() - seen['at'] > PROJECT_SETTLE_S

    w = Window(project_started, args.window, proj_dir, not args.no_py_spy)
    w.start()
    proj = bench_distributed.run_project(args.prefix, 30, 1, 'lockstep', args.horizon,
                                         proj_dir, args.domain or bench_floor.default_domain_id(1))
    w.stop()
    w.join()
    if w.result is None:
        print('the project ended before its window', file=sys.stderr)
        return 1
    lines += report('project', w.result, proj['ticks_per_s'])
    lines.append(f'project / floor: {proj["ticks_per_s"] / floor["ticks_per_s"]:.2f}')
    print('\n'.join(lines))
    (out / 'profile.txt').write_text('\n'.join(lines) + '\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
