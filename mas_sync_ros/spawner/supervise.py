"""
Run the processes of a :class:`~.plan.RunConfig`: start, watch, restart, stop, judge.

Every child gets its own process group and is stopped by PID (SIGINT, then SIGTERM, then
SIGKILL) when the run ends, fails or is interrupted.  The host with the clock ends when the
clock reaches the horizon; a host without it ends at ``duration``, on SIGINT / SIGTERM, or
when all its processes have exited.  The exit status is
:func:`mas_sync_ros.spawner.verdict.exit_verdict`'s.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

from .build import byte_compile, executable, node_environment, package_environment
from .plan import (DISCOVERY_SERVER_NODE, new_run_id, node_commands, node_scenario, RUN_KEY_FILE,
                   RunConfig, warm_design_cache)
from .statusline import done as end_status, show as show_status
from .verdict import (check_reference, Ending, exit_verdict, merge_into_summary,
                      merge_plant_statistics, summary_reasons, verdict_line, verdict_record)
from ..core.codes import EXIT_DEGRADED, EXIT_OK, NODE_EXIT_CONFIG
from ..core.files import replace_json
from ..core.params import LOOPBACK_ADDRESS
from ..core.runkey import load_run_key, write_run_key
from ..core.tracefile import TRACE_FILE
from ..ros.dds import (dds_environment, DISCOVERY_SERVER, server_environment,
                       SUPER_CLIENT_PROFILE_FILE)

#: Grace periods when stopping children, [s].
SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 3.0
SIGKILL_WAIT_S = 5.0
#: How often a stopped child's process group is looked at while it empties, [s].
GROUP_POLL_S = 0.05
#: Scheduling priority of the discovery server process (``nice``; lower runs first), when
#: this user may raise it (root): at the same priority as a hundred nodes on two cores its
#: receive queue fills while it matches endpoints, and the run never starts
#: (docs/performance.md).
DISCOVERY_SERVER_NICE = -10
#: Nodes whose death ends the run (without the server no process could join or rejoin).
ESSENTIAL_NODES = ('clock', 'leader', 'monitor', DISCOVERY_SERVER_NODE)
INJECTOR_NODE = 'fault_injector'
MONITOR_NODE = 'monitor'
#: After the clock's end the monitor may still be working off what its readers hold: the
#: spawner waits for it to end by itself while its recording grows, until it has not grown
#: for MONITOR_IDLE_WAIT_S (the monitor itself ends END_GRACE_S after its last progress, and
#: its exit, a final look at the writers of every topic, writes nothing new for a while),
#: and MONITOR_END_WAIT_S at most; how often it is looked at, and the wait on a host without
#: a monitor, [s].  The figures behind them are in docs/performance.md.
MONITOR_IDLE_WAIT_S = 30.0
MONITOR_END_WAIT_S = 600.0
END_POLL_S = 0.1
NO_MONITOR_WAIT_S = 1.0
#: How often the processes are looked at (and the status line redrawn) while the run goes, [s].
WATCH_PERIOD_S = 0.2
#: The spawner's record of node failures in the run directory.
SPAWN_FILE = 'spawn.json'
#: ``--restart-followers``: restarts of one follower process at most.
MAX_RESTARTS = 3
#: Lines of a dead node's log shown: an essential node's, a follower's or the injector's.
ESSENTIAL_LOG_LINES = 5
NODE_LOG_LINES = 3
#: A restarted follower process's name: ``<name>.restart<k>``.
RESTART_SUFFIX = '.restart'
#: What a restarted follower process gets after its command line: it writes into its run's
#: directory, where its predecessor's statistics may be (it is not refused for them).
RESTARTED = ['-p', 'restarted:=true']


def group_members(pgid: int) -> List[int]:
    """
    Return the PIDs of the live processes in process group ``pgid`` (zombies left out).

    A child's group outlives the child when something it started stays: a node a shell
    started by hand, or a node stuck in Fast DDS's teardown with the GIL held, whose Python
    signal handlers never run (it ignores SIGINT and SIGTERM).
    """
    members = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] != 'Z' and int(fields[2]) == pgid:
            members.append(int(stat.parent.name))
    return members


def _wait_group(proc: subprocess.Popen, deadline: float) -> None:
    """Wait until ``proc`` and every other member of its process group are gone, or deadline."""
    try:
        proc.wait(timeout=max(0.0, deadline - time.monotonic()))
    except subprocess.TimeoutExpired:
        return
    while group_members(proc.pid) and time.monotonic() < deadline:
        time.sleep(GROUP_POLL_S)


class ProcessGroup:
    """Children started in their own sessions (one process group each), stopped by group."""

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
            if proc.poll() is not None and not group_members(proc.pid):
                break
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            _wait_group(proc, time.monotonic() + grace)
        return proc.poll()

    def stop_all(self) -> None:
        """
        Stop every child: SIGINT to all, wait; SIGTERM to those left, wait; then SIGKILL.

        Each step signals all remaining children at once, so hung children cost one grace
        period together, not one each.
        """
        for sig, grace in ((signal.SIGINT, SIGINT_GRACE_S), (signal.SIGTERM, SIGTERM_GRACE_S),
                           (signal.SIGKILL, SIGKILL_WAIT_S)):
            left = [p for p in self.procs.values()
                    if p.poll() is None or group_members(p.pid)]
            if not left:
                return
            for proc in left:
                try:
                    os.killpg(proc.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            for proc in left:
                _wait_group(proc, deadline)

    def __enter__(self) -> 'ProcessGroup':
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def recording_size(out: Path) -> int:
    """Bytes the monitor has written so far: its trace and its bag's MCAP files."""
    total = 0
    for path in [Path(out) / TRACE_FILE, *(Path(out) / 'bag').glob('*.mcap')]:
        try:
            total += path.stat().st_size
        except OSError:
            pass
    return total


def await_monitor(monitor: Optional[subprocess.Popen], stop: Callable[[], bool],
                  out: Optional[Path] = None) -> None:
    """
    Let the last samples reach the monitor before everyone is stopped.

    The monitor ends by itself once the final record is complete (or
    :data:`~mas_sync_ros.nodes.lifecycle.END_GRACE_S` after its last progress once the leader's
    final sample is in); under load that came after a fixed 1 s wait, and 100 processes
    ended "early", their last record cut off.  Waits for that exit while the recording in
    ``out`` grows (:func:`recording_size`), until it has not grown for
    :data:`MONITOR_IDLE_WAIT_S`, at most :data:`MONITOR_END_WAIT_S`; without a monitor on
    this host, 1 s.
    """
    if monitor is None:
        time.sleep(NO_MONITOR_WAIT_S)
        return
    now = time.monotonic()
    deadline, idle_since = now + MONITOR_END_WAIT_S, now
    size = recording_size(out) if out is not None else 0
    while monitor.poll() is None and not stop():
        now = time.monotonic()
        if out is not None:
            grown = recording_size(out)
            if grown != size:
                size, idle_since = grown, now
        if now > deadline or now - idle_since > MONITOR_IDLE_WAIT_S:
            return
        time.sleep(END_POLL_S)


class SpawnRecord:
    """Node failures of a run, kept in ``run_dir/spawn.json`` (rewritten at each change)."""

    def __init__(self, out: Path, host: Dict[str, Any]) -> None:
        self.path = out / SPAWN_FILE
        self.failures: List[Dict[str, Any]] = []
        self.reasons: List[str] = []
        self.extra: Dict[str, Any] = {'host': host}
        self.save()

    def fail(self, name: str, role: str, status: int, wall_s: float, reason: str,
             restarted_as: Optional[str] = None) -> None:
        """Record one node's death and the degradation reason it gives."""
        self.failures.append({'node': name, 'role': role, 'status': status,
                              'wall_s': round(wall_s, 3), 'restarted_as': restarted_as})
        self.reasons.append(reason)
        self.save()

    def save(self) -> None:
        """Replace ``spawn.json`` at once."""
        data = {'node_failures': self.failures, 'degraded_reasons': self.reasons, **self.extra}
        replace_json(self.path, data)


#: What a run with ``--plant external`` waits for besides its own nodes.
EXTERNAL_WAIT = ('a plant on /agent_XX/joint_states and /agent_XX/effort_controller/commands '
                 '(your robots or simulator)')
#: What a run with ``--leader-plant external`` waits for besides its own nodes.
LEADER_EXTERNAL_WAIT = "the leader's plant on /leader/joint_states (your robot or simulator)"


def external_wait(config: RunConfig) -> str:
    """Return what a run waits for that the spawner does not start ('' when nothing)."""
    return ' and '.join(what for what, mode in ((EXTERNAL_WAIT, config.plant),
                                                (LEADER_EXTERNAL_WAIT, config.leader_plant))
                        if mode == 'external')


def base_name(name: str) -> str:
    """Return a process's name without its restart suffix (``agent_02.restart1``: agent_02)."""
    return name.split(RESTART_SUFFIX)[0]


def role(name: str) -> str:
    """``clock``, ``leader``, ``monitor``, ``fault_injector``, the server or ``follower``."""
    base = base_name(name)
    return base if base in ESSENTIAL_NODES + (INJECTOR_NODE,) else 'follower'


def log_tail(out: Path, name: str, lines: int = ESSENTIAL_LOG_LINES) -> str:
    """Return the last ``lines`` of a node's log, indented, for a message (empty if none)."""
    try:
        log = (out / 'logs' / f'{name}.log').read_text(errors='replace').strip().splitlines()
    except OSError:
        return ''
    return '\n  ' + '\n  '.join(log[-lines:]) if log else ''


def host_record(config: RunConfig) -> Dict[str, Any]:
    """Return what ``spawn.json`` says of this host's part of the run."""
    network = config.network
    return {'nodes': config.nodes.describe(config.n_agents), 'domain_id': config.domain_id,
            'seed': config.seed, 'run_id': config.run_id or None,
            'run_key': key_fingerprint(config),
            'interface': network.interface or LOOPBACK_ADDRESS, 'peers': list(network.peers),
            'discovery': network.discovery}


class Supervisor:
    """The processes of one host's part of a run while it goes: started, watched, restarted."""

    def __init__(self, config: RunConfig, group: ProcessGroup, record: SpawnRecord,
                 env: Dict[str, str]) -> None:
        self.config = config
        self.group = group
        self.record = record
        self.env = env
        self.started = time.monotonic()
        self.commands: Dict[str, List[str]] = {}
        self.restarts: Dict[str, int] = {}
        self.watched: Dict[str, subprocess.Popen] = {}

    def start_all(self) -> None:
        """Start the discovery server (if this host runs it), then every node, in order."""
        config = self.config
        if config.network.discovery == DISCOVERY_SERVER and config.nodes.infra:
            self._start_server()
        for name, argv in node_commands(config):
            self.group.start(name, argv, self.env)
            self.commands[name] = argv
        self.watched = {n: p for n, p in self.group.procs.items() if n != 'clock'}

    def _start_server(self) -> None:
        # First, so that the others find it at their first announcement; stopped with the
        # others by ProcessGroup, whatever ends the run.
        config = self.config
        server = self.group.start(
            DISCOVERY_SERVER_NODE, [str(executable(config.prefix, DISCOVERY_SERVER_NODE))],
            package_environment(config.prefix, server_environment(
                config.domain_id, config.out / 'dds', interface=config.network.interface)))
        try:  # before it starts its threads, which inherit it
            os.setpriority(os.PRIO_PROCESS, server.pid, DISCOVERY_SERVER_NICE)
        except OSError:
            print('[spawn] the discovery server runs at the normal priority (raising it needs '
                  'root)', flush=True)

    def announce(self) -> None:
        """Print what was started, where, and how ros2 tools join the run."""
        config, out = self.config, self.config.out
        print(f'[spawn] {len(self.group.procs)} processes on ROS_DOMAIN_ID={config.domain_id} '
              f'({config.network.describe(config.domain_id)}), logs in {out / "logs"}; '
              + (f'run id {config.run_id}' if config.run_id else 'no run id (the check is '
                 'off: give every host the same --run-id)')
              + (f', run key {key_fingerprint(config)} ({config.run_key_file})'
                 if config.run_key_file else ', no run key'), flush=True)
        if config.network.discovery == DISCOVERY_SERVER:
            print(f'[spawn] ros2 tools see this run as super clients: '
                  f'FASTRTPS_DEFAULT_PROFILES_FILE={out / "dds" / SUPER_CLIENT_PROFILE_FILE}'
                  f' ROS_DOMAIN_ID={config.domain_id}', flush=True)
        if external_wait(config):
            print(f'[spawn] an external plant: the run starts once it has matched '
                  f'{external_wait(config)} (a node that has not logs '
                  "'waiting for matches' with the topics)", flush=True)
        if not config.nodes.everything:
            print(f'[spawn] this host runs {", ".join(config.nodes.describe(config.n_agents))}'
                  ' of the run', flush=True)

    def watch(self, interrupted: Callable[[], bool]) -> Ending:
        """Watch the processes until the run ends; return how it ended."""
        clock = self.group.procs.get('clock')
        failed = None
        while not interrupted():
            if clock is None:
                if not self.watched:
                    print('[spawn] every process of this host has exited', flush=True)
                    break
            elif clock.poll() == 0:
                break
            elif clock.poll() is not None:
                print(f'[spawn] clock exited with status {clock.poll()} (the run cannot go on '
                      f'without it):{log_tail(self.config.out, "clock")}', file=sys.stderr,
                      flush=True)
                failed = 'clock'
                break
            failed = self._look()
            if failed:
                break
            if (self.config.duration is not None
                    and time.monotonic() - self.started > self.config.duration):
                print('[spawn] duration reached', flush=True)
                break
            time.sleep(WATCH_PERIOD_S)
            # The live status line (mas_sync_ros/spawner/statusline.py).
            show_status(self.config.out, external_wait(self.config))
        end_status(self.config.out)
        clock_status = None if clock is None else clock.poll()
        if failed is None and not interrupted():
            failed = self._look()  # a node the run needs that died as the clock ended
        if failed is None:
            # A run that lost a node it needs has no final record to wait for (and an
            # external plant's states would keep the recording growing): it is stopped now,
            # the monitor saving what it has.
            await_monitor(self.group.procs.get(MONITOR_NODE), interrupted, self.config.out)
        # A signal while the monitor ends still interrupts the run.
        return Ending(bool(interrupted()), failed, clock_status)

    def _look(self) -> Optional[str]:
        """Handle the processes that exited since the last look; the one that ends the run."""
        for name, proc in list(self.watched.items()):
            status = proc.poll()
            if status is None:
                continue
            del self.watched[name]
            if status == 0:
                continue  # it ended its part of the run by itself (nodes' RunEnd)
            if role(name) in ESSENTIAL_NODES or status == NODE_EXIT_CONFIG:
                why = ('refused its configuration' if status == NODE_EXIT_CONFIG
                       else 'died: the run cannot go on without it')
                print(f'[spawn] {name} exited with status {status} ({why}):'
                      f'{log_tail(self.config.out, name)}', file=sys.stderr, flush=True)
                return name
            if role(name) == INJECTOR_NODE:
                self._injector_died(name, status)
            else:
                self._follower_died(name, status)
        return None

    def _injector_died(self, name: str, status: int) -> None:
        wall = time.monotonic() - self.started
        print(f'[spawn] {name} exited with status {status} at {wall:.1f} s: the links stay '
              'frozen in their last state; the run goes on, degraded'
              f'{log_tail(self.config.out, name, NODE_LOG_LINES)}', file=sys.stderr,
              flush=True)
        self.record.fail(name, INJECTOR_NODE, status, wall, f'fault injector died at '
                         f'{wall:.1f} s wall (status {status}): links frozen')

    def _follower_died(self, name: str, status: int) -> None:
        wall, base = time.monotonic() - self.started, base_name(name)
        again = None
        if self.config.restart_followers and self.restarts.get(base, 0) < MAX_RESTARTS:
            self.restarts[base] = self.restarts.get(base, 0) + 1
            again = f'{base}{RESTART_SUFFIX}{self.restarts[base]}'
            # It writes into this run's directory, where its predecessor's statistics may be.
            self.watched[again] = self.group.start(again, self.commands[base] + RESTARTED,
                                                   self.env)
        print(f'[spawn] {name} exited with status {status} at {wall:.1f} s: the run goes on '
              'without it' + (f'; restarted as {again}' if again else '')
              + log_tail(self.config.out, name, NODE_LOG_LINES), file=sys.stderr, flush=True)
        self.record.fail(name, 'follower', status, wall, f'follower process {base} died at '
                         f'{wall:.1f} s wall (status {status})'
                         + (', restarted' if again else ''), again)


def with_run_id(config: RunConfig) -> RunConfig:
    """
    Return ``config`` with its run directory resolved and, for a whole run, a run id.

    The run's identity is in every message (ros/headers.py): drawn here for a whole run;
    every host of a split run is given the same one (``--run-id``), or the check is off.
    """
    run_id = config.run_id or (new_run_id() if config.nodes.everything else '')
    return dataclasses.replace(config, out=config.out.resolve(), run_id=run_id)


def with_run_key(config: RunConfig) -> RunConfig:
    """
    Return ``config`` with its key file: the one given, or for a whole run a new one.

    The new key is ``OUT/run.key`` (mode 0600, 32 random bytes; a key file an earlier run
    left there is replaced): every node of the run is given its path, never its bytes.  A
    split run's hosts are given the same file (``--run-key``), or the run has no key.
    """
    if config.run_key_file or not (config.make_run_key and config.nodes.everything):
        return config
    path = config.out / RUN_KEY_FILE
    path.unlink(missing_ok=True)
    write_run_key(path)
    return dataclasses.replace(config, run_key_file=str(path))


def key_fingerprint(config: RunConfig) -> Optional[str]:
    """Return the fingerprint of the run's key (None: no key)."""
    return load_run_key(config.run_key_file).fingerprint if config.run_key_file else None


def run(config: RunConfig) -> int:
    """Fill the gain design cache (:func:`~.plan.warm_design_cache`), then :func:`supervise`."""
    warm_design_cache(config)
    return supervise(config)


def supervise(config: RunConfig) -> int:
    """
    Start every node, wait for the clock to reach the horizon (or ``duration``), stop all.

    The gain design cache must be warm (:func:`run` fills it).  With ``config.nodes`` this
    host starts only that part of the run, on ``config.network``.  A host without the clock
    cannot see the run's end: it stops at ``duration``, on SIGINT / SIGTERM (status
    :data:`~mas_sync_ros.core.codes.EXIT_INTERRUPTED`), or when every process it started has
    exited; a host without the monitor judges only its own processes (EXIT_DEGRADED when a
    follower process died).

    A follower process that dies (any status but a refused configuration, 2) is a node
    failure the run rides out: the clock skips it, the monitor marks its records missing;
    with ``restart_followers`` it is started again with the same command line (at most
    :data:`MAX_RESTARTS` times) and rejoins at the clock's tick.  The injector's death
    freezes the links; the run goes on.  Both make the run degraded.  The death of the
    clock, the leader or the monitor, or a node refusing its configuration, ends the run.
    A lockstep run's records are compared with the sampled simulation of its links
    (:func:`~mas_sync_ros.spawner.verdict.check_reference`): a difference makes it degraded.

    Returns EXIT_OK, EXIT_FAILED, EXIT_DEGRADED (last line ``[spawn] DEGRADED: <reasons>``)
    or EXIT_INTERRUPTED (:func:`~mas_sync_ros.spawner.verdict.exit_verdict`).
    """
    config = with_run_id(config)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    config = with_run_key(config)
    byte_compile(config.prefix)
    network = config.network
    env = node_environment(package_environment(config.prefix, dds_environment(
        config.domain_id, out / 'dds', interface=network.interface, peers=network.peers,
        peer_participants=network.peer_participants, discovery=network.discovery)))
    interrupted: List[int] = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    record = SpawnRecord(out, host_record(config))
    try:
        with ProcessGroup(out / 'logs') as group:
            supervisor = Supervisor(config, group, record, env)
            supervisor.start_all()
            supervisor.announce()
            ending = supervisor.watch(lambda: bool(interrupted))
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    print(f'[spawn] stopped after {time.monotonic() - supervisor.started:.1f} s; run '
          f'directory {out}', flush=True)
    return judge(config, ending, record)


def judge(config: RunConfig, ending: Ending, record: SpawnRecord) -> int:
    """Decide the run's exit status, write it into spawn.json and summary.json, print it."""
    monitor_reasons = reference = None
    if ending.reached_end and config.nodes.infra:
        if config.mode == 'lockstep':
            # Equal to what the core computes for the same links, or degraded with the reason.
            reference = check_reference(config.out, node_scenario(config), config.seed)
        if config.plant != 'internal' or config.leader_plant != 'internal':
            merge_plant_statistics(config.out)
        monitor_reasons = summary_reasons(config.out)
    status, reasons = exit_verdict(ending, record.reasons, monitor_reasons)
    record.extra.update({'exit_status': status, 'degraded': status == EXIT_DEGRADED,
                         'verdict_reasons': reasons if status != EXIT_OK else []})
    record.save()
    verdict = verdict_record(status, reasons, reference)
    summary = None
    if status in (EXIT_OK, EXIT_DEGRADED) and config.nodes.infra:
        summary = merge_into_summary(config.out, reasons, record.failures, verdict)
    # The last line of every run: what it is (a host without the monitor judges its own).
    print(verdict_line(verdict, (summary or {}).get('lateness'), config.nodes.infra),
          flush=True)
    return status
