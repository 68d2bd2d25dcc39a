#!/usr/bin/env python3
"""
The lockstep floor: a bare rclpy barrier with this project's message pattern and layout.

    .venv/bin/python scripts/bench/bench_floor.py [--agents-per-process 1|10|30] [--ticks 1500]

What the middleware allows on this machine, with none of the project's control work.  The
topology is ``paper_manipulators_30``'s; the processes mirror the project's run: a clock, a
leader, a monitor, an idle fault injector (one node that publishes one latched message), and
the 30 agents one per process or K per process (one node per agent in one executor, like
``follower_group``).  Per tick k:

- the clock publishes ``rosgraph_msgs/Clock`` tick k+1 once the leader's and every agent's
  tick-k sample is in;
- the leader publishes its tick-k sample when it sees clock tick k;
- agent i publishes its tick-k ``sensor_msgs/JointState`` (8 floats, header stamp = tick time)
  on ``/agent_ii/state`` once it has clock tick k and every in-neighbour's tick k-1 sample (a
  pinned agent: the leader's tick k);
- the monitor hears every sample.

Every agent's state is heard by its out-neighbours, the clock and the monitor.  The project's
loopback DDS environment, QoS constants, executor (``make_executor`` via ``spin_nodes``) and
process group are used.  Tick 0 waits until every node has reported on ``/ready`` that its
endpoints have matched; the rate is measured over ``--ticks`` ticks after ``--warmup`` ticks.
The script re-invokes itself for each role (``--role clock|leader|monitor|injector|agents``);
the clock prints the result as one ``FLOOR result {json}`` line.  ``run_floor()`` runs it all
from Python (``scripts/bench/bench_distributed.py`` imports it).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import math
import os
from pathlib import Path
import signal
import sys
import tempfile
import time
from typing import Dict, Iterator, List, Optional, Sequence

from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros.dds import DOMAIN_ID_RANGE, loopback_environment
from mas_sync_ros.spawner import supervise
import procstat  # the sibling module (this script's folder is on sys.path)

SCENARIO = 'paper_manipulators_30'
#: Floats in each sample's ``position`` (the project's 4 states and 4 extra fields).
SAMPLE_FLOATS = 8
#: Marker lines in the clock's log.
MARK_MEASURING = 'FLOOR measuring'
MARK_RESULT = 'FLOOR result '
MARK_MONITOR = 'FLOOR monitor heard '
#: Seconds between the parent's samples of its children (CPU, resident size).
SAMPLE_PERIOD_S = 0.5
PR_SET_PDEATHSIG = 1


def bench_scenario(n_agents: int = 30):
    """Return ``(name, sets, scenario)``: paper_manipulators_30, or the clustered graph of N."""
    if n_agents == 30:
        return SCENARIO, [], load_scenario(SCENARIO)
    sets = [f'agents={n_agents}']
    return 'clustered_manipulators', sets, load_scenario('clustered_manipulators', sets)


# --------------------------------------------------------------------------- parent side


def default_domain_id(offset: int = 0) -> int:
    """Return a domain id in 1..100 derived from this PID (``offset`` separates runs)."""
    lo, hi = DOMAIN_ID_RANGE
    return lo + 4 + (os.getpid() + offset) % (hi - lo - 4)


class ProcSampler:
    """CPU time and resident size of named children, sampled while they run."""

    def __init__(self, pids: Dict[str, int]) -> None:
        self.pids = dict(pids)
        self.cpu: Dict[str, float] = {}
        self.rss_max: Dict[str, float] = {}
        self.window_start: Optional[tuple] = None
        self.window_end: Optional[tuple] = None

    def sample(self) -> None:
        """Read every live child's CPU seconds and VmRSS."""
        for name, pid in self.pids.items():
            cpu = procstat.cpu_seconds(pid)
            if cpu is not None:
                self.cpu[name] = cpu
            rss = procstat.rss_mb(pid)
            if rss is not None:
                self.rss_max[name] = max(rss, self.rss_max.get(name, 0.0))

    def start_window(self) -> None:
        """Mark the start of the measured window (CPU totals and time now)."""
        self.sample()
        self.window_start = (time.monotonic(), dict(self.cpu))

    def end_window(self) -> None:
        """Mark the end of the measured window."""
        self.sample()
        self.window_end = (time.monotonic(), dict(self.cpu))

    def window_cpu_percent(self, names: Sequence[str]) -> Optional[float]:
        """Mean CPU (% of one core) of ``names`` over the measured window."""
        if self.window_start is None or self.window_end is None or not names:
            return None
        (t0, c0), (t1, c1) = self.window_start, self.window_end
        if t1 <= t0:
            return None
        used = [c1.get(n, 0.0) - c0.get(n, 0.0) for n in names]
        return 100.0 * sum(used) / len(used) / (t1 - t0)

    def max_rss(self, names: Sequence[str]) -> Optional[float]:
        """Largest VmRSS [MB] seen among ``names``."""
        values = [self.rss_max[n] for n in names if n in self.rss_max]
        return max(values) if values else None


def eth0_tx_packets() -> Optional[int]:
    """Packets sent on eth0 so far (None if there is no eth0)."""
    try:
        return int(Path('/sys/class/net/eth0/statistics/tx_packets').read_text())
    except OSError:
        return None


def raise_on_signal(signum: int, _frame) -> None:
    """SIGINT/SIGTERM unwind the stack, so every process group is stopped."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def children(log_dir: Path) -> Iterator[supervise.ProcessGroup]:
    """
    Yield a ProcessGroup whose children are stopped on any exit.

    SIGINT/SIGTERM are blocked while the children are being stopped, so a second signal
    cannot cut the stopping short; it is delivered afterwards.
    """
    group = supervise.ProcessGroup(log_dir)
    try:
        yield group
    finally:
        stop = {signal.SIGINT, signal.SIGTERM}
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
        try:
            group.stop_all()
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)


class RunFailed(RuntimeError):
    """A benchmark run did not complete."""


def _tail(path: Path, lines: int = 8) -> str:
    try:
        text = path.read_text(errors='replace').strip().splitlines()
    except OSError:
        return '(no log)'
    return '\n    '.join(text[-lines:])


def floor_layout(agents_per_process: int, n_agents: int) -> List[tuple]:
    """Return the ``(name, first, last)`` agent processes of a layout."""
    k = max(1, int(agents_per_process))
    out = []
    for first in range(1, n_agents + 1, k):
        last = min(first + k - 1, n_agents)
        name = f'agent_{first:02d}' if k == 1 else f'agents_{first:03d}_{last:03d}'
        out.append((name, first, last))
    return out


def run_floor(agents_per_process: int, ticks: int = 1500, warmup: int = 50,
              domain_id: Optional[int] = None, out: Optional[Path] = None,
              timeout_s: float = 600.0, start_timeout_s: float = 180.0,
              leader_lead: int = 0, quiet: bool = False, n_agents: int = 30) -> dict:
    """
    Run the bare lockstep barrier once; return its figures.

    Parameters
    ----------
    agents_per_process : int
        Agents hosted by each agent process (1: one process per agent).
    ticks : int
        Ticks measured, after ``warmup`` ticks.
    warmup : int
        Ticks run after t = 0 before the measurement starts.
    domain_id : int, optional
        ROS_DOMAIN_ID of the run (default: derived from this PID).
    out : Path, optional
        Directory for logs and the DDS profile (default: a new temporary directory).
    timeout_s : float
        Wall seconds the whole run may take before it is declared failed.
    start_timeout_s : float
        Wall seconds the clock waits for every node to be matched before failing.
    leader_lead : int
        Ticks the leader publishes ahead of the clock (0: on seeing tick k it publishes k;
        the project's lockstep leader uses 1).
    quiet : bool
        Print nothing but errors.
    n_agents : int
        30: ``paper_manipulators_30``'s graph; another N: ``clustered_manipulators``'.

    Returns
    -------
    dict
        ``ticks, wall_s, ticks_per_s``; ``startup_s`` (from the clock node's start to all
        matched), ``spawn_to_measuring_s`` (from the first process start, +-0.5 s),
        ``processes, follower_processes, agents_per_process, follower_max_rss_mb``,
        ``follower_cpu_percent`` (mean per agent process over the measured ticks, % of a
        core), ``monitor_heard`` (samples), ``domain_id, out``.

    Raises
    ------
    RunFailed
        When a child exits with an error, the clock does not finish in time, or no result
        is printed.

    """
    _, _, sc = bench_scenario(n_agents)
    n = sc.n_agents
    out = Path(tempfile.mkdtemp(prefix='mas_floor_')) if out is None else Path(out)
    out.mkdir(parents=True, exist_ok=True)
    domain = default_domain_id() if domain_id is None else domain_id
    env = loopback_environment(domain, out / 'dds')
    me = [sys.executable, str(Path(__file__).resolve())]
    common = ['--parent-pid', str(os.getpid()), '--leader-lead', str(leader_lead),
              '--n-agents', str(n)]
    layout = floor_layout(agents_per_process, n)
    cmds = [
        ('clock', me + ['--role', 'clock', '--ticks', str(ticks), '--warmup', str(warmup),
                        '--start-timeout', str(start_timeout_s), '--agents-per-process',
                        str(agents_per_process)] + common),
        ('monitor', me + ['--role', 'monitor'] + common),
        ('fault_injector', me + ['--role', 'injector'] + common),
        ('leader', me + ['--role', 'leader'] + common),
    ] + [(name, me + ['--role', 'agents', '--first', str(a), '--last', str(b)] + common)
         for name, a, b in layout]
    followers = [name for name, _, _ in layout]
    logs = out / 'logs'
    if not quiet:
        print(f'[floor] {len(cmds)} processes ({agents_per_process} agents each), '
              f'ROS_DOMAIN_ID={domain}, logs in {logs}', flush=True)
    started = time.monotonic()
    measuring_s = None
    with children(logs) as group:
        for name, argv in cmds:
            group.start(name, argv, env)
        sampler = ProcSampler({name: p.pid for name, p in group.procs.items()})
        clock = group.procs['clock']
        clock_log = logs / 'clock.log'
        while clock.poll() is None:
            failed = {k: p.poll() for k, p in group.procs.items()
                      if k != 'clock' and p.poll() is not None}
            if failed:
                name = next(iter(failed))
                raise RunFailed(f'floor: {name} exited with status {failed[name]} before the '
                                f'clock finished:\n    {_tail(logs / f"{name}.log")}')
            if time.monotonic() - started > timeout_s:
                raise RunFailed(f'floor: no result after {timeout_s:g} s:\n    '
                                f'{_tail(clock_log)}')
            sampler.sample()
            if sampler.window_start is None and MARK_MEASURING in _read(clock_log):
                sampler.start_window()
                measuring_s = time.monotonic() - started
            time.sleep(SAMPLE_PERIOD_S)
        sampler.end_window()
        if clock.returncode != 0:
            raise RunFailed(f'floor: the clock exited with status {clock.returncode}:\n    '
                            f'{_tail(clock_log)}')
        time.sleep(1.0)  # let the monitor take what is still queued, then read its count
        group.stop('monitor')
    result = None
    for line in _read(clock_log).splitlines():
        if MARK_RESULT in line:
            result = json.loads(line.split(MARK_RESULT, 1)[1])
    if result is None:
        raise RunFailed(f'floor: the clock printed no result:\n    {_tail(clock_log)}')
    heard = None
    for line in _read(logs / 'monitor.log').splitlines():
        if MARK_MONITOR in line:
            heard = int(line.split(MARK_MONITOR, 1)[1].split()[0])
    result.update(processes=len(cmds), agents_per_process=agents_per_process,
                  follower_processes=len(followers),
                  follower_max_rss_mb=sampler.max_rss(followers),
                  follower_cpu_percent=sampler.window_cpu_percent(followers),
                  monitor_heard=heard, spawn_to_measuring_s=measuring_s, domain_id=domain,
                  out=str(out))
    if not quiet:
        print(f"[floor] {result['ticks']} ticks in {result['wall_s']:.2f} s: "
              f"{result['ticks_per_s']:.1f} ticks/s (clock waited {result['startup_s']:.1f} s "
              f'for all matches)',
              flush=True)
    return result


def _read(path: Path) -> str:
    try:
        return path.read_text(errors='replace')
    except OSError:
        return ''


# --------------------------------------------------------------------------- child side


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the parent dies (a SIGKILLed bench leaves no orphan)."""
    try:
        ctypes.CDLL('libc.so.6', use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        return
    if parent_pid > 0 and os.getppid() != parent_pid:
        os.kill(os.getpid(), signal.SIGTERM)


def _tick_of(stamp, h_ns: int) -> int:
    return (stamp.sec * 1_000_000_000 + stamp.nanosec + h_ns // 2) // h_ns


def run_role(args: argparse.Namespace) -> int:
    """Run one role's nodes in this process until stopped (the clock: until done)."""
    import rclpy
    from rclpy.clock import Clock as RosClock, ClockType
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from mas_sync_ros.nodes.lifecycle import spin_nodes, StopRequest
    from mas_sync_ros.ros.headers import to_time
    from mas_sync_ros.ros.topics import (agent_namespace, agent_state_topic, CLOCK_QOS, LINKS_QOS,
                                         MONITOR_QOS, READY_QOS, READY_READER_QOS, STATE_QOS,
                                         TOPIC_CLOCK, TOPIC_LEADER_STATE, TOPIC_LINKS, TOPIC_READY)

    _, _, sc = bench_scenario(args.n_agents)
    n = sc.n_agents
    topo = sc.topology
    h = sc.simulation.control_period
    h_ns = int(round(h * 1e9))
    pins = {int(i) for i in topo.pins}
    # Listeners of each participant's state topic: out-neighbours, the clock, the monitor.
    listeners = {s: topo.out_degree(s) + 2 for s in range(n + 1)}

    def wall() -> float:
        return time.monotonic()

    class Ready:
        """Publish the node's name on /ready once its endpoints have the expected matches."""

        def __init__(self, node: Node, needs: Sequence[tuple]) -> None:
            self.node, self.needs, self.done = node, list(needs), False
            self.pub = node.create_publisher(String, TOPIC_READY, READY_QOS)
            self.timer = node.create_timer(0.1, self.check, clock=steady)

        @staticmethod
        def matched(e) -> int:
            if hasattr(e, 'get_publisher_count'):
                return e.get_publisher_count()
            return e.get_subscription_count()

        def missing(self) -> List[str]:
            return [f'{e.topic_name} {self.matched(e)}/{k}' for e, k in self.needs
                    if self.matched(e) < k]

        def check(self) -> None:
            if self.done:
                return
            missing = self.missing()
            if missing:
                self.node.get_logger().info(f'waiting for matches: {missing[:4]}',
                                            throttle_duration_sec=5.0)
                return
            self.done = True
            self.pub.publish(String(data=self.node.get_fully_qualified_name()))
            self.timer.cancel()

    def sample_msg(frame: str) -> JointState:
        msg = JointState()
        msg.header.frame_id = frame
        msg.position = [0.0] * SAMPLE_FLOATS
        return msg

    class FloorClock(Node):
        def __init__(self) -> None:
            super().__init__('clock')
            self.finished = Future()
            self.pub = self.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
            self.msg = Clock()
            self.last = [-1] * (n + 1)
            self.tick = -1
            self.waiting = n + 1
            self.subs = [self.create_subscription(JointState, TOPIC_LEADER_STATE,
                                                  lambda m: self.on_sample(0, m), STATE_QOS)]
            for i in range(1, n + 1):
                self.subs.append(self.create_subscription(
                    JointState, agent_state_topic(i), lambda m, i=i: self.on_sample(i, m),
                    STATE_QOS))
            self.expected = {'/leader', '/monitor', '/fault_injector'} | {
                f'{agent_namespace(i)}/follower' for i in range(1, n + 1)}
            self.ready = set()
            self.create_subscription(String, TOPIC_READY, lambda m: self.ready.add(m.data),
                                     READY_READER_QOS)
            self.started = wall()
            self.discovered = None
            self.t_measure = None
            self.first, self.end = args.warmup, args.warmup + args.ticks
            self.timer = self.create_timer(0.02, self.on_check, clock=steady)

        def missing(self) -> List[str]:
            out = sorted(self.expected - self.ready)
            if self.pub.get_subscription_count() < n + 1:
                out.append(f'{TOPIC_CLOCK} {self.pub.get_subscription_count()}/{n + 1}')
            out += [s.topic_name for s in self.subs if s.get_publisher_count() < 1]
            return out

        def on_check(self) -> None:
            if self.tick >= 0:
                self.timer.cancel()
                return
            now = wall()
            missing = self.missing()
            if missing:
                if now - self.started > args.start_timeout:
                    self.get_logger().fatal(f'start-up: still waiting after '
                                            f'{args.start_timeout:g} s for {missing[:6]}')
                    self.finished.set_result(2)
                    return
                self.get_logger().info(f'start-up: waiting for {len(missing)}: {missing[:4]}',
                                       throttle_duration_sec=5.0)
                return
            if self.discovered is None:
                self.discovered = now
                self.get_logger().info(f'all nodes matched after {now - self.started:.2f} s')
            if now - self.discovered >= args.settle:
                self.publish(0)

        def publish(self, tick: int) -> None:
            if tick == self.first:
                self.t_measure = wall()
                self.get_logger().info(f'{MARK_MEASURING} from tick {tick}')
            if tick == self.end:
                wall_s = wall() - self.t_measure
                result = {'ticks': args.ticks, 'wall_s': wall_s,
                          'ticks_per_s': args.ticks / wall_s,
                          'startup_s': self.discovered - self.started, 'warmup': args.warmup}
                print(f'{MARK_RESULT}{json.dumps(result)}', flush=True)
                self.finished.set_result(0)
                return
            self.tick = tick
            # A leader publishing ahead may have delivered this tick already.
            self.waiting = sum(1 for t in self.last if t < tick)
            self.msg.clock = to_time(tick * h)
            self.pub.publish(self.msg)

        def on_sample(self, src: int, msg: JointState) -> None:
            tick = _tick_of(msg.header.stamp, h_ns)
            if tick <= self.last[src]:
                return
            self.last[src] = tick
            if tick == self.tick:
                self.waiting -= 1
                if self.waiting == 0:
                    self.publish(self.tick + 1)

    class FloorLeader(Node):
        def __init__(self) -> None:
            super().__init__('leader')
            self.pub = self.create_publisher(JointState, TOPIC_LEADER_STATE, STATE_QOS)
            self.msg = sample_msg('leader')
            self.next = 0
            sub = self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock, CLOCK_QOS)
            self.ready = Ready(self, [(sub, 1), (self.pub, listeners[0])])

        def on_clock(self, msg: Clock) -> None:
            target = _tick_of(msg.clock, h_ns) + args.leader_lead
            while self.next <= target:
                self.msg.header.stamp = to_time(self.next * h)
                self.msg.position[0] = float(self.next)
                self.pub.publish(self.msg)
                self.next += 1

    class FloorAgent(Node):
        def __init__(self, agent: int) -> None:
            super().__init__('follower', namespace=agent_namespace(agent))
            self.pub = self.create_publisher(JointState, 'state', STATE_QOS)
            self.msg = sample_msg(f'agent_{agent}')
            self.clock_tick = -1
            self.next = 0
            srcs = sorted({int(s) for s, d in topo.arcs if d == agent and s != 0})
            self.pinned = agent in pins
            self.leader_tick = -1
            self.have = {s: -1 for s in srcs}
            subs = [self.create_subscription(Clock, TOPIC_CLOCK, self.on_clock, CLOCK_QOS)]
            for s in srcs:
                subs.append(self.create_subscription(
                    JointState, agent_state_topic(s), lambda m, s=s: self.on_neighbour(s, m),
                    STATE_QOS))
            if self.pinned:
                subs.append(self.create_subscription(JointState, TOPIC_LEADER_STATE,
                                                     self.on_leader, STATE_QOS))
            self.ready = Ready(self, [(sub, 1) for sub in subs] +
                               [(self.pub, listeners[agent])])

        def on_clock(self, msg: Clock) -> None:
            self.clock_tick = max(self.clock_tick, _tick_of(msg.clock, h_ns))
            self.try_publish()

        def on_leader(self, msg: JointState) -> None:
            self.leader_tick = max(self.leader_tick, _tick_of(msg.header.stamp, h_ns))
            self.try_publish()

        def on_neighbour(self, src: int, msg: JointState) -> None:
            tick = _tick_of(msg.header.stamp, h_ns)
            if tick > self.have[src]:
                self.have[src] = tick
                self.try_publish()

        def try_publish(self) -> None:
            k = self.next
            if k > self.clock_tick or (self.pinned and self.leader_tick < k):
                return
            for t in self.have.values():
                if t < k - 1:
                    return
            self.msg.header.stamp = to_time(k * h)
            self.msg.position[0] = float(k)
            self.pub.publish(self.msg)
            self.next = k + 1

    class FloorMonitor(Node):
        def __init__(self) -> None:
            super().__init__('monitor')
            self.heard = 0
            subs = [self.create_subscription(JointState, TOPIC_LEADER_STATE, self.on_sample,
                                             MONITOR_QOS)]
            for i in range(1, n + 1):
                subs.append(self.create_subscription(JointState, agent_state_topic(i),
                                                     self.on_sample, MONITOR_QOS))
            self.ready = Ready(self, [(sub, 1) for sub in subs])

        def on_sample(self, _msg: JointState) -> None:
            self.heard += 1

    class FloorInjector(Node):
        def __init__(self) -> None:
            super().__init__('fault_injector')
            self.pub = self.create_publisher(JointState, TOPIC_LINKS, LINKS_QOS)
            msg = JointState()
            msg.header.frame_id = 'links'
            msg.position = [1.0] * topo.n_arcs
            self.pub.publish(msg)
            self.ready = Ready(self, [])

    _die_with_parent(args.parent_pid)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    steady = RosClock(clock_type=ClockType.STEADY_TIME)
    stop = StopRequest()
    nodes: List[Node] = []
    code = 0
    try:
        if args.role == 'clock':
            nodes = [FloorClock()]
        elif args.role == 'leader':
            nodes = [FloorLeader()]
        elif args.role == 'monitor':
            nodes = [FloorMonitor()]
        elif args.role == 'injector':
            nodes = [FloorInjector()]
        else:
            if not 1 <= args.first <= args.last <= n:
                raise SystemExit(f'--first/--last: need 1 <= first <= last <= {n}')
            nodes = [FloorAgent(i) for i in range(args.first, args.last + 1)]
        done = getattr(nodes[0], 'finished', None)
        spin_nodes(nodes, stop, done)
        if done is not None:
            code = done.result() if done.done() else 130
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130 if args.role == 'clock' else 0
    finally:
        if args.role == 'monitor' and nodes:
            print(f'{MARK_MONITOR}{nodes[0].heard} samples', flush=True)
        for node in nodes:
            node.destroy_node()
        stop.restore()
        rclpy.try_shutdown()
    return code


# --------------------------------------------------------------------------- command line


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the floor (no ``--role``) or one of its roles."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--agents-per-process', type=int, default=1,
                   help='agents per agent process (1, 10 or 30)')
    p.add_argument('--n-agents', type=int, default=30,
                   help='30: paper_manipulators_30; another N: clustered_manipulators')
    p.add_argument('--ticks', type=int, default=1500, help='ticks measured')
    p.add_argument('--warmup', type=int, default=50, help='ticks run before measuring')
    p.add_argument('--domain-id', type=int, default=None)
    p.add_argument('--out', default=None, help='directory for logs (default: a temporary one)')
    p.add_argument('--timeout', type=float, default=600.0, help='wall seconds for the run')
    p.add_argument('--start-timeout', type=float, default=180.0,
                   help='wall seconds to wait for every match before tick 0')
    p.add_argument('--settle', type=float, default=1.0,
                   help='wall seconds between all matched and tick 0')
    p.add_argument('--leader-lead', type=int, choices=(0, 1), default=0,
                   help='ticks the leader publishes ahead (the project uses 1 in lockstep)')
    p.add_argument('--role', choices=('clock', 'leader', 'monitor', 'injector', 'agents'),
                   default=None, help=argparse.SUPPRESS)
    p.add_argument('--first', type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument('--last', type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument('--parent-pid', type=int, default=0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.ticks < 1 or args.warmup < 0:
        p.error('--ticks must be >= 1 and --warmup >= 0')
    if args.role is not None:
        return run_role(args)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, raise_on_signal)
    tx0 = eth0_tx_packets()
    print(f'load average before: {procstat.load_average()}', flush=True)
    try:
        result = run_floor(args.agents_per_process, args.ticks, args.warmup, args.domain_id,
                           Path(args.out) if args.out else None, args.timeout,
                           args.start_timeout, args.leader_lead, n_agents=args.n_agents)
    except RunFailed as exc:
        print(f'bench_floor: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        print(f'bench_floor: interrupted ({exc}); every child was stopped', file=sys.stderr)
        return 130
    print(f'load average after: {procstat.load_average()}')
    rss, cpu = result['follower_max_rss_mb'], result['follower_cpu_percent']
    print(f"floor: {result['processes']} processes, {result['agents_per_process']} agents per "
          f"process: {result['ticks_per_s']:.1f} ticks/s ({result['ticks']} ticks in "
          f"{result['wall_s']:.2f} s; real-time factor at 10 ms "
          f"{result['ticks_per_s'] * 0.01:.2f})")
    print(f"agent processes: largest VmRSS {_fmt(rss, '.0f')} MB, mean CPU "
          f"{_fmt(cpu, '.0f')} % of a core; monitor heard {result['monitor_heard']} samples")
    tx1 = eth0_tx_packets()
    if tx0 is not None and tx1 is not None:
        print(f'eth0 tx packets: {tx0} -> {tx1}')
    print(json.dumps(result))
    return 0


def _fmt(value: Optional[float], spec: str) -> str:
    return 'n/a' if value is None or (isinstance(value, float) and math.isnan(value)) \
        else format(value, spec)


if __name__ == '__main__':
    sys.exit(main())
