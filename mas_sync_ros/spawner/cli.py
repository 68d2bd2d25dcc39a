"""
Start a distributed run: clock, leader, fault injector, monitor and N followers.

The command line of the spawner.  It checks the options, loads the scenario, and makes one
:class:`~mas_sync_ros.spawner.plan.RunConfig` from which every node's command line is
rendered (:mod:`~mas_sync_ros.spawner.plan`); :mod:`~mas_sync_ros.spawner.supervise` starts
and watches the processes, :mod:`~mas_sync_ros.spawner.verdict` judges the run,
:mod:`~mas_sync_ros.spawner.build` builds and locates the installed package.
Each node is its own process, started as ``ros2 run mas_sync_ros <node>`` starts it, in the
loopback-only DDS environment of :mod:`mas_sync_ros.ros.dds`.

    python -m mas_sync_ros.spawner --prefix install --agents 30 --out runs/demo

A run can be split over several hosts: each host's spawner starts only the part ``--nodes``
names (``infra`` = clock, leader, fault injector, monitor; ``agents:A-B`` = followers A..B),
all with the same scenario, seed, mode, horizon and ``--domain-id``, on the network that
``--interface`` and ``--peers`` name (:func:`mas_sync_ros.ros.dds.profile_xml`).  The host with
the clock ends when the clock reaches the horizon; a host without it ends at ``--duration``,
on SIGINT / SIGTERM, or when all its processes have exited.

    # host A (10.0.0.1): infrastructure           host B (10.0.0.2): followers 1..15
    ... --nodes infra --domain-id 42 --seed 1 --interface 10.0.0.1 --peers 10.0.0.2
    ... --nodes agents:1-15 --domain-id 42 --seed 1 --interface 10.0.0.2 --peers 10.0.0.1
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path
import shutil
import socket
import sys
from typing import Optional, Sequence

from .build import ensure_built
from .plan import (AUTO_SERVER_PROCESSES, DEFAULT_DISCOVERY, derived_scenario, DISCOVERY_CHOICES,
                   LiveAddress, Network, node_scenario, parse_nodes, PLANT_MODES,
                   resolve_discovery, RunConfig, SCENARIO_FILE, SPAWNED, warm_design_cache,
                   write_scenario)
from .supervise import MAX_RESTARTS, supervise
from ..core.codes import (DOMAIN_ID_RANGE, EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK,
                          EXIT_USAGE)
from ..core.configdigest import check_run_id
from ..core.cost import ANNOUNCE_AFTER_S, check_cost, DEFAULT_LIMITS, LOCKSTEP_SECONDS_PER_TICK
from ..core.errors import ScenarioError
from ..core.metrics import REALTIME_LATE_FRACTION_LIMIT
from ..core.params import DEFAULT_RUN_MODE, DEFAULT_SCENARIO, flagged, LOOPBACK_ADDRESS
from ..core.rundir import LATEST_LINK, new_run_dir, point_latest, refuse_existing, RUN_FILES
from ..core.runkey import load_run_key
from ..core.scenario import load_scenario, Scenario
from ..ros.dds import DEFAULT_PEER_PARTICIPANTS, ipv4_address, MAX_PEER_PARTICIPANTS, parse_peers
from ..ros.live import DEFAULT_PORT as LIVE_PORT, LAYOUT_FILE
from ..tool.usage import finite_float, OneLineParser

#: The domain id of a run given none: one of this process, ``FIRST + pid % SPAN``, inside
#: :data:`~mas_sync_ros.core.codes.DOMAIN_ID_RANGE` (two spawners rarely share it).
OWN_DOMAIN_FIRST = 5
OWN_DOMAIN_SPAN = 90
#: Where a run given no ``--out`` goes: a new ``RUNS_DIR/<scenario>-<time>``.
RUNS_DIR = Path('runs')
#: The refusal of an ``--out`` that holds a run says what to do.
OUT_HOW = f'give another --out, or none for a new {RUNS_DIR}/<scenario>-<time>'
#: Ports ``--live`` accepts.
LIVE_PORT_RANGE = (1, 65535)


def argument_error(args: argparse.Namespace) -> Optional[str]:
    """Return the first out-of-range option of the command line as one line, or None."""
    def bad(value: Optional[float], low: float, high: float) -> bool:
        return value is not None and not (math.isfinite(value) and low <= value <= high)

    # The run parameters' ranges are the table's (core/params.py); these are the spawner's.
    checks = [
        ('--domain-id', args.domain_id, bad(args.domain_id, *DOMAIN_ID_RANGE),
         f'{DOMAIN_ID_RANGE[0]}..{DOMAIN_ID_RANGE[1]}'),
        ('--agents-per-process', args.agents_per_process,
         bad(args.agents_per_process, 1, math.inf), '1 or more'),
        ('--duration', args.duration, bad(args.duration, 0.0, math.inf)
         or args.duration == 0.0, 'above 0 s'),
        ('--peer-participants', args.peer_participants,
         bad(args.peer_participants, 1, MAX_PEER_PARTICIPANTS), f'1..{MAX_PEER_PARTICIPANTS}'),
    ]
    for option, value, wrong, legal in checks:
        if wrong:
            shown = value if isinstance(value, int) else f'{value:g}'
            return f'{option}: {shown} is out of range: give {legal}'
    for p in flagged():
        error = p.range_error(getattr(args, p.name))
        if error is not None:
            return error
    return None


def local_address_error(address: str, what: str = '--interface') -> Optional[str]:
    """Return why ``address`` cannot be used on this host (not one of its own), or None."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind((address, 0))
    except OSError as exc:
        return (f'{what}: {address} is not an address of this host ({exc.strerror}); '
                'give one that `ip -4 addr` lists')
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
    low, high = LIVE_PORT_RANGE
    if not low <= args.live <= high:
        return f'--live: port {args.live} is out of range: give {low}..{high}'
    try:
        address = ipv4_address(args.live_address, '--live-address')
    except ValueError as exc:
        return str(exc)
    return local_address_error(address, '--live-address')


def live_view(args: argparse.Namespace) -> Optional[LiveAddress]:
    """Return the monitor's live view of ``--live`` (None without it)."""
    return None if args.live is None else LiveAddress(args.live, ipv4_address(args.live_address))


EPILOG = f"""exit status:
  {EXIT_OK}    the run reached its horizon complete: not degraded
  {EXIT_FAILED}    a node the run needs (clock, leader, monitor) died, a node refused its
       parameters or scenario (its FATAL line is printed), or the build failed
  {EXIT_USAGE}    bad command line or scenario, or an --out that holds a run; nothing was
       started or written
  {EXIT_DEGRADED}    the run ended but is degraded: agent-records missing, late inputs
       (any in lockstep, over {REALTIME_LATE_FRACTION_LIMIT:.0%} of agent-ticks in realtime),
       rejected messages, stopped before the horizon, a follower process or the
       fault injector died.  The last line is "[spawn] DEGRADED: <reasons>";
       summary.json has "degraded" and "degraded_reasons", RUN_DIR/spawn.json
       the node failures
  {EXIT_INTERRUPTED}  interrupted (SIGINT / SIGTERM)

every run ends with one verdict line: "[spawn] COMPLETE: ..." (in lockstep: equal to the
sampled simulation of its links), DEGRADED, FAILED or INTERRUPTED with the reasons; the
run's summary.json has it as "verdict"

a host that runs no clock (--nodes agents:A-B) cannot see the run end: it stops at
--duration, on SIGINT / SIGTERM, or when all its processes have exited; without the
monitor it judges only its own processes ({EXIT_DEGRADED} when a follower process died)."""


def build_parser() -> OneLineParser:
    """Return the spawner's command-line parser."""
    p = OneLineParser(description='Start a distributed mas_sync_ros run.', epilog=EPILOG,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_options(p)
    _add_network_options(p)
    _add_process_options(p)
    return p


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """Add what to run: the install, the run's parameters, the overrides, where it goes."""
    p.add_argument('--prefix', default='install', help='colcon install prefix')
    p.add_argument('--build-from', default=None, metavar='REPO',
                   help='(re)build the package from this source tree into --prefix first, '
                   'when any source is newer than the install')
    # The run's parameters, from their table (core/params.py): not given, the nodes' own.
    for param in flagged():
        p.add_argument(param.flag, dest=param.name, type=param.kind, default=None,
                       choices=param.choices or None, help=param.flag_text or param.text)
    p.add_argument('--set', action='append', default=None, metavar='KEY=VALUE',
                   help='override a scenario key, as `mas-sync simulate --set` does '
                   '(links.failure_rate=2, gain=fixed, control_period=0.025, ...); '
                   'repeatable.  The scenario with the overrides is written to '
                   f'OUT/{SCENARIO_FILE} and every node reads it; every host of a run gives '
                   'the same overrides')
    p.add_argument('--no-run-key', action='store_true',
                   help='no run key: the run id check alone (a peer that copies the run id '
                   'off the wire is reported, but its messages are taken)')
    p.add_argument('--duration', type=float, default=None,
                   help='stop after this many wall seconds (default: at the horizon)')
    p.add_argument('--out', default=None, metavar='DIR',
                   help='the run directory, which must not hold a run (default: a new '
                   f'{RUNS_DIR}/<scenario>-<time>, and {RUNS_DIR}/{LATEST_LINK} points at it)')


def _add_network_options(p: argparse.ArgumentParser) -> None:
    """Add where the run's DDS traffic goes and which part of the run this host starts."""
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
    p.add_argument('--discovery', choices=DISCOVERY_CHOICES, default=DEFAULT_DISCOVERY,
                   help='how DDS participants find each other: simple (each announces itself '
                   'to all), server (through one discovery server process of the run, on '
                   'the host with --nodes infra, at port 7300 + domain id) or auto (server '
                   f'for a one-host run of {AUTO_SERVER_PROCESSES} processes or more, simple '
                   f'otherwise); default {DEFAULT_DISCOVERY}')


def _add_process_options(p: argparse.ArgumentParser) -> None:
    """Add how the processes run: the live view, the cost limits, grouping, plants, restarts."""
    p.add_argument('--live', type=int, nargs='?', const=LIVE_PORT, default=None,
                   metavar='PORT', help='serve the run live to Foxglove (WebSocket protocol) '
                   f'on PORT (default {LIVE_PORT}); the monitor must run on this host')
    p.add_argument('--live-address', default=LOOPBACK_ADDRESS, metavar='ADDRESS',
                   help=f'address of the live view (default {LOOPBACK_ADDRESS}: this host only; '
                   'another local address for a split run whose monitor is elsewhere)')
    p.add_argument('--allow-cost', type=finite_float, default=1.0, metavar='FACTOR',
                   help='raise the limits of the cost estimate made before a run by FACTOR '
                   f'(default 1: {DEFAULT_LIMITS.ticks:.0e} ticks, '
                   f'{DEFAULT_LIMITS.link_events:.0e} link events, '
                   f'{DEFAULT_LIMITS.memory_bytes / 2**30:g} GiB)')
    p.add_argument('--agents-per-process', type=int, default=1,
                   help='host this many followers per process (one node each)')
    p.add_argument('--plant', choices=PLANT_MODES, default=PLANT_MODES[0],
                   help='internal (default): each follower integrates its plant; nodes: a '
                   'plant node per agent (grouped as --agents-per-process) behind '
                   "ros2_control's topics; external: none is started, the run waits until "
                   'every follower has matched a plant (your robots or simulator) on '
                   '/agent_XX/joint_states and /agent_XX/effort_controller/commands')
    p.add_argument('--leader-plant', choices=PLANT_MODES, default=PLANT_MODES[0],
                   help='internal (default): the leader integrates its reference; nodes: a '
                   "plant node in /leader gives it (stepped by the leader's empty commands); "
                   'external: none is started, the run waits until the leader has matched '
                   'one (your robot or simulator) on /leader/joint_states')
    p.add_argument('--restart-followers', action='store_true',
                   help='start a follower process that died again with the same command line '
                   f'(at most {MAX_RESTARTS} times each); it rejoins at the current tick')


def own_domain_id() -> int:
    """Return the domain id of a run given none: one of this process."""
    return (os.getpid() % OWN_DOMAIN_SPAN) + OWN_DOMAIN_FIRST


def run_scenario(args: argparse.Namespace) -> Scenario:
    """Return the scenario of ``--scenario`` with ``--agents`` and ``--set`` applied."""
    sc = load_scenario(args.scenario or DEFAULT_SCENARIO, list(args.set or ()))
    if args.agents is None or args.agents == sc.n_agents:
        return sc
    if 'generate' not in sc.raw:
        raise ScenarioError(f'--agents: scenario {sc.name} has a fixed graph of '
                            f'{sc.n_agents} agents; give that number or none')
    return derived_scenario(sc, [f'agents={args.agents}'])


def run_config(args: argparse.Namespace, sc: Scenario) -> RunConfig:
    """
    Return the run the command line asks for, on the scenario ``sc`` (:func:`run_scenario`).

    Raises ValueError (ScenarioError for the run id) with one line for options that do not
    go together: a part of a run without ``--domain-id`` and ``--seed``, ``--live`` on a
    host without the monitor, ``--real-time-factor`` in lockstep.
    """
    nodes = parse_nodes(args.nodes, sc.n_agents)
    if not nodes.everything:
        unset = [o for o, v in (('--domain-id', args.domain_id), ('--seed', args.seed))
                 if v is None]
        if unset:
            raise ValueError(f'--nodes {args.nodes}: give {" and ".join(unset)} explicitly, '
                             'the same on every host of the run')
    if args.live is not None and not nodes.infra:
        raise ValueError(f'--live: the monitor runs on another host (--nodes {args.nodes}); '
                         'give --live on the spawner that runs it')
    mode = args.mode or DEFAULT_RUN_MODE
    if args.real_time_factor is not None and mode != 'realtime':
        raise ValueError('--real-time-factor needs --mode realtime')
    if args.plant != PLANT_MODES[0] and sc.observer_c is not None:
        raise ValueError(f'--plant {args.plant}: scenario {sc.name} is an observer scenario; '
                         'an observer estimates, it drives nothing')
    if args.leader_plant != PLANT_MODES[0] and sc.observer_c is not None:
        raise ValueError(f'--leader-plant {args.leader_plant}: scenario {sc.name} is an '
                         'observer scenario; its leader is the system the agents estimate')
    peers = tuple(parse_peers(args.peers)) if args.peers else ()
    network = Network(args.interface and ipv4_address(args.interface), peers,
                      args.peer_participants,
                      resolve_discovery(args.discovery, nodes, sc.n_agents,
                                        args.agents_per_process, peers))
    given = {p.name: getattr(args, p.name) for p in SPAWNED
             if getattr(args, p.name) is not None}
    # A generated graph is generated by every node for this many agents (a fixed one: none).
    given['agents'] = None if 'generate' not in sc.raw else sc.n_agents
    if args.run_id:
        check_run_id(args.run_id, '--run-id')
    if args.run_key_file and args.no_run_key:
        raise ValueError('--run-key and --no-run-key exclude each other')
    if args.run_key_file:
        # Every node reads the same path, wherever it runs from; a bad key file is one line
        # here, before anything starts.
        given['run_key_file'] = str(Path(args.run_key_file).resolve())
        try:
            load_run_key(given['run_key_file'])
        except ValueError as exc:
            raise ValueError(f'--run-key: {exc}') from None
    return RunConfig(
        prefix=Path(args.prefix), scenario=args.scenario or DEFAULT_SCENARIO,
        n_agents=sc.n_agents,
        # A run given no --out gets its new directory in prepare(), once all is checked.
        out=Path(args.out) if args.out is not None else RUNS_DIR,
        domain_id=own_domain_id() if args.domain_id is None else args.domain_id,
        duration=args.duration, per_process=args.agents_per_process,
        restart_followers=args.restart_followers, nodes=nodes, network=network,
        live=live_view(args), plant=args.plant, leader_plant=args.leader_plant,
        make_run_key=not args.no_run_key, **given)


def usage_error(line: str) -> int:
    """Print ``spawn: error: LINE`` on stderr; return :data:`EXIT_USAGE`."""
    print(f'spawn: error: {line}', file=sys.stderr)
    return EXIT_USAGE


def prepare(args: argparse.Namespace) -> RunConfig:
    """
    Return the run of the command line, its scenario written and its gain design cached.

    Raises ValueError with the one line to print: a bad scenario or option, a run directory
    the scenario cannot be written to, a scenario whose design fails.
    """
    sc = run_scenario(args)
    config = run_config(args, sc)
    cost = check_cost(sc, args.allow_cost, horizon=config.horizon or None,
                      seconds_per_tick=LOCKSTEP_SECONDS_PER_TICK)
    if cost.seconds > ANNOUNCE_AFTER_S:
        print(f'[spawn] estimate: {cost.text()}', file=sys.stderr, flush=True)
    made = None
    if args.out is None:
        try:
            made = new_run_dir(RUNS_DIR, sc.name)
        except OSError as exc:
            raise ValueError(f'{RUNS_DIR}: cannot make the run directory: '
                             f'{exc.strerror}; give --out') from None
        config = dataclasses.replace(config, out=made)
    try:
        config = _written(config, sc, args)
    except ValueError:
        if made is not None:  # empty but for what this call wrote: no run is in it
            shutil.rmtree(made, ignore_errors=True)
        raise
    if made is not None:
        point_latest(made)
    return config


def _written(config: RunConfig, sc: Scenario, args: argparse.Namespace) -> RunConfig:
    """Write the scenario with its overrides into the run directory; warm the design cache."""
    if args.set:
        try:
            config = dataclasses.replace(config, scenario=str(write_scenario(sc, config.out)))
        except OSError as exc:
            raise ValueError(f'--out {config.out}: cannot write the scenario: '
                             f'{exc.strerror}') from None
    # The scenario as the nodes load it, from the one read here (not read again).
    config = dataclasses.replace(config, loaded=node_scenario(config, sc))
    # Fill the gain design cache once, here, so that no follower computes the design or
    # imports scipy (the children inherit the cache directory); a failing design is a
    # scenario error.
    try:
        warm_design_cache(config)
    except ScenarioError:
        raise
    except ValueError as exc:
        raise ValueError(f'scenario {sc.name}: {exc}') from None
    return config


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line of the spawner; returns its exit status (see :data:`EPILOG`)."""
    args = build_parser().parse_args(argv)
    error = argument_error(args) or network_error(args) or live_error(args)
    if error is not None:
        return usage_error(error)
    if args.out is not None:
        try:  # before anything is built, written or started: another run stays as it is
            refuse_existing(args.out, RUN_FILES, OUT_HOW, '--out')
        except ValueError as exc:
            return usage_error(str(exc))
    try:  # the scenario and its --set first: a bad one is refused before a build
        config = prepare(args)
    except ValueError as exc:  # ScenarioError included
        return usage_error(str(exc))
    if args.build_from is not None:
        try:
            if ensure_built(Path(args.build_from), Path(args.prefix)):
                print('[spawn] colcon build', flush=True)
        except RuntimeError as exc:
            print(f'spawn: error: {exc}', file=sys.stderr)
            return EXIT_FAILED
    if config.live is not None:
        layout = config.prefix / 'share' / 'mas_sync_ros' / 'config' / LAYOUT_FILE
        print(f'[spawn] live view: ws://{config.live.address}:{config.live.port} '
              f'(Foxglove: Open connection -> Foxglove WebSocket; layout {layout})',
              flush=True)
    return supervise(config)


if __name__ == '__main__':
    sys.exit(main())
