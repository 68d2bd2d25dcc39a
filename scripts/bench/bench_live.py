#!/usr/bin/env python3
"""
What the live view costs a lockstep run: interleaved rounds without and with it.

Each round runs the same lockstep project (30 agents, ``--agents-per-process`` each, a few
sim seconds; ``bench_distributed.run_project``) once per condition, the conditions in a
rotated order from round to round so that a drift of the machine's load falls on all of
them alike:

- ``off``: no live view (``live_port`` 0);
- ``server``: the live view on, nobody connected;
- ``reader``: the live view on and a Foxglove WebSocket client, in a process of its own,
  subscribed to every channel and reading everything it gets;
- ``stalled``: the live view on and a client that subscribes to every channel and then reads
  nothing (the server must drop what queues for it, never wait).

It prints each condition's ticks/s per round and the paired ratio to ``off`` of the same
round (mean, lowest, highest), and the CPU time per tick of the monitor and of all the run's
processes (the client's not included); the ratios and the CPU time, not the absolute rate,
are the figures (the load of the machine moves the rates from one run to the next).
``--json`` writes all of it.

    python scripts/bench/bench_live.py [--rounds 5] [--conditions off,reader,stalled]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional, Sequence

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / 'scripts' / 'bench'))

import bench_distributed  # noqa: E402
import bench_floor  # noqa: E402

from mas_sync_ros.spawner import build, plan  # noqa: E402

CONDITIONS = ('off', 'server', 'reader', 'stalled')
#: The WebSocket subprotocol of the foxglove-sdk server.
SUBPROTOCOL = 'foxglove.sdk.v1'
#: First port of the live view; each run takes the next one (a port in TIME_WAIT is not
#: reused at once).
BASE_PORT = 18765
#: How often the client tries to connect until the monitor's server is up, [s].
CONNECT_RETRY_S = 0.2
#: Longest the client waits for the advertised channels once connected, [s].
ADVERTISE_WAIT_S = 10.0


def client(url: str, read: bool, counts: Path) -> int:
    """Connect to ``url``, subscribe to every channel, then read all (or nothing)."""
    from websockets.exceptions import ConnectionClosed, InvalidHandshake
    from websockets.sync.client import connect
    stop = {'now': False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    while not stop['now']:
        try:
            ws = connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=2.0)
            break
        except (OSError, InvalidHandshake, TimeoutError):
            time.sleep(CONNECT_RETRY_S)
    else:
        return 0
    channels, frames, dropped = {}, 0, False
    deadline = time.monotonic() + ADVERTISE_WAIT_S
    try:
        while not channels and time.monotonic() < deadline:
            try:
                frame = ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get('op') == 'advertise':
                    channels.update({ch['topic']: ch['id'] for ch in msg['channels']})
        ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': k, 'channelId': cid} for k, cid in enumerate(channels.values(), start=1)]}))
        while not stop['now']:
            if not read:
                time.sleep(0.1)
                continue
            try:
                ws.recv(timeout=0.5)
                frames += 1
            except TimeoutError:
                continue
    except ConnectionClosed:
        dropped = not stop['now']
    finally:
        counts.write_text(json.dumps({'channels': len(channels), 'frames': frames,
                                      'closed_by_server': dropped}))
        try:
            ws.close()
        except Exception:  # noqa: B902 - the server may be gone
            pass
    return 0


def one_run(prefix: Path, condition: str, per_process: int, horizon: float, out: Path,
            domain_id: int, port: int, seed: int) -> dict:
    """Run the project once under ``condition``; return its figures."""
    live = None if condition == 'off' else plan.LiveAddress(port, '127.0.0.1')
    reader = None
    if condition in ('reader', 'stalled'):
        out.mkdir(parents=True, exist_ok=True)
        reader = subprocess.Popen(
            [sys.executable, __file__, '--client', f'ws://127.0.0.1:{port}',
             '--client-counts', str(out / 'client.json')]
            + (['--client-stalls'] if condition == 'stalled' else []),
            stdout=subprocess.DEVNULL, stderr=open(out / 'client.log', 'w'))
    try:
        row = bench_distributed.run_project(prefix, 30, per_process, 'lockstep', horizon,
                                            out, domain_id, live, seed)
    finally:
        if reader is not None:
            reader.terminate()
            try:
                reader.wait(timeout=10)
            except subprocess.TimeoutExpired:
                reader.kill()
                reader.wait()
    row['condition'] = condition
    if reader is not None:
        try:
            row['client'] = json.loads((out / 'client.json').read_text())
        except (OSError, ValueError):
            row['client'] = None
    monitor_log = (out / 'logs' / 'monitor.log').read_text(errors='replace')
    row['live_on'] = 'live view: ws://' in monitor_log
    return row


def summarize(rounds: List[Dict[str, dict]], conditions: Sequence[str]) -> dict:
    """Return per condition the ticks/s and the paired ratios to ``off``."""
    result = {}
    for c in conditions:
        rates = [r[c]['ticks_per_s'] for r in rounds if c in r]
        # CPU seconds move less with the machine's load than the rate does.
        monitor = [r[c]['cpu_s'].get('monitor', 0.0) / r[c]['ticks'] for r in rounds if c in r]
        total = [sum(r[c]['cpu_s'].values()) / r[c]['ticks'] for r in rounds if c in r]
        entry = {'ticks_per_s': rates, 'mean_ticks_per_s': statistics.fmean(rates),
                 'monitor_cpu_ms_per_tick': 1e3 * statistics.fmean(monitor),
                 'run_cpu_ms_per_tick': 1e3 * statistics.fmean(total)}
        if c != 'off' and 'off' in conditions:
            ratios = [r[c]['ticks_per_s'] / r['off']['ticks_per_s'] for r in rounds
                      if c in r and 'off' in r]
            entry.update(ratios=ratios, mean_ratio=statistics.fmean(ratios),
                         min_ratio=min(ratios), max_ratio=max(ratios))
        result[c] = entry
    return result


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the benchmark; return the exit status."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--rounds', type=int, default=5)
    p.add_argument('--conditions', default='off,reader,stalled',
                   help=f'comma-separated, of {",".join(CONDITIONS)} (default off,reader,'
                   'stalled)')
    p.add_argument('--agents-per-process', type=int, default=10)
    p.add_argument('--horizon', type=float, default=5.0, help='sim seconds of each run')
    p.add_argument('--seed', type=int, default=1)
    p.add_argument('--prefix', default=str(REPO / 'install'))
    p.add_argument('--out', default=None)
    p.add_argument('--json', default=None, help='write the figures here')
    p.add_argument('--client', default=None, help=argparse.SUPPRESS)
    p.add_argument('--client-counts', default=None, help=argparse.SUPPRESS)
    p.add_argument('--client-stalls', action='store_true', help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.client:
        return client(args.client, not args.client_stalls, Path(args.client_counts))
    conditions = [c for c in args.conditions.split(',') if c]
    if not conditions or set(conditions) - set(CONDITIONS) or args.rounds < 1:
        print(f'bench_live: error: --conditions: give some of {",".join(CONDITIONS)}; '
              '--rounds: 1 or more', file=sys.stderr)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, bench_floor.raise_on_signal)
    prefix = Path(args.prefix)
    if build.ensure_built(REPO, prefix):
        print('colcon build: done', file=sys.stderr)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix='mas_bench_live_'))
    domain = (os.getpid() % 90) + 5
    rounds: List[Dict[str, dict]] = []
    port = BASE_PORT
    for k in range(args.rounds):
        order = conditions[k % len(conditions):] + conditions[:k % len(conditions)]
        row = {}
        for c in order:
            port += 1
            row[c] = one_run(prefix, c, args.agents_per_process, args.horizon,
                             out / f'round{k}_{c}', domain, port, args.seed)
            seen = row[c].get('client')
            print(f'round {k} {c:8s} {row[c]["ticks_per_s"]:7.1f} ticks/s'
                  + (f'  client: {seen}' if seen is not None else ''), flush=True)
        rounds.append(row)
    result = summarize(rounds, conditions)
    print(f'{args.rounds} rounds, 30 agents, {args.agents_per_process} per process, '
          f'{args.horizon:g} s lockstep each:')
    for c, entry in result.items():
        ratio = (f'  ratio to off {entry["mean_ratio"]:.3f} (lowest {entry["min_ratio"]:.3f}, '
                 f'highest {entry["max_ratio"]:.3f})' if 'mean_ratio' in entry else '')
        print(f'  {c:8s} mean {entry["mean_ticks_per_s"]:7.1f} ticks/s{ratio}; CPU per tick: '
              f'monitor {entry["monitor_cpu_ms_per_tick"]:.2f} ms, all processes '
              f'{entry["run_cpu_ms_per_tick"]:.2f} ms')
    if args.json:
        Path(args.json).write_text(json.dumps({'rounds': rounds, 'summary': result},
                                              indent=1, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
