"""
Start a distributed run: clock, leader, fault injector, monitor and N followers.

Each node is its own process, started as ``ros2 run mas_sync_ros <node>`` starts it: the
installed executable ``<prefix>/lib/mas_sync_ros/<node>`` with ``--ros-args``, in the
environment that sourcing the install prefix gives, plus the loopback-only DDS environment
of :mod:`mas_sync_ros.dds`.  Every child gets its own process group and is stopped by PID
(SIGINT, then SIGTERM, then SIGKILL) when the run ends, fails or is interrupted.

    python -m mas_sync_ros.spawn --prefix install --agents 30 --out runs/demo

A run can be split over several hosts: each host's spawner starts only the part ``--nodes``
names (``infra`` = clock, leader, fault injector, monitor; ``agents:A-B`` = followers A..B),
all with the same scenario, seed, mode, horizon and ``--domain-id``, on the network that
``--interface`` and ``--peers`` name (:func:`mas_sync_ros.dds.profile_xml`).  The host with
the clock ends when the clock reaches the horizon; a host without it ends at ``--duration``,
on SIGINT / SIGTERM, or when all its processes have exited.

    # host A (10.0.0.1): infrastructure           host B (10.0.0.2): followers 1..15
    ... --nodes infra --domain-id 42 --seed 1 --interface 10.0.0.1 --peers 10.0.0.2
    ... --nodes agents:1-15 --domain-id 42 --seed 1 --interface 10.0.0.2 --peers 10.0.0.1
"""

from __future__ import annotations

import argparse
import compileall
import json
import math
import os
from pathlib import Path
import secrets
import signal
import socket
import subprocess
import sys
import time
from typing import Any, Callable, Dict, List, NamedTuple, Optional, Sequence, Tuple

import yaml

from .core.control import PROTOCOLS
from .core.errors import ScenarioError
from .core.metrics import degradation, REALTIME_LATE_FRACTION_LIMIT, reference_reason
from .core.reference import reference_check
from .core.runconfig import check_run_id, MAX_SEED, REALTIME_MAX_DELAY_TICKS, scenario_sets
from .core.scenario import (load_scenario, MAX_AGENTS, MAX_DELAY_TICKS_LIMIT, MAX_HORIZON_S,
                            Scenario)
from .core.tracefile import SUMMARY_FILE, TRACE_FILE
from .dds import (dds_environment, DEFAULT_PEER_PARTICIPANTS, DISCOVERY_MODES,
                  DISCOVERY_SERVER, discovery_server_port, DISCOVERY_SIMPLE, DOMAIN_ID_RANGE,
                  ipv4_address, MAX_PEER_PARTICIPANTS, parse_peers, server_environment,
                  SUPER_CLIENT_PROFILE_FILE)
from .ros.live import DEFAULT_ADDRESS as LIVE_ADDRESS, DEFAULT_PORT as LIVE_PORT, LAYOUT_FILE
from .status import done as end_status, show as show_status
from .usage import EXIT_USAGE, OneLineParser

PACKAGE = 'mas_sync_ros'
#: Grace periods when stopping children, [s].
SIGINT_GRACE_S = 5.0
SIGTERM_GRACE_S = 3.0
SIGKILL_WAIT_S = 5.0

#: Exit statuses of :func:`run` and :func:`main`.
EXIT_OK = 0
#: A node the run needs (clock, leader, monitor) died, or a node refused its configuration.
EXIT_FAILED = 1
#: The run reached its end but its results are incomplete or suspect (see ``DEGRADED``).
EXIT_DEGRADED = 3
EXIT_INTERRUPTED = 130
#: Exit status of a node that refused its parameters or scenario (nodes/common.py): never a
#: node failure to ride out or restart.
NODE_EXIT_CONFIG = 2
#: The process of the run's discovery server (``--discovery server``), started first.
DISCOVERY_SERVER_NODE = 'discovery_server'
#: Scheduling priority of the discovery server process (``nice``; lower runs first), when
#: this user may raise it (root).  Measured: at 100 processes on 2 cores, the server at the
#: same priority as the rest got its 1/100 of the CPU, its receive queue filled (7.9 MB) while
#: its routine matched endpoints, and no node had matched its peers 240 s after the start.
DISCOVERY_SERVER_NICE = -10
#: Nodes whose death ends the run (without the server no process could join or rejoin).
ESSENTIAL_NODES = ('clock', 'leader', 'monitor', DISCOVERY_SERVER_NODE)
INJECTOR_NODE = 'fault_injector'
MONITOR_NODE = 'monitor'
#: After the clock's end the monitor may still be working off what its readers hold (at
#: 1000 agents on 2 cores it had 0.15 of 2 s recorded when the clock was done): the spawner
#: waits for it to end by itself while its recording grows, until it has not grown for
#: MONITOR_IDLE_WAIT_S (the monitor itself ends END_GRACE_S after its last progress; its
#: exit then writes nothing new for a while: its final look at the writers of 3000 topics
#: took 8.5 s at 1000 agents), and MONITOR_END_WAIT_S at most; how often it is looked at,
#: and the wait on a host without a monitor, [s].
MONITOR_IDLE_WAIT_S = 30.0
MONITOR_END_WAIT_S = 600.0
END_POLL_S = 0.1
NO_MONITOR_WAIT_S = 1.0
#: What ``--nodes infra`` starts: the nodes of a run that are not followers.
INFRA_NODES = ('clock', 'monitor', 'fault_injector', 'leader')
#: The spawner's record of node failures in the run directory.
SPAWN_FILE = 'spawn.json'
#: The scenario with the run's ``--set`` overrides, in the run directory (the nodes read it).
SCENARIO_FILE = 'scenario.yaml'
#: ``--restart-followers``: restarts of one follower process at most.
MAX_RESTARTS = 3
#: Ranges the command line accepts (those of the nodes' parameters, nodes/common.py).
REAL_TIME_FACTOR_RANGE = (1e-3, 1e3)


def package_environment(prefix: Path, base: Dict[str, str]) -> Dict[str, str]:
    """Return what sourcing ``prefix/setup.bash`` gives an ament_python package, without bash."""
    env = dict(base)
    prefix = prefix.resolve()
    site = site_packages(prefix)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (str(site), env.get('PYTHONPATH')) if p)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix / PACKAGE), env.get('AMENT_PREFIX_PATH')) if p)
    return env


#: Environment of every node process besides DDS and the package: numpy's OpenBLAS with one
#: thread (the nodes multiply 4 x 4 matrices; a second BLAS thread per process cost 0.5 MB
#: resident and one more thread to schedule, 100 processes on 2 cores).
NODE_ENVIRONMENT = {'OPENBLAS_NUM_THREADS': '1'}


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


#: Sources whose change makes :func:`ensure_built` rebuild (relative to the repository).
BUILD_INPUTS = (PACKAGE, 'config', 'setup.py', 'setup.cfg', 'package.xml')


def _build_inputs(repo: Path):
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


class NodeSelection(NamedTuple):
    """The part of a run one host starts: the infrastructure and/or ranges of followers."""

    infra: bool
    #: Inclusive ``(first, last)`` agent ids, sorted, disjoint; None: every agent.
    agents: Optional[Tuple[Tuple[int, int], ...]]

    @property
    def everything(self) -> bool:
        """Return whether this is the whole run (``--nodes all``)."""
        return self.infra and self.agents is None

    def agent_ids(self, n_agents: int) -> List[int]:
        """Return the follower ids selected, in order."""
        return [i for first, last in self.ranges(n_agents) for i in range(first, last + 1)]

    def ranges(self, n_agents: int) -> List[Tuple[int, int]]:
        """Return the agent ranges, with ``all`` resolved to ``1..n_agents``."""
        return [(1, n_agents)] if self.agents is None else list(self.agents)


#: The whole run on one host.
ALL_NODES = NodeSelection(True, None)


def parse_nodes(text: str, n_agents: int) -> NodeSelection:
    """
    Parse ``--nodes``: ``all``, ``infra``, ``agents:A-B`` (or ``agents:A``), comma-joined.

    Raises ValueError with one line naming the wrong part: an unknown part, an agent outside
    ``1..n_agents``, an empty or overlapping range, nothing selected.
    """
    infra, ranges = False, []
    parts = [p.strip() for p in text.split(',')]
    if not text.strip() or '' in parts:
        raise ValueError(f'--nodes: {text!r}: give all, infra, agents:A-B or a comma-joined '
                         'list of them')
    for part in parts:
        if part == 'all':
            if len(parts) > 1:
                raise ValueError('--nodes: all cannot be combined with other parts')
            return ALL_NODES
        if part == 'infra':
            infra = True
            continue
        kind, _, span = part.partition(':')
        first, _, last = span.partition('-')
        try:
            if kind != 'agents':
                raise ValueError
            a, b = int(first), int(last or first)
        except ValueError:
            raise ValueError(f'--nodes: {part!r} is not infra or agents:A-B') from None
        if not 1 <= a <= b <= n_agents:
            raise ValueError(f'--nodes: {part!r}: the scenario has agents 1..{n_agents}; give '
                             'A <= B within them')
        ranges.append((a, b))
    ranges.sort()
    for (a0, b0), (a1, b1) in zip(ranges, ranges[1:]):
        if a1 <= b0:
            raise ValueError(f'--nodes: agents {a0}-{b0} and {a1}-{b1} overlap')
    return NodeSelection(infra, tuple(ranges))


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
    :data:`~mas_sync_ros.nodes.common.END_GRACE_S` after its last progress once the leader's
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


def node_commands(prefix: Path, scenario: str, n_agents: int, seed: int, mode: str,
                  out: Path, extra: Sequence[str] = (), per_process: int = 1,
                  nodes: NodeSelection = ALL_NODES,
                  monitor_extra: Sequence[str] = ()) -> List[tuple]:
    """
    ``(name, argv)`` of the nodes of a run, in start order: all, or those ``nodes`` selects.

    ``monitor_extra``: arguments for the monitor only (its live view's port and address).

    Followers are grouped ``per_process`` at a time within each selected range (a range
    ``2-3`` at 10 per process is one process of agents 2..3).
    """
    # Every node gets the same run parameters: the mode-dependent defaults (the leader's lead,
    # the followers' lag and input delay) follow ``mode`` in each node (core/runconfig.py).
    common = ['-p', f'scenario:={scenario}', '-p', f'seed:={seed}', '-p', f'mode:={mode}',
              *extra]
    cmds = [] if not nodes.infra else [
        ('clock', [str(executable(prefix, 'clock')), '--ros-args', *common]),
        ('monitor', [str(executable(prefix, 'monitor')), '--ros-args', '-p',
                     f'run_dir:={out}', '-p', f'mode_label:=distributed-{mode}', *common,
                     *monitor_extra]),
        ('fault_injector', [str(executable(prefix, 'fault_injector')), '--ros-args', '-p',
                            f'run_dir:={out}', *common]),
        ('leader', [str(executable(prefix, 'leader')), '--ros-args', *common]),
    ]
    if per_process > 1:
        for low, high in nodes.ranges(n_agents):
            for first in range(low, high + 1, per_process):
                last = min(first + per_process - 1, high)
                cmds.append((f'agents_{first:03d}_{last:03d}', [
                    str(executable(prefix, 'follower_group')), '--ros-args', '-p',
                    f'first_agent:={first}', '-p', f'last_agent:={last}', '-p',
                    f'run_dir:={out}', *common]))
        return cmds
    for i in nodes.agent_ids(n_agents):
        cmds.append((f'agent_{i:02d}', [str(executable(prefix, 'follower')), '--ros-args',
                                        '-r', f'__ns:=/agent_{i:02d}', '-p', f'agent_id:={i}',
                                        '-p', f'run_dir:={out}', *common]))
    return cmds


class Network(NamedTuple):
    """The network this host's DDS may use (:func:`mas_sync_ros.dds.profile_xml`)."""

    #: The one local IPv4 address whitelisted; None: 127.0.0.1 (loopback only).
    interface: Optional[str] = None
    #: Other hosts' addresses for unicast discovery; empty: multicast on ``interface``.
    peers: Tuple[str, ...] = ()
    #: ``maxInitialPeersRange``: participant ids probed at each peer.
    peer_participants: int = DEFAULT_PEER_PARTICIPANTS
    #: ``simple`` or ``server`` (:data:`mas_sync_ros.dds.DISCOVERY_MODES`).
    discovery: str = DISCOVERY_SIMPLE

    def describe(self, domain_id: int = 0) -> str:
        """Return one line for the log: which interface, which discovery."""
        if self.discovery == DISCOVERY_SERVER:
            servers = ','.join(dict.fromkeys([self.interface or '127.0.0.1', *self.peers]))
            return (f'interface {self.interface or "127.0.0.1"} only, discovery server at '
                    f'{servers} port {discovery_server_port(domain_id)}')
        if self.interface is None and not self.peers:
            return 'loopback only (127.0.0.1)'
        where = f'interface {self.interface or "127.0.0.1"} only'
        if not self.peers:
            return f'{where}, multicast discovery'
        return (f'{where}, unicast discovery to {",".join(self.peers)} (and itself), '
                f'{self.peer_participants} participants per host')


#: The default: every socket on 127.0.0.1.
LOOPBACK = Network()
#: ``--discovery`` when not given.
DEFAULT_DISCOVERY = DISCOVERY_SIMPLE


def local_address_error(address: str, what: str = '--interface') -> Optional[str]:
    """Return why ``address`` cannot be used on this host (not one of its own), or None."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind((address, 0))
    except OSError as exc:
        return (f'{what}: {address} is not an address of this host ({exc.strerror}); '
                'give one that `ip -4 addr` lists')
    return None


def parameter_overrides(extra: Sequence[str]) -> Dict[str, str]:
    """Return the ``-p name:=value`` pairs of an argument list as a dict."""
    pairs = {}
    for flag, arg in zip(extra, list(extra)[1:]):
        if flag == '-p' and ':=' in arg:
            name, value = arg.split(':=', 1)
            pairs[name] = value
    return pairs


#: Random bytes of a run id the spawner draws (hex: twice as many characters).
RUN_ID_BYTES = 8
#: First character of a drawn run id: a letter, as :func:`~.core.runconfig.check_run_id` wants.
RUN_ID_PREFIX = 'r'


def new_run_id() -> str:
    """
    Draw a run id: ``r`` and :data:`RUN_ID_BYTES` random bytes as hex (the nodes' ``run_id``).

    The letter keeps the id a string when a node reads it from ``-p run_id:=...`` (hex digits
    alone, ``5715286841443482``, are an integer there: the clock refused its parameter).
    """
    return RUN_ID_PREFIX + secrets.token_hex(RUN_ID_BYTES)


def warm_design_cache(scenario: str, mode: str, extra: Sequence[str] = ()) -> None:
    """
    Fill the gain design cache for the scenario exactly as the nodes will load it.

    Every follower then reads its design from the cache and none imports scipy.  Raises
    ScenarioError or ValueError for a scenario whose design fails.
    """
    from .core.design import CACHE_ENV, cache_dir, warm_cache
    os.environ.setdefault(CACHE_ENV, str(cache_dir()))
    warm_cache(node_scenario(scenario, extra, mode))


def node_scenario(scenario: str, extra: Sequence[str] = (), mode: str = 'lockstep') -> Scenario:
    """Return the scenario as the nodes of a run load it (``extra``: their ``-p`` pairs)."""
    given = parameter_overrides(extra)
    return load_scenario(scenario, scenario_sets(given, mode) + ['mode=sampled'])


def check_reference(out: Path, scenario: str, seed: int,
                    extra: Sequence[str] = ()) -> Optional[Dict[str, Any]]:
    """
    Compare a lockstep run with the sampled simulation of its links; put it in the summary.

    :func:`~mas_sync_ros.core.reference.reference_check` of ``out`` as its nodes loaded the
    scenario, stored as ``reference_check`` in ``out/summary.json`` (a difference, or a
    check that could not be made, is then a degradation reason).  Returns the check, None
    for a run without a summary (:func:`run_verdict` says so).
    """
    path = Path(out) / SUMMARY_FILE
    try:
        summary = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return None
    started = time.monotonic()
    try:
        check = reference_check(out, node_scenario(scenario, extra), seed)
    except ValueError as exc:  # ScenarioError included
        check = {'equal': False, 'error': str(exc)}
    check['wall_time_s'] = round(time.monotonic() - started, 3)
    summary['reference_check'] = check
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(path)
    if check['equal']:
        print(f'[spawn] equal to the sampled simulation of its links: largest difference '
              f'{check["max_difference"]:.3g} over {check["agent_records"]} agent-records '
              f'({check["wall_time_s"]:.1f} s to check)', flush=True)
    else:
        print(f'[spawn] {reference_reason(check)}', file=sys.stderr, flush=True)
    return check


def write_scenario(sc: Scenario, out: Path) -> Path:
    """
    Write the scenario ``sc`` (as loaded, overrides applied) to ``out/scenario.yaml``.

    The file keeps the scenario's name, so the run reports the same one; loaded again it
    gives the same scenario (``mas-sync simulate OUT/scenario.yaml`` reproduces the run).
    """
    data = {**sc.raw, 'name': sc.name}
    links = data.get('links')
    if isinstance(links, dict) and 'file' in links and not sc.source.startswith('packaged:'):
        # A link schedule named relative to the scenario file stays the same file.
        data['links'] = {**links, 'file': str((Path(sc.source).parent / str(links['file']))
                                              .resolve())}
    out.mkdir(parents=True, exist_ok=True)
    path = (out / SCENARIO_FILE).resolve()
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_verdict(out: Path, spawn_reasons: Sequence[str] = ()) -> Tuple[int, List[str]]:
    """
    Return the exit status and the degradation reasons of a run that reached its end.

    From ``out/summary.json`` (:func:`~mas_sync_ros.core.metrics.degradation`, recomputed so
    that a monitor of an older install is judged the same) and the spawner's own reasons
    (dead followers, a dead injector).  A run without a summary recorded nothing.
    """
    path = Path(out) / SUMMARY_FILE
    try:
        summary = json.loads(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        reasons = [f'no {SUMMARY_FILE}: the monitor recorded nothing']
    except ValueError:
        reasons = [f'{SUMMARY_FILE} is not valid JSON']
    else:
        reasons = degradation(summary)[1]
    reasons = reasons + list(spawn_reasons)
    return (EXIT_DEGRADED if reasons else EXIT_OK), reasons


def _merge_into_summary(out: Path, reasons: List[str], failures: List[dict]) -> None:
    """Put the final verdict (the monitor's reasons and the spawner's) into summary.json."""
    path = Path(out) / SUMMARY_FILE
    try:
        summary = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return
    summary.update(degraded=bool(reasons), degraded_reasons=list(reasons),
                   node_failures=failures)
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(summary, indent=1))
    tmp.replace(path)


class _SpawnRecord:
    """Node failures of a run, kept in ``run_dir/spawn.json`` (rewritten at each change)."""

    def __init__(self, out: Path) -> None:
        self.path = out / SPAWN_FILE
        self.failures: List[Dict[str, Any]] = []
        self.reasons: List[str] = []
        self.extra: Dict[str, Any] = {}
        self.save()

    def fail(self, name: str, role: str, status: int, wall_s: float, reason: str,
             restarted_as: Optional[str] = None) -> None:
        self.failures.append({'node': name, 'role': role, 'status': status,
                              'wall_s': round(wall_s, 3), 'restarted_as': restarted_as})
        self.reasons.append(reason)
        self.save()

    def save(self) -> None:
        data = {'node_failures': self.failures, 'degraded_reasons': self.reasons, **self.extra}
        tmp = self.path.with_suffix('.json.tmp')
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(self.path)


def _role(name: str) -> str:
    """``clock``, ``leader``, ``monitor``, ``fault_injector`` or ``follower``."""
    base = name.split('.restart')[0]
    return base if base in ESSENTIAL_NODES + (INJECTOR_NODE,) else 'follower'


def _log_tail(out: Path, name: str, lines: int = 5) -> str:
    try:
        log = (out / 'logs' / f'{name}.log').read_text(errors='replace').strip().splitlines()
    except OSError:
        return ''
    return '\n  ' + '\n  '.join(log[-lines:]) if log else ''


def run(prefix: Path, scenario: str, n_agents: int, seed: int, mode: str, out: Path,
        duration: Optional[float], domain_id: int, extra: Sequence[str] = (),
        per_process: int = 1, restart_followers: bool = False,
        nodes: NodeSelection = ALL_NODES, network: Network = LOOPBACK,
        monitor_extra: Sequence[str] = ()) -> int:
    """
    Start every node, wait for the clock to reach the horizon (or ``duration``), stop all.

    With ``nodes`` this host starts only that part of the run, on ``network``.  A host
    without the clock cannot see the run's end: it stops at ``duration``, on SIGINT /
    SIGTERM (status :data:`EXIT_INTERRUPTED`), or when every process it started has exited;
    a host without the monitor judges only its own processes (:data:`EXIT_DEGRADED` when a
    follower process died).

    A follower process that dies (any status but a refused configuration, 2) is a node
    failure the run rides out: the clock skips it, the monitor marks its records missing;
    with ``restart_followers`` it is started again with the same command line (at most
    :data:`MAX_RESTARTS` times) and rejoins at the clock's tick.  The injector's death
    freezes the links; the run goes on.  Both make the run degraded.  The death of the
    clock, the leader or the monitor, or a node refusing its configuration, ends the run.
    A lockstep run's records are compared with the sampled simulation of its links
    (:func:`check_reference`): a difference makes it degraded.

    Returns :data:`EXIT_OK`, :data:`EXIT_FAILED`, :data:`EXIT_DEGRADED` (last line
    ``[spawn] DEGRADED: <reasons>``) or :data:`EXIT_INTERRUPTED`.
    """
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    warm_design_cache(scenario, mode, extra)
    # The run's identity, in every message (ros/interfaces.py): drawn here for a whole run;
    # every host of a split run is given the same one (--run-id), or the check is off.
    run_id = parameter_overrides(extra).get('run_id', '')
    if not run_id and nodes.everything:
        run_id = new_run_id()
        extra = [*extra, '-p', f'run_id:={run_id}']
    byte_compile(prefix)
    env = node_environment(package_environment(prefix, dds_environment(
        domain_id, out / 'dds', interface=network.interface, peers=network.peers,
        peer_participants=network.peer_participants, discovery=network.discovery)))
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    record = _SpawnRecord(out)
    host = {'nodes': list(INFRA_NODES if nodes.infra else []) + [
                f'agents:{a}' if a == b else f'agents:{a}-{b}' for a, b in nodes.ranges(n_agents)],
            'domain_id': domain_id, 'seed': seed, 'run_id': run_id or None,
            'interface': network.interface or '127.0.0.1', 'peers': list(network.peers),
            'discovery': network.discovery}
    record.extra = {'host': host}
    record.save()
    failed = None
    code = None
    try:
        with ProcessGroup(out / 'logs') as group:
            commands = {}
            if network.discovery == DISCOVERY_SERVER and nodes.infra:
                # First, so that the others find it at their first announcement; stopped with
                # the others by ProcessGroup, whatever ends the run.
                server = group.start(DISCOVERY_SERVER_NODE,
                                     [str(executable(prefix, DISCOVERY_SERVER_NODE))],
                                     package_environment(prefix, server_environment(
                                         domain_id, out / 'dds', interface=network.interface)))
                try:  # before it starts its threads, which inherit it
                    os.setpriority(os.PRIO_PROCESS, server.pid, DISCOVERY_SERVER_NICE)
                except OSError:
                    print('[spawn] the discovery server runs at the normal priority (raising '
                          'it needs root)', flush=True)
            for name, argv in node_commands(prefix, scenario, n_agents, seed, mode, out, extra,
                                            per_process, nodes, monitor_extra):
                group.start(name, argv, env)
                commands[name] = argv
            print(f'[spawn] {len(group.procs)} processes on ROS_DOMAIN_ID={domain_id} '
                  f'({network.describe(domain_id)}), logs in {out / "logs"}; '
                  + (f'run id {run_id}' if run_id else 'no run id (the check is off: give '
                     'every host the same --run-id)'), flush=True)
            if network.discovery == DISCOVERY_SERVER:
                print(f'[spawn] ros2 tools see this run as super clients: '
                      f'FASTRTPS_DEFAULT_PROFILES_FILE={out / "dds" / SUPER_CLIENT_PROFILE_FILE}'
                      f' ROS_DOMAIN_ID={domain_id}', flush=True)
            if not nodes.everything:
                print(f'[spawn] this host runs {", ".join(host["nodes"])} of the run',
                      flush=True)
            clock = group.procs.get('clock')
            watched = {n: proc for n, proc in group.procs.items() if n != 'clock'}
            restarts: Dict[str, int] = {}
            while not interrupted:
                if clock is None:
                    if not watched:
                        print('[spawn] every process of this host has exited', flush=True)
                        break
                elif clock.poll() == 0:
                    break
                elif clock.poll() is not None:
                    print(f'[spawn] clock exited with status {clock.poll()} (the run cannot go '
                          f'on without it):{_log_tail(out, "clock")}', file=sys.stderr,
                          flush=True)
                    failed = 'clock'
                    break
                for name, proc in list(watched.items()):
                    status = proc.poll()
                    if status is None:
                        continue
                    del watched[name]
                    if status == 0:
                        continue  # it ended its part of the run by itself (nodes' RunEnd)
                    role, wall = _role(name), time.monotonic() - started
                    if role in ESSENTIAL_NODES or status == NODE_EXIT_CONFIG:
                        why = ('refused its configuration' if status == NODE_EXIT_CONFIG
                               else 'died: the run cannot go on without it')
                        print(f'[spawn] {name} exited with status {status} ({why}):'
                              f'{_log_tail(out, name)}', file=sys.stderr, flush=True)
                        failed = name
                        break
                    if role == INJECTOR_NODE:
                        print(f'[spawn] {name} exited with status {status} at {wall:.1f} s: '
                              'the links stay frozen in their last state; the run goes on, '
                              f'degraded{_log_tail(out, name, 3)}', file=sys.stderr,
                              flush=True)
                        record.fail(name, role, status, wall, f'fault injector died at '
                                    f'{wall:.1f} s wall (status {status}): links frozen')
                        continue
                    base = name.split('.restart')[0]
                    again = None
                    if restart_followers and restarts.get(base, 0) < MAX_RESTARTS:
                        restarts[base] = restarts.get(base, 0) + 1
                        again = f'{base}.restart{restarts[base]}'
                        watched[again] = group.start(again, commands[base], env)
                    print(f'[spawn] {name} exited with status {status} at {wall:.1f} s: the '
                          'run goes on without it'
                          + (f'; restarted as {again}' if again else '')
                          + _log_tail(out, name, 3), file=sys.stderr, flush=True)
                    record.fail(name, role, status, wall, f'follower process {base} died at '
                                f'{wall:.1f} s wall (status {status})'
                                + (', restarted' if again else ''), again)
                if failed:
                    break
                if duration is not None and time.monotonic() - started > duration:
                    print('[spawn] duration reached', flush=True)
                    break
                time.sleep(0.2)
                show_status(out)  # the live status line (mas_sync_ros/status.py)
            end_status(out)
            code = None if clock is None else clock.poll()
            await_monitor(group.procs.get(MONITOR_NODE), lambda: interrupted, out)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    print(f'[spawn] stopped after {time.monotonic() - started:.1f} s; run directory {out}',
          flush=True)
    if interrupted:
        status, reasons = EXIT_INTERRUPTED, ['interrupted']
    elif failed or code not in (0, None):
        status, reasons = EXIT_FAILED, [f'{failed or "clock"} failed']
    elif not nodes.infra:
        # No monitor here: its host has the run's summary; this host judges its own.
        status, reasons = (EXIT_DEGRADED if record.reasons else EXIT_OK), list(record.reasons)
    else:
        if mode == 'lockstep':
            # Equal to what the core computes for the same links, or degraded with the reason.
            check_reference(out, scenario, seed, extra)
        status, reasons = run_verdict(out, record.reasons)
    record.extra.update({'exit_status': status, 'degraded': status == EXIT_DEGRADED,
                         'verdict_reasons': reasons if status != EXIT_OK else []})
    record.save()
    if status in (EXIT_OK, EXIT_DEGRADED) and nodes.infra:
        _merge_into_summary(out, reasons, record.failures)
    if status == EXIT_DEGRADED:
        print('[spawn] DEGRADED: ' + '; '.join(reasons), flush=True)
    return status


def argument_error(args: argparse.Namespace) -> Optional[str]:
    """Return the first out-of-range option of the command line as one line, or None."""
    def bad(value: Optional[float], low: float, high: float) -> bool:
        return value is not None and not (math.isfinite(value) and low <= value <= high)

    checks = [
        ('--domain-id', args.domain_id, bad(args.domain_id, *DOMAIN_ID_RANGE),
         f'{DOMAIN_ID_RANGE[0]}..{DOMAIN_ID_RANGE[1]}'),
        ('--agents', args.agents, bad(args.agents, 1, MAX_AGENTS), f'1..{MAX_AGENTS}'),
        ('--agents-per-process', args.agents_per_process,
         bad(args.agents_per_process, 1, math.inf), '1 or more'),
        ('--horizon', args.horizon, bad(args.horizon, 0.0, MAX_HORIZON_S)
         or args.horizon == 0.0, f'above 0 and at most {MAX_HORIZON_S:g} s'),
        ('--duration', args.duration, bad(args.duration, 0.0, math.inf)
         or args.duration == 0.0, 'above 0 s'),
        ('--seed', args.seed, bad(args.seed, 0, MAX_SEED), f'0..{MAX_SEED}'),
        ('--peer-participants', args.peer_participants,
         bad(args.peer_participants, 1, MAX_PEER_PARTICIPANTS), f'1..{MAX_PEER_PARTICIPANTS}'),
        ('--real-time-factor', args.real_time_factor,
         bad(args.real_time_factor, *REAL_TIME_FACTOR_RANGE),
         f'{REAL_TIME_FACTOR_RANGE[0]:g}..{REAL_TIME_FACTOR_RANGE[1]:g}'),
        ('--max-delay-ticks', args.max_delay_ticks,
         bad(args.max_delay_ticks, 0, MAX_DELAY_TICKS_LIMIT), f'0..{MAX_DELAY_TICKS_LIMIT}'),
    ]
    for option, value, wrong, legal in checks:
        if wrong:
            shown = value if isinstance(value, int) else f'{value:g}'
            return f'{option}: {shown} is out of range: give {legal}'
    return None


def network_error(args: argparse.Namespace) -> Optional[str]:
    """Return what is wrong with ``--interface`` / ``--peers`` as one line, or None."""
    try:
        address = args.interface and ipv4_address(args.interface, '--interface')
        if args.peers is not None:
            parse_peers(args.peers)
    except ValueError as exc:
        return str(exc)
    if args.peers is not None and address is None:
        return ('--peers needs --interface: the local address the peers reach this host at '
                '(on 127.0.0.1 no other host can)')
    return None if address is None else local_address_error(address)


def live_error(args: argparse.Namespace) -> Optional[str]:
    """Return what is wrong with ``--live`` / ``--live-address`` as one line, or None."""
    if args.live is None:
        return None
    if not 1 <= args.live <= 65535:
        return f'--live: port {args.live} is out of range: give 1..65535'
    try:
        address = ipv4_address(args.live_address, '--live-address')
    except ValueError as exc:
        return str(exc)
    return local_address_error(address, '--live-address')


def live_arguments(args: argparse.Namespace) -> List[str]:
    """Return the monitor's live view parameters of ``--live`` (none without it)."""
    if args.live is None:
        return []
    return ['-p', f'live_port:={args.live}', '-p',
            f'live_address:={ipv4_address(args.live_address)}']


EPILOG = f"""exit status:
  {EXIT_OK}    the run reached its horizon complete: not degraded
  {EXIT_FAILED}    a node the run needs (clock, leader, monitor) died, a node refused its
       parameters or scenario (its FATAL line is printed), or the build failed
  {EXIT_USAGE}    bad command line or scenario; nothing was started
  {EXIT_DEGRADED}    the run ended but is degraded: agent-records missing, late inputs
       (any in lockstep, over {REALTIME_LATE_FRACTION_LIMIT:.0%} of agent-ticks in realtime),
       rejected messages, stopped before the horizon, a follower process or the
       fault injector died.  The last line is "[spawn] DEGRADED: <reasons>";
       summary.json has "degraded" and "degraded_reasons", RUN_DIR/spawn.json
       the node failures
  {EXIT_INTERRUPTED}  interrupted (SIGINT / SIGTERM)

a host that runs no clock (--nodes agents:A-B) cannot see the run end: it stops at
--duration, on SIGINT / SIGTERM, or when all its processes have exited; without the
monitor it judges only its own processes (3 when a follower process died)."""


def build_parser() -> OneLineParser:
    """Return the spawner's command-line parser."""
    p = OneLineParser(description='Start a distributed mas_sync_ros run.', epilog=EPILOG,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--prefix', default='install', help='colcon install prefix')
    p.add_argument('--build-from', default=None, metavar='REPO',
                   help='(re)build the package from this source tree into --prefix first, '
                   'when any source is newer than the install')
    p.add_argument('--scenario', default='paper_manipulators_30')
    p.add_argument('--set', action='append', default=None, metavar='KEY=VALUE',
                   help='override a scenario key, as `mas-sync simulate --set` does '
                   '(links.failure_rate=2, gain=fixed, ...); repeatable.  The scenario with '
                   f'the overrides is written to OUT/{SCENARIO_FILE} and every node reads it; '
                   'every host of a run gives the same overrides')
    p.add_argument('--agents', type=int, default=None,
                   help="number of followers (default: the scenario's)")
    p.add_argument('--seed', type=int, default=None,
                   help='seed of the link process and initial states (default 1; required '
                   'with --nodes other than all)')
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--duration', type=float, default=None,
                   help='stop after this many wall seconds (default: at the horizon)')
    p.add_argument('--horizon', type=float, default=None, help='sim seconds to run')
    p.add_argument('--protocol', choices=PROTOCOLS, default=None,
                   help="the followers' protocol (default: the scenario's)")
    p.add_argument('--real-time-factor', type=float, default=None,
                   help='realtime mode: sim seconds per wall second (default 1; about 0.2 '
                   'suits 30 processes on 2 cores)')
    p.add_argument('--max-delay-ticks', type=int, default=None,
                   help='oldest usable sample in control periods (the gain cap is computed '
                   "for this delay; default: the scenario's in lockstep, "
                   f'{REALTIME_MAX_DELAY_TICKS} in realtime)')
    p.add_argument('--out', default='runs/distributed')
    p.add_argument('--domain-id', type=int, default=None,
                   help=f'ROS_DOMAIN_ID, {DOMAIN_ID_RANGE[0]}..{DOMAIN_ID_RANGE[1]} (default: '
                   'one of this process; required with --nodes other than all)')
    p.add_argument('--nodes', default='all', metavar='PARTS',
                   help='the part of the run this host starts: all (default), infra (clock, '
                   'leader, fault_injector, monitor), agents:A-B (followers A..B), or a '
                   'comma-joined list (infra,agents:1-10); every host of a run gives the same '
                   'scenario, seed, mode, horizon and domain id')
    p.add_argument('--interface', default=None, metavar='ADDRESS',
                   help='the local IPv4 address DDS may use, the only one (default: '
                   '127.0.0.1, loopback only)')
    p.add_argument('--peers', default=None, metavar='ADDR[,ADDR...]',
                   help="the other hosts' --interface addresses: unicast discovery to them "
                   '(and to this host itself), no multicast; needs --interface')
    p.add_argument('--peer-participants', type=int, default=DEFAULT_PEER_PARTICIPANTS,
                   metavar='N', help='with --peers: participant ids probed at each peer, at '
                   'least the ROS processes of the busiest host (default '
                   f'{DEFAULT_PEER_PARTICIPANTS})')
    p.add_argument('--discovery', choices=DISCOVERY_MODES, default=DEFAULT_DISCOVERY,
                   help='how DDS participants find each other: simple (each announces itself '
                   'to all) or server (through one discovery server process of the run, on '
                   'the host with --nodes infra, at port 7300 + domain id); default '
                   f'{DEFAULT_DISCOVERY}')
    p.add_argument('--live', type=int, nargs='?', const=LIVE_PORT, default=None,
                   metavar='PORT', help='serve the run live to Foxglove (WebSocket protocol) '
                   f'on PORT (default {LIVE_PORT}); the monitor must run on this host')
    p.add_argument('--live-address', default=LIVE_ADDRESS, metavar='ADDRESS',
                   help=f'address of the live view (default {LIVE_ADDRESS}: this host only; '
                   'another local address for a split run whose monitor is elsewhere)')
    p.add_argument('--run-id', default=None, metavar='ID',
                   help="the run's identity that every message carries (default: drawn at "
                   'random for a whole run; a split run: give every host the same one, or '
                   'none checks it)')
    p.add_argument('--agents-per-process', type=int, default=1,
                   help='host this many followers per process (one node each)')
    p.add_argument('--restart-followers', action='store_true',
                   help='start a follower process that died again with the same command line '
                   f'(at most {MAX_RESTARTS} times each); it rejoins at the current tick')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line of the spawner."""
    args = build_parser().parse_args(argv)
    error = argument_error(args) or network_error(args) or live_error(args)
    if error is not None:
        print(f'spawn: error: {error}', file=sys.stderr)
        return EXIT_USAGE
    if args.build_from is not None:
        try:
            if ensure_built(Path(args.build_from), Path(args.prefix)):
                print('[spawn] colcon build', flush=True)
        except RuntimeError as exc:
            print(f'spawn: error: {exc}', file=sys.stderr)
            return 1
    scenario = args.scenario
    try:
        sc = load_scenario(scenario)
        fixed = 'generate' not in sc.raw
        if args.agents is not None and fixed and args.agents != sc.n_agents:
            raise ScenarioError(f'--agents: scenario {sc.name} has a fixed graph of '
                                f'{sc.n_agents} agents; give that number or none')
        overrides = ([f'agents={args.agents}'] if args.agents is not None and not fixed
                     else []) + list(args.set or ())
        if overrides:
            sc = load_scenario(scenario, overrides)
    except ScenarioError as exc:
        print(f'spawn: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    try:
        nodes = parse_nodes(args.nodes, sc.n_agents)
    except ValueError as exc:
        print(f'spawn: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    if not nodes.everything:
        unset = [o for o, v in (('--domain-id', args.domain_id), ('--seed', args.seed))
                 if v is None]
        if unset:
            print(f'spawn: error: --nodes {args.nodes}: give {" and ".join(unset)} explicitly, '
                  'the same on every host of the run', file=sys.stderr)
            return EXIT_USAGE
    if args.live is not None and not nodes.infra:
        print(f'spawn: error: --live: the monitor runs on another host (--nodes {args.nodes}); '
              'give --live on the spawner that runs it', file=sys.stderr)
        return EXIT_USAGE
    seed = 1 if args.seed is None else args.seed
    network = Network(args.interface and ipv4_address(args.interface),
                      tuple(parse_peers(args.peers)) if args.peers else (),
                      args.peer_participants, args.discovery)
    extra = []
    if args.real_time_factor is not None:
        if args.mode != 'realtime':
            print('spawn: error: --real-time-factor needs --mode realtime', file=sys.stderr)
            return EXIT_USAGE
        extra += ['-p', f'real_time_factor:={args.real_time_factor}']
    if args.horizon is not None:
        extra += ['-p', f'horizon:={args.horizon}']
    if args.protocol is not None:
        extra += ['-p', f'protocol:={args.protocol}']
    if args.max_delay_ticks is not None:
        extra += ['-p', f'max_delay_ticks:={args.max_delay_ticks}']
    if not fixed:
        extra += ['-p', f'agents:={sc.n_agents}']
    if args.run_id:
        try:
            extra += ['-p', f'run_id:={check_run_id(args.run_id, "--run-id")}']
        except ScenarioError as exc:
            print(f'spawn: error: {exc}', file=sys.stderr)
            return EXIT_USAGE
    if args.set:
        try:
            scenario = str(write_scenario(sc, Path(args.out)))
        except OSError as exc:
            print(f'spawn: error: --out {args.out}: cannot write the scenario: '
                  f'{exc.strerror}', file=sys.stderr)
            return EXIT_USAGE
    # Fill the gain design cache once, here, so that no follower computes the design or
    # imports scipy (the children inherit the cache directory); a failing design is a
    # scenario error.
    try:
        warm_design_cache(scenario, args.mode, extra)
    except ScenarioError as exc:
        print(f'spawn: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:
        print(f'spawn: error: scenario {sc.name}: {exc}', file=sys.stderr)
        return EXIT_USAGE
    domain = args.domain_id if args.domain_id is not None else (os.getpid() % 90) + 5
    if args.live is not None:
        layout = Path(args.prefix) / 'share' / 'mas_sync_ros' / 'config' / LAYOUT_FILE
        print(f'[spawn] live view: ws://{ipv4_address(args.live_address)}:{args.live} '
              f'(Foxglove: Open connection -> Foxglove WebSocket; layout {layout})',
              flush=True)
    return run(Path(args.prefix), scenario, sc.n_agents, seed, args.mode,
               Path(args.out), args.duration, domain, extra, args.agents_per_process,
               args.restart_followers, nodes, network, live_arguments(args))


if __name__ == '__main__':
    sys.exit(main())
