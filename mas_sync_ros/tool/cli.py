"""The ``mas-sync`` command line: simulate, design, report, compare, bag-recover, scenarios."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
from typing import Optional, Sequence

import numpy as np

from .animation import MAX_FRAMES
from .report import DEFAULT_AGENT
from .usage import finite_float, OneLineParser
from ..core.codes import EXIT_DEGRADED, EXIT_USAGE
from ..core.configdigest import check_seed
from ..core.control import PROTOCOLS
from ..core.cost import ANNOUNCE_AFTER_S, check_cost, DEFAULT_LIMITS
from ..core.design import scenario_design
from ..core.difference import DIFFERENCE_FORMULA
from ..core.errors import ConfigurationError, ScenarioError
from ..core.gains import DECAY_GAIN_GRID, decay_rate_limit, observability_matrix
from ..core.gains import theorem_quantities
from ..core.gains import zoh_critical_gain, zoh_gain_cap
from ..core.graph import unreachable_parts_strongly_connected
from ..core.links import CyclicLinks, ExponentialLinks, LinkSchedule
from ..core.metrics import comparison_problems, run_coverage, write_run
from ..core.rundir import refuse_existing, RUN_FILES
from ..core.scenario import load_scenario, MAX_HORIZON_S, packaged_scenarios
from ..core.simulate import simulate
from ..core.tracefile import AUTO_PARQUET_MIN_ROWS, choose_trace_format, pyarrow_modules
from ..core.tracefile import TRACE_FORMATS

#: ``compare``: the runs are equal on their common records, but one misses agent-records or
#: they cover different time spans (without ``--allow-missing``).
EXIT_INCOMPLETE = EXIT_DEGRADED


def _progress(t: float, horizon: float) -> None:
    print(f'  t = {t:7.2f} / {horizon:g} s', file=sys.stderr, flush=True)


def check_out_dir(out: str, flag: str = '--out') -> Path:
    """
    Return ``out`` as a directory this run can write, made if needed, before any work.

    Raises
    ------
    ScenarioError
        ``out`` is empty (it would write into the current directory), names a file, or
        cannot be made or written.

    """
    if not out.strip():
        raise ScenarioError(f'{flag}: empty; name the run directory to write')
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ScenarioError(f'{flag}: {out} exists and is not a directory')
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError(f'{flag}: cannot make {out}: {exc.strerror}') from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ScenarioError(f'{flag}: {out} is not writable')
    return path


def cmd_simulate(args: argparse.Namespace) -> int:
    check_seed(args.seed)
    if args.horizon is not None and not 0.0 < args.horizon <= MAX_HORIZON_S:
        raise ScenarioError(f'--horizon: {args.horizon:g} is out of range: give above 0 and at '
                            f'most {MAX_HORIZON_S:g} s')
    # The spawner's option names; applied last, as a --set given after the others.
    args.set = (list(args.set or ())
                + ([] if args.horizon is None else [f'horizon={args.horizon!r}'])
                + ([] if args.protocol is None else [f'protocol={args.protocol}']))
    scenario = load_scenario(args.scenario, args.set or ())
    schedule = None
    if args.schedule:
        schedule = LinkSchedule.load(args.schedule, scenario.topology)
    sim = scenario.simulation
    cost = check_cost(scenario if schedule is None else scenario.with_links(schedule),
                      args.allow_cost)
    if choose_trace_format(args.trace_format, cost.trace_rows) == 'parquet':
        try:  # before the simulation, not after it
            pyarrow_modules()
        except ImportError as exc:
            raise ScenarioError(f'{exc}; --trace-format csv writes trace.csv')
    check_out_dir(args.out)
    # Before the simulation, before anything is written and before the announcement (a
    # refusal is one line): another run stays as it is.
    refuse_existing(args.out, RUN_FILES, 'give another --out', '--out')
    if not args.quiet:
        print(f'simulating {scenario.name}: {scenario.n_agents} agents, mode={sim.mode}, '
              f'protocol={scenario.control.protocol}, gain={scenario.control.gain}, '
              f'horizon={sim.horizon:g} s, seed={args.seed}', file=sys.stderr)
        if cost.seconds > ANNOUNCE_AFTER_S:
            print(f'  estimate: {cost.text()}', file=sys.stderr)
    result = simulate(scenario, seed=args.seed, schedule=schedule,
                      progress=None if args.quiet else _progress,
                      max_steps=DEFAULT_LIMITS.scaled(args.allow_cost).ticks)
    summary = write_run(result, args.out, args.trace_format)
    keys = ('final_max_error', 'final_max_relative_error', 'max_error_at',
            'mean_unreachable_agents', 'diverged', 'wall_time_s')
    print(json.dumps({k: summary[k] for k in keys}, indent=1))
    print(f'wrote {Path(args.out) / "summary.json"}', file=sys.stderr)
    return 0


def _fmt(mat: np.ndarray) -> str:
    return np.array2string(np.atleast_2d(mat), precision=5, suppress_small=False,
                           max_line_width=110)


def cmd_design(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario, args.set or ())
    design = scenario_design(sc)
    _print_design(sc, design)
    _print_sampling(sc, design)
    _print_protocol(sc)
    if sc.observer_c is not None:
        print('(Theorems 1-2 are stated for the control law; Corollary 2 is their dual and '
              'gives no separate numbers)')
        return 0
    _print_theorems(sc, design)
    return 0


def _print_design(sc, design) -> None:
    """Print the plant, the gain design (K, P, calK) and its checks."""
    plant = sc.plant
    acl = design.closed_loop(plant.A, plant.B)
    print(f'scenario {sc.name}: plant {plant.name} (n={plant.n}, m={plant.m}), '
          f'{sc.n_agents} agents, {sc.topology.n_arcs} arcs, pins {sc.topology.pins.tolist()}')
    print(f'k* = {design.k_star:g}')
    loop = 'K C' if sc.observer_c is not None else 'B K'
    if sc.observer_c is not None:
        print('distributed observer (Sec. 5.2): C =\n' + _fmt(sc.observer_c))
        rank = np.linalg.matrix_rank(observability_matrix(plant.A, sc.observer_c))
        print(f'  observability rank {rank} of {plant.n}')
    print(f'K (A - k* {loop} Hurwitz) =\n' + _fmt(design.K))
    print(f'eig(A - k* {loop}) =', np.round(np.linalg.eigvals(acl), 5))
    print(f'P (sym(P (A - k* {loop})) = -k* I) =\n' + _fmt(design.P))
    print(f'  eig(P) = {np.round(np.linalg.eigvalsh(design.P), 5)}, '
          f'Lyapunov residual = {design.lyapunov_residual(plant.A, plant.B):.2e}')
    if sc.observer_c is not None:
        print('calK = P^-1 C^T K^T P^2 K (n x p, acting on zeta) =\n' + _fmt(design.calK))
    else:
        print('calK = K K^T B^T P =\n' + _fmt(design.calK))


def _print_sampling(sc, design) -> None:
    """Print the sampled loop's gain limit and cap, and the decay the design can reach."""
    plant = sc.plant
    h = sc.simulation.control_period
    g_crit = zoh_critical_gain(plant, design, h)
    print(f'ZOH critical scalar gain at h = {h:g} s: {g_crit:.5g}')
    if np.isfinite(g_crit):
        cap = zoh_gain_cap(sc.topology, g_crit)
        print(f'  automatic gain cap per agent: min {cap.min():.4g}, max {cap.max():.4g}')
    lim = decay_rate_limit(plant, design)
    edge = ', the largest scanned: it may improve further' \
        if lim.gain_at_best >= 0.999 * DECAY_GAIN_GRID[1] else ''
    print(f'error growth when cut off {lim.open_loop_growth:.4g} 1/s; best decay when reachable '
          f'{lim.best_closed_loop_decay:.4g} 1/s (scalar loop gain {lim.gain_at_best:.4g}{edge});'
          f' break-even reachable fraction {lim.break_even_reachable_fraction:.1%}')


def _print_theorems(sc, design) -> None:
    """Print Theorems 1 and 2's quantities and whether their conditions hold."""
    links = sc.links
    if isinstance(links, ExponentialLinks):
        lam, mu = links.failure_rate, links.repair_rate
    else:
        lam, mu = 1.0, 1.0
        print('(links are not exponential: m_c below uses lambda = mu = 1 for illustration)')
    tq = theorem_quantities(sc.plant, sc.topology, design, sc.control.kappa, lam, mu)
    print(f'Theta (Lemma 1, scaled so sym(Theta H) > k* I): diag = {np.round(tq.theta, 4)}')
    print(f'  min eig sym(Theta H) = {tq.sym_theta_h_min_eig:.4g}; |eig H| in '
          f'[{tq.h_min_abs_eig:.4g}, {tq.h_max_abs_eig:.4g}]')
    rho = ('none known (f is not globally Lipschitz, or plant.lipschitz is not given; taken as '
           '0)') if tq.rho is None else f'{tq.rho:g}'
    print(f'Lipschitz constant rho: {rho}')
    print(f'Theorem 1 with kappa = {sc.control.kappa:g} on the healthy graph:')
    print(f"  Lyapunov bound V1' <= c |xi|^2, c = {tq.lyapunov_bound:.5g}")
    print(f'  guaranteed convergence rate wp_star = {tq.convergence_rate:.5g} 1/s '
          f"(paper's printed expression (rela): {tq.paper_rate_printed:.5g})")
    print(f'Theorem 2: divergence rate wp_diamond = lmax(sym A)/2 + rho = '
          f'{tq.divergence_rate:.5g} 1/s')
    print(f'  m_c = (mu/(lambda+mu))^N = {tq.m_c_paper:.4g}; required wp_star > '
          f'{(1 - tq.m_c_paper) / tq.m_c_paper * tq.divergence_rate:.4g}: '
          f'{"holds" if tq.condition_paper else "does NOT hold"}')
    print(f'  with the healthy graph depth {tq.depth} instead of N: m_c = {tq.m_c_depth:.4g}; '
          f'required wp_star > {(1 - tq.m_c_depth) / tq.m_c_depth * tq.divergence_rate:.4g}: '
          f'{"holds" if tq.condition_depth else "does NOT hold"}')
    if not (tq.condition_paper and tq.condition_depth):
        print('  (a condition that does not hold means that the theorem does not guarantee '
              'convergence for this scenario; a run may still converge: mas-sync simulate '
              'shows whether it does)')


#: What each protocol's weights are and which of the paper's results speak for it.
PROTOCOL_NOTES = {
    'ntm': 'beta_ij = alpha_ij (l_i AND l_j) (eqs. b1-b2): Theorem 1 holds on the reachable '
           'part, Theorem 2 below bounds the isolated rest',
    'plain': 'beta_ij = alpha_ij: no result of the paper covers it (Sec. 3.1 is its '
             'counterexample)',
    'hybrid': 'beta_ij = alpha_ij if l_i = 0, alpha_ij l_j if l_i = 1 (not in the paper): the '
              "reachable part is the mapping's (Theorem 1 holds as printed); the unreachable "
              'agents run plain consensus among themselves, so wp_diamond below bounds them '
              'only for a fixed, equal gain and where every connected part of their graph is '
              'strongly connected (docs/claims.md)',
}


def _print_protocol(sc) -> None:
    protocol = sc.control.protocol
    print(f'protocol {protocol}: {PROTOCOL_NOTES[protocol]}')
    if protocol != 'hybrid':
        return
    if isinstance(sc.links, CyclicLinks):
        ok = [unreachable_parts_strongly_connected(sc.topology, g) for g in sc.links.graphs]
        bad = [k + 1 for k, good in enumerate(ok) if not good]
        print(f'  unreachable parts strongly connected in {sum(ok)} of {len(ok)} graphs'
              + (f' (not in graph {", ".join(map(str, bad))})' if bad else ''))
    elif np.any(~sc.topology.is_leader_arc):
        print('  independent link faults can leave one agent arc up and the leader arcs down: a '
              'directed chain of unreachable agents, not strongly connected')


def cmd_scenarios(args: argparse.Namespace) -> int:
    for name in packaged_scenarios():
        sc = load_scenario(name)
        print(f'{name:28s} {sc.n_agents:3d} agents  plant={sc.plant.name:12s} '
              f'links={type(sc.links).__name__}')
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .animation import animate
    from .report import report
    out = Path(args.out) if args.out else None
    if args.frames < 1:
        raise ScenarioError(f'report: --frames {args.frames}: give 1 or more')
    if args.agent is not None and args.agent < 1:
        raise ScenarioError(f'report: --agent {args.agent}: give an agent id, 1 or more')
    try:
        paths = report(Path(args.run_dir), out, args.agent,
                       [Path(a) for a in args.against] if args.against else None)
        if args.animate:
            paths.extend(animate(Path(args.run_dir), out, max_frames=args.frames))
    except FileNotFoundError as exc:
        raise ScenarioError(f'report: {exc.filename} not found (is it a run directory?)')
    except ValueError as exc:
        raise ScenarioError(f'report: {exc}')
    except RuntimeError as exc:  # ffmpeg failed on the video; the GIF is written
        print(f'mas-sync: error: report: {exc}', file=sys.stderr)
        return 1
    for p in paths:
        print(p)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from .report import compare, compare_line
    if not args.tol >= 0.0:
        raise ScenarioError(f'compare: --tol {args.tol:g}: give a tolerance of 0 or more')
    try:
        result = compare(Path(args.run_a), Path(args.run_b), args.tol,
                         Path(args.plot) if args.plot else None)
    except FileNotFoundError as exc:
        raise ScenarioError(f'compare: {exc.filename} not found (is it a run directory?)')
    except ValueError as exc:
        raise ScenarioError(f'compare: {exc}')
    try:
        coverage = [run_coverage(Path(run)) for run in (args.run_a, args.run_b)]
    except ValueError as exc:  # a summary.json that is not JSON
        raise ScenarioError(f'compare: {exc}')
    problems = comparison_problems(*coverage, names=(args.run_a, args.run_b))
    result['coverage'] = coverage
    result['incomplete'] = problems
    for tag, title in zip('AB', result['runs']):
        print(f'{tag}: {title}')
    print(f"compared {result['common_records']} common records over "
          f"{result['time_span_s'][0]:g}-{result['time_span_s'][1]:g} s "
          f"({result['missing']} agent-records missing in one run)")
    print(compare_line(result))
    if problems:
        print(('accepted with --allow-missing: ' if args.allow_missing else
               'INCOMPLETE (equal only on the common records): ') + '; '.join(problems)
              + ('' if args.allow_missing else ' (--allow-missing accepts this)'))
    if args.json:  # the last line, for scripts
        print(json.dumps(result))
    if not result['equal']:
        return 1
    return EXIT_INCOMPLETE if problems and not args.allow_missing else 0


def cmd_bag_recover(args: argparse.Namespace) -> int:
    from ..ros.bag import recover
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.with_name(bag.name + '_recovered')
    try:
        counts = recover(bag, out)
    except (ValueError, FileExistsError) as exc:
        raise ScenarioError(f'bag-recover: {exc}')
    except ImportError:
        raise ScenarioError('bag-recover: needs the mcap and rosbags libraries '
                            '(scripts/setup_env.sh)')
    print(f'recovered {sum(counts.values())} messages on {len(counts)} topics into {out}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog='mas-sync', description='Multi-agent synchronization under failing links with '
        'the network transformation mapping: centralized simulation and gain design.')
    sub = parser.add_subparsers(dest='command', required=True)
    _add_simulate(sub)
    _add_design(sub)
    _add_report(sub)
    _add_compare(sub)
    _add_bag_recover(sub)
    _add_scenarios(sub)
    return parser


def _add_simulate(sub) -> None:
    """Add the ``simulate`` command."""
    p = sub.add_parser('simulate', help='run the centralized simulator')
    p.add_argument('scenario', help='packaged scenario name or YAML path')
    p.add_argument('--seed', type=int, default=1, help='seed of links and initial states '
                   "(default 1), as the spawner's --seed")
    p.add_argument('--horizon', type=finite_float, default=None, metavar='S',
                   help="sim seconds to run (default: the scenario's), as the spawner's "
                   '--horizon; the same as --set horizon=S')
    p.add_argument('--protocol', choices=PROTOCOLS, default=None,
                   help="the followers' protocol (default: the scenario's), as the "
                   "spawner's --protocol; the same as --set protocol=P")
    p.add_argument('--set', action='append', metavar='KEY=VALUE',
                   help='override a scenario key (mode, protocol, gain, control_period, '
                   'horizon, ... or a dotted key such as links.failure_rate)')
    p.add_argument('--schedule', metavar='LINKS_JSON',
                   help="replay this links.json instead of drawing links; give the run's "
                   '--seed too: it also draws the initial states')
    p.add_argument('--out', required=True, help='run directory to write')
    p.add_argument('--quiet', action='store_true', help='no progress output')
    p.add_argument('--allow-cost', type=finite_float, default=1.0, metavar='FACTOR',
                   help='raise the limits of the cost estimate made before a run by FACTOR '
                   f'(default 1: {DEFAULT_LIMITS.ticks:.0e} ticks, '
                   f'{DEFAULT_LIMITS.link_events:.0e} link events, '
                   f'{DEFAULT_LIMITS.memory_bytes / 2**30:g} GiB)')
    p.add_argument('--trace-format', choices=TRACE_FORMATS, default='auto',
                   help='trace.csv or trace.parquet (needs pyarrow); auto (the default): '
                   f'Parquet from {AUTO_PARQUET_MIN_ROWS:,} rows (agents + 1 times records) on')
    p.set_defaults(func=cmd_simulate)


def _add_design(sub) -> None:
    """Add the ``design`` command."""
    p = sub.add_parser('design', help='print the gain design and Theorem 1-2 quantities')
    p.add_argument('scenario', help='packaged scenario name or YAML path')
    p.add_argument('--set', action='append', metavar='KEY=VALUE',
                   help='override a scenario key, as simulate --set does')
    p.set_defaults(func=cmd_design)


def _add_report(sub) -> None:
    """Add the ``report`` command."""
    p = sub.add_parser('report', help='write the figures of a run directory (PNG)')
    p.add_argument('run_dir', help='a run directory (distributed or simulated)')
    p.add_argument('--agent', type=int, default=None,
                   help=f'agent of the reachability figure (default {DEFAULT_AGENT}, or 1 in a '
                   'smaller run)')
    p.add_argument('--against', action='append', metavar='RUN_DIR',
                   help='another run of the same scenario (e.g. another protocol on the same '
                   'links), drawn with it in versus.png; repeat for three or more runs')
    p.add_argument('--out', help='output folder (default RUN_DIR/report)')
    p.add_argument('--animate', action='store_true',
                   help='also network.gif (and network.mp4 where an ffmpeg exists): the '
                   'network at each record (needs links.json), as the live view draws it')
    p.add_argument('--frames', type=int, default=MAX_FRAMES, metavar='N',
                   help=f'most frames of network.gif (default {MAX_FRAMES}; a longer run is '
                   'drawn every few records)')
    p.set_defaults(func=cmd_report)


def _add_compare(sub) -> None:
    """Add the ``compare`` command."""
    p = sub.add_parser('compare', help='largest relative error difference of two runs, '
                       f'{DIFFERENCE_FORMULA}',
                       epilog='exit status: 0 equal within the tolerance over the same time '
                       'span with no agent-record missing; 1 different; 2 bad input (not '
                       f'a run directory); {EXIT_INCOMPLETE} equal on the common records but '
                       'a run misses agent-records or the runs cover different time spans '
                       '(one stopped early), unless --allow-missing')
    p.add_argument('run_a', help='a run directory (e.g. the distributed run)')
    p.add_argument('run_b', help='another of the same scenario (e.g. its simulation)')
    p.add_argument('--tol', type=finite_float, default=1e-6,
                   help='largest relative error difference taken as equal (default 1e-6)')
    p.add_argument('--plot', help='PNG of the difference over time')
    p.add_argument('--json', action='store_true', help='also print the result as JSON')
    p.add_argument('--allow-missing', action='store_true',
                   help='accept missing agent-records and different time spans (exit 0 if '
                   'the common records are equal)')
    p.set_defaults(func=cmd_compare)


def _add_bag_recover(sub) -> None:
    """Add the ``bag-recover`` command."""
    p = sub.add_parser('bag-recover', help="rebuild a killed monitor's bag (RUN_DIR/bag) "
                       'from its unfinished MCAP file')
    p.add_argument('bag', help='the bag directory (RUN_DIR/bag)')
    p.add_argument('--out', help='new bag directory (default BAG_recovered)')
    p.set_defaults(func=cmd_bag_recover)


def _add_scenarios(sub) -> None:
    """Add the ``scenarios`` command."""
    p = sub.add_parser('scenarios', help='list the packaged scenarios')
    p.set_defaults(func=cmd_scenarios)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``mas-sync``."""
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    try:
        return args.func(args)
    except ConfigurationError as exc:  # a scenario, a run directory: one line
        print(f'mas-sync: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print('mas-sync: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
