#!/usr/bin/env python3
"""
Check the paper's claims against real runs of the centralized simulator.

Runs the four tracking scenarios x {ntm, plain, hybrid} x {fixed, adaptive} over several
seeds in the sampled and the continuous mode, and the two observer scenarios the same way,
measures what the paper's claims are about, sets the hybrid protocol (issue 10, not in the
paper) against the other two, varies the failure/repair rates and the cyclic dwell time, and
writes ``docs/claims.md`` (plus the raw numbers in ``docs/claims.json``).

    .venv/bin/python scripts/check_claims.py [--seeds 5] [--continuous-seeds 5] [--out docs]

Nothing here is tuned to make a claim hold: the scenarios are the packaged ones, and every
verdict is computed from the numbers by the rule printed beside it.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import json
from pathlib import Path
import sys
import time

from mas_sync_ros.core.design import scenario_design
from mas_sync_ros.core.gains import decay_rate_limit, design_gains, theorem_quantities
from mas_sync_ros.core.gains import zoh_gain_cap
from mas_sync_ros.core.graph import unreachable_parts_strongly_connected
from mas_sync_ros.core.integrate import rk4_hold
from mas_sync_ros.core.metrics import REPORT_TIMES_S, summarize
from mas_sync_ros.core.plants import motor
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np

SCENARIOS = ('paper_manipulators_30', 'paper_motors_4', 'counterexample_3',
             'clustered_manipulators')
#: The distributed observers (Sec. 5.2), run the same way.
OBSERVER_SCENARIOS = ('observer_manipulators_30', 'observer_counterexample_3')
PROTOCOLS = ('ntm', 'plain', 'hybrid')
MODES = ('sampled', 'continuous')
#: Sensitivity: failure/repair-rate ratios lambda/mu, at each scenario's repair rate mu.
RATE_RATIOS = (0.5, 1.0, 2.0)
RATE_SCENARIOS = ('paper_manipulators_30', 'clustered_manipulators')
#: Sensitivity: dwell times of the cyclic scenarios, [s].
DWELLS_S = (1.0, 4.0)
DWELL_SCENARIOS = ('counterexample_3', 'paper_motors_4')
GAINS = ('fixed', 'adaptive')
#: Scenarios whose unreachable graph is checked for strong connectivity (hybrid section).
CHAIN_SCENARIOS = ('paper_manipulators_30', 'clustered_manipulators', 'paper_motors_4',
                   'counterexample_3')
#: "Converged": the largest error at the horizon is below this fraction of the initial one.
CONVERGED_FRACTION = 0.05
#: Motor reference "bounded" until the rotor angle first leaves [-2 pi, 2 pi].
SLIP_ANGLE_RAD = 2 * np.pi
#: The paper's "bounded for about 11 s": holds if the slip time is within this window, [s].
SLIP_WINDOW_S = (9.0, 13.0)
#: Integration step of the motor reference, [s], and the times its norm is recorded at.
MOTOR_STEP_S = 0.001
MOTOR_MARKS_S = (5.0, 10.0, 11.0, 12.0, 20.0, 30.0)
#: The zero-order-hold sweep: one scenario, fixed gain, a short horizon, one seed.
ZOH_SCENARIO = 'paper_manipulators_30'
ZOH_HORIZON_S = 10.0
ZOH_SEED = 1
ZOH_SETS = ['gain=fixed', f'horizon={ZOH_HORIZON_S:g}']
ZOH_MULTIPLES = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)
#: scripts/check_faults.py's section of claims.md, kept when the file is rewritten.
FAULTS_BEGIN, FAULTS_END = '<!-- faults:begin -->', '<!-- faults:end -->'


def run_grid(seeds, mode, names=SCENARIOS, sets=(), setting='default'):
    """Run ``names`` x protocols x {fixed, adaptive} x ``seeds`` in ``mode`` (``sets`` too)."""
    rows = []
    for name in names:
        for protocol in PROTOCOLS:
            for gain in GAINS:
                for seed in seeds:
                    sc = load_scenario(name, [f'mode={mode}', f'protocol={protocol}',
                                              f'gain={gain}', *sets])
                    res = simulate(sc, seed=seed)
                    s = summarize(res)
                    err = res.error_norm.max(axis=1)
                    s['max_error_series'] = {'t': res.t[::20].tolist(),
                                             'max_error': err[::20].tolist()}
                    s['max_false_reachable_s'] = float(max(s['false_reachable_time_s']))
                    s['final_errors'] = res.error_norm[-1].tolist()
                    s['setting'] = setting
                    rows.append(s)
                    print(f'{mode:10s} {name:26s} {setting:14s} {protocol:6s} {gain:8s} seed '
                          f'{seed}: final {s["final_max_error"]}  ({s["wall_time_s"]:.2f} s)',
                          file=sys.stderr, flush=True)
    return rows


def select(rows, **kw):
    return [r for r in rows if all(r[k] == v for k, v in kw.items())]


def converged(r):
    return (not r['diverged']) and r['final_max_error'] < CONVERGED_FRACTION * \
        r['initial_max_error']


def fmt(v):
    if v is None:
        return 'diverged'
    return f'{v:.3g}'


def error_table(rows, mode):
    times = ' | '.join(f'max err {t:g} s' for t in REPORT_TIMES_S)
    lines = ['| scenario | protocol | gain | ' + times
             + ' | converged (seeds) | mean unreachable |',
             '|---|---|---|' + '---|' * len(REPORT_TIMES_S) + '---|---|']
    for name in SCENARIOS:
        for protocol in PROTOCOLS:
            for gain in GAINS:
                sel = select(rows, scenario=name, protocol=protocol, gain=gain, mode=mode)
                cells = []
                for t in REPORT_TIMES_S:
                    vals = [r['max_error_at'].get(f'{t:g}') for r in sel]
                    vals = [v for v in vals if v is not None]
                    if not vals:
                        cells.append('-')
                    elif len(vals) == 1:
                        cells.append(fmt(vals[0]))
                    else:
                        cells.append(f'{np.median(vals):.3g} [{min(vals):.2g}, {max(vals):.2g}]')
                n_conv = sum(converged(r) for r in sel)
                unreach = np.mean([r['mean_unreachable_agents'] for r in sel])
                lines.append(f'| {name} | {protocol} | {gain} | ' + ' | '.join(cells)
                             + f' | {n_conv}/{len(sel)} | {unreach:.2f} |')
    return lines


def motor_reference():
    """Time at which the motor leader's rotor first slips, for both damping signs."""
    sc = load_scenario('paper_motors_4')
    out = {}
    for damping in ('equation', 'printed'):
        plant = motor(damping)
        x = sc.initial.leader[None, :].copy()
        h, t, slip = MOTOR_STEP_S, 0.0, None
        norms = {}
        while t < sc.simulation.horizon - 1e-9:
            x = rk4_hold(plant.rhs, x, h, 1)
            t += h
            if slip is None and abs(x[0, 0]) > SLIP_ANGLE_RAD:
                slip = t
            for mark in MOTOR_MARKS_S:
                if abs(t - mark) < h / 2:
                    norms[f'{mark:g}'] = float(np.linalg.norm(x[0]))
            if not np.all(np.isfinite(x)) or np.abs(x).max() > 1e200:
                break
        out[damping] = {'slip_time_s': slip, 'leader_norm_at': norms}
    return out


def zoh_sweep():
    """Where a sampled fixed-gain run breaks, in multiples of the automatic cap."""
    sc = load_scenario(ZOH_SCENARIO, ZOH_SETS)
    res0 = simulate(sc, seed=ZOH_SEED)
    cap = zoh_gain_cap(sc.topology, res0.zoh_critical_gain)
    out = []
    for mult in ZOH_MULTIPLES:
        kappa = float(mult * cap.min())
        s = summarize(simulate(load_scenario(ZOH_SCENARIO, [*ZOH_SETS, f'kappa={kappa}']),
                               seed=ZOH_SEED))
        out.append({'multiple_of_min_cap': mult, 'kappa': kappa, 'diverged': s['diverged'],
                    'final_max_error': s['final_max_error']})
    unc = summarize(simulate(load_scenario(ZOH_SCENARIO, [
        'gain_cap=none', f'horizon={ZOH_HORIZON_S:g}']), seed=ZOH_SEED))
    return {'g_crit': res0.zoh_critical_gain, 'min_cap': float(cap.min()),
            'max_cap': float(cap.max()), 'fixed': out,
            'adaptive_uncapped_diverged': unc['diverged'],
            'adaptive_uncapped_diverged_at_s': unc.get('diverged_at_s')}


def rate_limits(name):
    """Open-loop growth and best closed-loop decay of a scenario's loop (core.gains)."""
    sc = load_scenario(name)
    return asdict(decay_rate_limit(sc.plant, scenario_design(sc)))


def per_agent(rows, limits):
    """Split the final errors of agents below and above the break-even reachable fraction (ntm)."""
    below, above = [], []
    for r in select(rows, scenario='paper_manipulators_30', protocol='ntm', mode='sampled'):
        if r['diverged']:
            continue
        errs = r['final_errors']
        for frac, err in zip(r['reachable_fraction'], errs):
            (below if frac < limits['break_even_reachable_fraction'] else above).append(err)
    return below, above


def finals(rows, **kw):
    """Return the final largest errors by seed (a diverged run counts as infinite)."""
    return {r['seed']: (np.inf if r['final_max_error'] is None else r['final_max_error'])
            for r in select(rows, **kw)}


def med_worst(vals):
    """Median and worst (largest) of a seed -> value map, as one cell."""
    v = list(vals.values())
    return f'{fmt_inf(np.median(v))} / {fmt_inf(max(v))}'


def fmt_inf(v):
    return 'diverged' if not np.isfinite(v) else f'{v:.3g}'


#: Relative difference below which two final errors count as equal: the continuous mode's
#: solver takes different steps under different protocols (rtol 1e-8 per step), so runs that
#: are the same dynamics (hybrid and ntm on the counterexample) differ in the last digits.
TIE_RTOL = 1e-5


def lt(a, b):
    """Return whether ``a`` is below ``b`` by more than the tie tolerance."""
    return bool(a < b * (1 - TIE_RTOL))


def le(a, b):
    """Return whether ``a`` is at most ``b`` up to the tie tolerance."""
    return not lt(b, a)


def winner(med):
    """Protocol(s) with the lowest median, ties (TIE_RTOL) joined with '='."""
    best = min(med.values())
    return '='.join(p for p in PROTOCOLS if le(med[p], best))


def three_way(rows, name, mode, gain, setting='default'):
    """
    Hybrid against ntm and plain on one scenario, mode and gain, seed by seed.

    Rules (fixed before the runs; a diverged run is an infinite error): *converges where
    ntm does*: every seed in which ntm converged, hybrid converged too.  *At least as good
    as plain where plain beats ntm* (only where plain's median is below ntm's): hybrid's
    median and worst seed are both at most plain's.  *Beats both*: hybrid's median and
    worst seed are both below the other two protocols'.
    """
    kw = {'scenario': name, 'mode': mode, 'gain': gain, 'setting': setting}
    f = {p: finals(rows, protocol=p, **kw) for p in PROTOCOLS}
    conv = {p: {r['seed'] for r in select(rows, protocol=p, **kw) if converged(r)}
            for p in PROTOCOLS}
    med = {p: float(np.median(list(f[p].values()))) for p in PROTOCOLS}
    worst = {p: float(max(f[p].values())) for p in PROTOCOLS}
    plain_better = lt(med['plain'], med['ntm'])
    return {
        'scenario': name, 'mode': mode, 'gain': gain, 'setting': setting,
        'seeds': len(f['hybrid']), 'finals': f, 'median': med, 'worst': worst,
        'converged': {p: len(conv[p]) for p in PROTOCOLS},
        'converges_where_ntm_does': conv['ntm'] <= conv['hybrid'],
        'plain_beats_ntm': plain_better,
        'as_good_as_plain': (le(med['hybrid'], med['plain']) and
                             le(worst['hybrid'], worst['plain'])) if plain_better else None,
        'beats_both': all(lt(med['hybrid'], med[p]) and lt(worst['hybrid'], worst[p])
                          for p in ('ntm', 'plain')),
        'seeds_below': {p: sum(lt(f['hybrid'][k], f[p][k]) for k in f['hybrid'])
                        for p in ('ntm', 'plain')},
        'winner': winner(med),
    }


def yes_no(v):
    return '-' if v is None else ('yes' if v else '**no**')


def three_way_table(cmps):
    lines = ['| scenario | mode | gain | ntm median / worst | plain median / worst | '
             'hybrid median / worst | converged ntm/plain/hybrid | hybrid below ntm, plain '
             '(seeds) | converges where ntm does | as good as plain where plain beats ntm | '
             'beats both |', '|---|---|---|---|---|---|---|---|---|---|---|']
    for c in cmps:
        cells = [med_worst(c['finals'][p]) for p in PROTOCOLS]
        conv = '/'.join(str(c['converged'][p]) for p in PROTOCOLS)
        lines.append(f"| {c['scenario']} | {c['mode']} | {c['gain']} | " + ' | '.join(cells)
                     + f" | {conv} of {c['seeds']} | {c['seeds_below']['ntm']}, "
                     f"{c['seeds_below']['plain']} of {c['seeds']} | "
                     f"{yes_no(c['converges_where_ntm_does'])} | {yes_no(c['as_good_as_plain'])}"
                     f" | {yes_no(c['beats_both'])} |")
    return lines


def sensitivity_table(cmps, label):
    lines = [f'| scenario | {label} | gain | ntm median / worst | plain median / worst | '
             'hybrid median / worst | converged ntm/plain/hybrid | best (median) | '
             'hybrid beats both |', '|---|---|---|---|---|---|---|---|---|']
    for c in cmps:
        cells = [med_worst(c['finals'][p]) for p in PROTOCOLS]
        conv = '/'.join(str(c['converged'][p]) for p in PROTOCOLS)
        lines.append(f"| {c['scenario']} | {c['setting']} | {c['gain']} | "
                     + ' | '.join(cells) + f" | {conv} of {c['seeds']} | {c['winner']} | "
                     f"{yes_no(c['beats_both'])} |")
    return lines


def chain_time_fraction(name, seeds, horizon):
    """Fraction of time the unreachable agents' hybrid graph has a part not strongly connected."""
    sc = load_scenario(name)
    bad = total = 0.0
    for seed in seeds:
        for t0, t1, live in sc.link_schedule(seed).segments(horizon):
            total += t1 - t0
            bad += (t1 - t0) * (not unreachable_parts_strongly_connected(sc.topology, live))
    return bad / total


def _where(cmps):
    return ', '.join(f"{c['scenario']} {c['mode']} {c['gain']}"
                     + ('' if c['setting'] == 'default' else f" ({c['setting']})")
                     for c in cmps) or 'none'


def _and(items, word='and'):
    """Join ``items`` as prose: 'a', 'a and b', 'a, b and c'."""
    items = list(items)
    return items[0] if len(items) == 1 else f'{", ".join(items[:-1])} {word} {items[-1]}'


def _values(values, unit=''):
    """Return the distinct ``values`` (sorted, %g, joined with '/'), then ``unit``."""
    return '/'.join(f'{v:g}' for v in sorted(set(values))) + unit


def _ms(periods_s):
    """Return control periods [s] as milliseconds: '10 ms'."""
    return _values((1000 * h for h in periods_s), ' ms')


@dataclass
class Runs:
    """Everything the report is written from: what was run, and its results."""

    args: argparse.Namespace
    seeds: list
    c_seeds: list
    #: Overrides added to every grid run (``--horizon``).
    quick: list
    sampled: list
    continuous: list
    mref: dict
    sweep: dict
    limits: dict
    below: list
    above: list
    obs_rows: list
    obs_continuous: list
    rate_rows: list
    rate_cmps: list
    dwell_rows: list
    dwell_cmps: list
    cmps: list
    obs_cmps: list
    chains: dict
    obs_limits: dict
    #: The paper_manipulators_30 scenario and its Theorem 2 quantities.
    theorem_sc: object
    tq: object

    @property
    def rows(self):
        """Return the tracking runs of both modes."""
        return self.sampled + self.continuous

    def scenario(self, name, mode='sampled'):
        """Load the scenario ``name`` as the grid ran it (``--horizon`` applied)."""
        return load_scenario(name, [f'mode={mode}', *self.quick])

    def horizon(self, names, mode='sampled'):
        """Return the horizons the grid ran ``names`` with, e.g. '30 s'."""
        return _values((self.scenario(n, mode).simulation.horizon for n in names), ' s')


def parse_args(argv=None):
    """Parse the command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--horizon', type=float, default=None,
                        help="override every grid run's horizon [s] (a quick smoke test only)")
    parser.add_argument('--continuous-seeds', type=int, default=None,
                        help='seeds of the continuous mode (default: --seeds)')
    parser.add_argument('--out', default='docs')
    return parser.parse_args(argv)


def command_line(args):
    """Return the options of this invocation that change what is run, as typed."""
    text = f'--seeds {args.seeds}'
    if args.continuous_seeds is not None:
        text += f' --continuous-seeds {args.continuous_seeds}'
    if args.horizon is not None:
        text += f' --horizon {args.horizon:g}'
    return text


def rate_sensitivity(grid, seeds):
    """Run lambda = RATE_RATIOS x mu on RATE_SCENARIOS (sampled); rows and comparisons."""
    rows, cmps = [], []
    for name in RATE_SCENARIOS:
        mu = load_scenario(name).links.repair_rate
        for ratio in RATE_RATIOS:
            setting = f'{ratio:g}'
            rows += grid(seeds, 'sampled', [name], [
                f'links.failure_rate={ratio * mu}', f'links.repair_rate={mu}'], setting)
            cmps += [three_way(rows, name, 'sampled', g, setting) for g in GAINS]
    return rows, cmps


def dwell_sensitivity(grid, seeds):
    """Run each dwell of DWELLS_S on DWELL_SCENARIOS (sampled); rows and comparisons."""
    rows, cmps = [], []
    for name in DWELL_SCENARIOS:
        for dwell in DWELLS_S:
            setting = f'{dwell:g} s'
            rows += grid(seeds, 'sampled', [name], [f'links.dwell={dwell}'], setting)
            cmps += [three_way(rows, name, 'sampled', g, setting) for g in GAINS]
    return rows, cmps


def run_all(args):
    """Run everything the report needs (the long part), in the order it is logged."""
    seeds = list(range(1, args.seeds + 1))
    c_seeds = list(range(1, (args.seeds if args.continuous_seeds is None
                             else args.continuous_seeds) + 1))
    quick = [] if args.horizon is None else [f'horizon={args.horizon}']

    def grid(seeds_, mode, names=SCENARIOS, sets=(), setting='default'):
        return run_grid(seeds_, mode, names, [*sets, *quick], setting)

    sampled = grid(seeds, 'sampled')
    continuous = grid(c_seeds, 'continuous')
    mref = motor_reference()
    sweep = zoh_sweep()
    limits = rate_limits('paper_manipulators_30')
    below, above = per_agent(sampled + continuous, limits)
    obs_rows = grid(seeds, 'sampled', OBSERVER_SCENARIOS)
    obs_continuous = grid(c_seeds, 'continuous', OBSERVER_SCENARIOS)
    rate_rows, rate_cmps = rate_sensitivity(grid, seeds)
    dwell_rows, dwell_cmps = dwell_sensitivity(grid, seeds)
    cmps = [three_way(sampled + continuous, name, mode, g)
            for mode in MODES for name in SCENARIOS for g in GAINS]
    obs_cmps = [three_way(obs_rows + obs_continuous, name, mode, g)
                for mode in MODES for name in OBSERVER_SCENARIOS for g in GAINS]
    chains = {name: chain_time_fraction(name, seeds, load_scenario(name).simulation.horizon)
              for name in CHAIN_SCENARIOS}
    obs_limits = {name: rate_limits(name) for name in OBSERVER_SCENARIOS}
    sc = load_scenario('paper_manipulators_30')
    design = design_gains(sc.plant, k_star=sc.control.k_star)
    tq = theorem_quantities(sc.plant, sc.topology, design, sc.control.kappa,
                            sc.links.failure_rate, sc.links.repair_rate)
    return Runs(args=args, seeds=seeds, c_seeds=c_seeds, quick=quick, sampled=sampled,
                continuous=continuous, mref=mref, sweep=sweep, limits=limits, below=below,
                above=above, obs_rows=obs_rows, obs_continuous=obs_continuous,
                rate_rows=rate_rows, rate_cmps=rate_cmps, dwell_rows=dwell_rows,
                dwell_cmps=dwell_cmps, cmps=cmps, obs_cmps=obs_cmps, chains=chains,
                obs_limits=obs_limits, theorem_sc=sc, tq=tq)


# --- the verdicts ----------------------------------------------------------------------------

def conv_count(rows, name, protocol, gain, mode='sampled'):
    """Count converged runs and all runs of one scenario, protocol, gain and mode."""
    sel = select(rows, scenario=name, protocol=protocol, gain=gain, mode=mode)
    return sum(converged(r) for r in sel), len(sel)


def final_median(rows, name, protocol, gain, mode='sampled'):
    """Return the median final largest error over seeds (diverged counts as infinite)."""
    vals = [r['final_max_error'] for r in select(rows, scenario=name, protocol=protocol,
                                                 gain=gain, mode=mode)]
    vals = [np.inf if v is None else v for v in vals]
    return float(np.median(vals))


def verdicts(runs):
    """Check each claim by its rule: (claim, verdict, evidence, rule) per claim."""
    rows, obs_rows, mref, tq = runs.rows, runs.obs_rows, runs.mref, runs.tq
    out = []

    def claim(text, ok, evidence, rule):
        out.append((text, 'holds' if ok is True else ('does not hold' if ok is False
                                                      else ok), evidence, rule))

    def med(name, protocol, gain):
        return final_median(rows, name, protocol, gain)

    # 1. With the mapping, the manipulators synchronize under exponential faults.
    c = [conv_count(rows, 'paper_manipulators_30', 'ntm', g) for g in GAINS]
    claim('Sec. 6.1 / Fig. 6: with the mapping, all '
          f'{load_scenario("paper_manipulators_30").n_agents} manipulators track the leader '
          'under exponential link faults (fixed and adaptive gain)',
          all(a == b for a, b in c),
          f'converged in {c[0][0]}/{c[0][1]} seeds (fixed), {c[1][0]}/{c[1][1]} (adaptive); '
          f'median final max error {med("paper_manipulators_30", "ntm", "fixed"):.3g}'
          f' / {med("paper_manipulators_30", "ntm", "adaptive"):.3g}',
          f'converged = max error at {runs.horizon(["paper_manipulators_30"])} < '
          f'{CONVERGED_FRACTION:g} x initial, every seed')
    # 2. Without the mapping it fails (the paper's motivation, Sec. 1 / 3.1).
    p = [conv_count(rows, 'paper_manipulators_30', 'plain', g) for g in GAINS]
    better = all(med('paper_manipulators_30', 'plain', g) > med('paper_manipulators_30', 'ntm', g)
                 for g in GAINS)
    claim('Sec. 1: without the mapping, synchronization fails for the manipulators',
          (not any(a for a, _ in p)) and better,
          f'plain converged in {p[0][0]}/{p[0][1]} (fixed), {p[1][0]}/{p[1][1]} (adaptive); '
          'median final max error plain vs ntm: '
          + ', '.join(f'{g} {med("paper_manipulators_30", "plain", g):.3g} vs '
                      f'{med("paper_manipulators_30", "ntm", g):.3g}' for g in GAINS),
          'holds if plain converges in no seed and ends worse than ntm')
    # 3. Motor reference bounded ~11 s, then unbounded.
    eq, pr = mref['equation']['slip_time_s'], mref['printed']['slip_time_s']
    lo, hi = SLIP_WINDOW_S
    growth = float(np.linalg.eigvals(motor('printed').A).real.max())
    claim('Sec. 6.2: the motor reference is bounded for about 11 s, then unbounded',
          eq is not None and lo <= eq <= hi,
          f'with A[1,1] = -D/M (the equation) the leader rotor first slips past '
          f'{SLIP_ANGLE_RAD / np.pi:g} pi at {fmt(eq)} s and its angle then grows without '
          f'bound; with the printed +D/M it slips at {fmt(pr)} s (mode e^({growth:g}t)), so '
          'the default is -D/M',
          f'holds if the slip time is within {lo:g}-{hi:g} s for the default plant')
    # 4. Motors: mapping converges, plain diverges after 11 s.
    mc = [conv_count(rows, 'paper_motors_4', 'ntm', g) for g in GAINS]
    mp = [med('paper_motors_4', 'plain', g) for g in GAINS]
    mn = [med('paper_motors_4', 'ntm', g) for g in GAINS]
    claim('Sec. 6.2 / Fig. 10: for the motors the mapping converges while the plain protocol '
          'diverges after 11 s', all(a == b for a, b in mc) and all(x > y for x, y in zip(mp, mn)),
          f'ntm converged in {mc[0][0]}/{mc[0][1]} (fixed), {mc[1][0]}/{mc[1][1]} (adaptive); '
          f'median final max error ntm {mn[0]:.3g}/{mn[1]:.3g}, plain {mp[0]:.3g}/{mp[1]:.3g} '
          '(fixed/adaptive)', 'holds if ntm converges in every seed and ends below plain')
    # 5. Counterexample.
    cc = [conv_count(rows, 'counterexample_3', 'ntm', g) for g in GAINS]
    cp = [conv_count(rows, 'counterexample_3', 'plain', g) for g in GAINS]
    claim('Sec. 3.1: in the three-topology cycle the plain protocol never synchronizes, the '
          'mapping does', all(a == b for a, b in cc) and not any(a for a, _ in cp),
          f'ntm converged {cc[0][0]}/{cc[0][1]}, {cc[1][0]}/{cc[1][1]}; plain converged '
          f'{cp[0][0]}/{cp[0][1]}, {cp[1][0]}/{cp[1][1]} (fixed, adaptive); median final error '
          f'ntm {med("counterexample_3", "ntm", "fixed"):.3g}, plain '
          f'{med("counterexample_3", "plain", "fixed"):.3g} (fixed)',
          'holds if ntm converges in every seed and plain in none')
    # 6. Adaptive gains converge to constants (Theorem 3's remark).
    growth = [max(r['final_gains']) for r in select(
        rows, scenario='paper_manipulators_30', protocol='ntm', gain='adaptive',
        mode='continuous')]
    claim('Theorem 3: the adaptive gains stay bounded (converge to constants)',
          'see evidence',
          f'continuous mode, uncapped: largest final gamma {fmt(max(growth))}; sampled mode '
          'caps the gain (see the ZOH section)', 'reported, no verdict rule')
    # 7. Corollary 2: the distributed observer with the mapping.
    for name in OBSERVER_SCENARIOS:
        ntm_ok, plain_ok, total = observer_counts(obs_rows, name)
        omed = {p_: float(np.median([r['final_max_error'] for r in select(
            obs_rows, scenario=name, protocol=p_) if r['final_max_error'] is not None]))
            for p_ in PROTOCOLS}
        claim(f'Corollary 2 ({name}): with the mapping, the distributed observer estimates '
              'the unbounded external system although no topology has a spanning tree',
              ntm_ok == total,
              f'ntm converged in {ntm_ok}/{total} runs (fixed and adaptive x seeds), median '
              f'final max error {omed["ntm"]:.3g}; for comparison plain converged in '
              f'{plain_ok}/{total}, median {omed["plain"]:.3g}; see the observer section',
              'holds if ntm converges in every run (the corollary says nothing of plain)')
    # 8. The sufficient condition.
    claim('Theorem 2: the sufficient condition wp_star > (1 - m_c)/m_c wp_diamond can be met',
          tq.condition_paper or tq.condition_depth,
          f'kappa = {runs.theorem_sc.control.kappa:g}: guaranteed rate wp_star = '
          f'{tq.convergence_rate:.3g} 1/s, wp_diamond = {tq.divergence_rate:.3g} 1/s, m_c = '
          f'{tq.m_c_paper:.3g} (depth-based {tq.m_c_depth:.3g})',
          'evaluated by mas-sync design on the healthy graph')
    return out


def observer_counts(obs_rows, name):
    """Count converged ntm runs, converged plain runs and ntm runs of an observer scenario."""
    return (sum(converged(r) for r in select(obs_rows, scenario=name, protocol='ntm')),
            sum(converged(r) for r in select(obs_rows, scenario=name, protocol='plain')),
            len(select(obs_rows, scenario=name, protocol='ntm')))


# --- the sections of claims.md ---------------------------------------------------------------

def header_section(runs, elapsed_s):
    """Write the title and what was run."""
    seeds, c_seeds = runs.seeds, runs.c_seeds
    periods = [runs.scenario(n).simulation.control_period
               for n in SCENARIOS + OBSERVER_SCENARIOS]
    return [
        "# The paper's claims, checked",
        '',
        f'Generated by `scripts/check_claims.py {command_line(runs.args)}` in '
        f'{elapsed_s:.0f} s (numbers: `docs/claims.json`).  Sampled mode: {_ms(periods)} '
        'control period, zero-order hold, the sampled contract of `core/simulate.py`, '
        f'seeds {seeds[0]}-{seeds[-1]}; continuous mode: seeds {c_seeds[0]}-{c_seeds[-1]}.  '
        'Cells: median [min, max] over seeds of the largest tracking error |x_i - x0| over '
        'agents.  Protocols: `ntm` (the mapping, beta_ij = alpha_ij l_i l_j), `plain` '
        '(beta = alpha) and `hybrid` (issue 10, not in the paper: beta_ij = alpha_ij where i '
        "is unreachable, alpha_ij l_j where it is reachable).  The paper's claims are about "
        'the first two; the hybrid protocol has its own section.',
    ]


def verdicts_section(checked):
    """Write the table of verdicts."""
    lines = ['', '## Verdicts', '', '| claim | verdict | evidence | rule |', '|---|---|---|---|']
    for text, verdict, evidence, rule in checked:
        lines.append(f'| {text} | **{verdict}** | {evidence} | {rule} |')
    return lines


def mapping_section(runs):
    """Write why the mapping does not win for the manipulators (rates, per-agent split)."""
    limits, below, above = runs.limits, runs.below, runs.above
    return ['', '## Why the mapping does not win for the manipulators', '',
            f'Open-loop, the error of an isolated agent grows at most at max Re eig(A) = '
            f'{limits["open_loop_growth"]:.3g} 1/s.  Reachable, it decays at most at '
            f'{limits["best_closed_loop_decay"]:.3g} 1/s: the slowest mode of A - g B calK '
            f'stops improving as g grows (best at g = {limits["gain_at_best"]:.3g}; it '
            'tends to the zeros of the loop), so Remark 2\'s "larger gains give a larger '
            'rate" fails for this plant with calK = K K^T B^T P.  Under the mapping an agent '
            'reachable a fraction m of the time converges only if m x decay > (1 - m) x '
            f'growth, i.e. m > {limits["break_even_reachable_fraction"]:.3f}.  Over the '
            f'{len(runs.seeds)} seeds (ntm, sampled), agents below that fraction end with '
            f'median error {np.median(below) if below else float("nan"):.3g} '
            f'({len(below)} agent-runs), those above with {np.median(above):.3g} '
            f'({len(above)} agent-runs).  Without the mapping the unreachable agents still '
            'couple to each other and, through the links that come and go, to the reachable '
            'ones; with a reference this weakly unstable that coupling helps more than the '
            'contamination hurts.']


def hybrid_section(runs):
    """Write the hybrid protocol's section: verdicts, tables, sensitivity, theory."""
    return (hybrid_verdict_section(runs) + rate_sensitivity_section(runs)
            + dwell_sensitivity_section(runs) + hybrid_theory_section(runs))


def hybrid_verdict_section(runs):
    """Write how hybrid compares with the other two, and the table of all settings."""
    every = runs.cmps + runs.obs_cmps
    no_conv = [c for c in every if not c['converges_where_ntm_does']]
    plain_rows = [c for c in every if c['plain_beats_ntm']]
    not_plain = [c for c in plain_rows if not c['as_good_as_plain']]
    both = [c for c in every if c['beats_both']]
    wins = {p: sum(p in c['winner'].split('=') for c in every) for p in PROTOCOLS}
    sens = runs.rate_cmps + runs.dwell_cmps
    sens_wins = {p: sum(p in c['winner'].split('=') for c in sens) for p in PROTOCOLS}
    overall = 'beats both' if len(both) == len(every) else 'does not beat both'
    n_seeds = (f'{len(runs.seeds)}' if len(runs.seeds) == len(runs.c_seeds)
               else f'{len(runs.seeds)} sampled / {len(runs.c_seeds)} continuous')
    return ['', '## Beyond the paper: the hybrid protocol (issue 10)', '',
            'beta_ij = alpha_ij where agent i is unreachable, alpha_ij l_j where it is '
            'reachable: a reachable agent drops its unreachable in-neighbours as under the '
            'mapping, and the unreachable agents keep plain consensus among themselves (a '
            'live in-neighbour of an unreachable agent is itself unreachable).  Each agent '
            "decides from its own announcement and its neighbours', so the distributed rule "
            'needs no new message; a lockstep distributed run equals the sampled simulation '
            'to 1e-9 (`test/system/test_system.py`).  Every run below uses the same links and '
            'initial states for the three protocols (same seed).', '',
            '### Verdict', '',
            f'Over {len(every)} settings ({len(SCENARIOS)} tracking and '
            f'{len(OBSERVER_SCENARIOS)} observer scenarios x {_and(MODES)} x {_and(GAINS)} '
            f'gain, {n_seeds} seeds each), the hybrid protocol **{overall}** other protocols:',
            '',
            f'- it beats both (median and worst seed below both) in {len(both)} of '
            f'{len(every)}: {_where(both)};',
            f'- it converges in every seed in which the mapping converges in '
            f'{len(every) - len(no_conv)} of {len(every)} settings; not in: {_where(no_conv)};',
            f'- plain beats the mapping (median) in {len(plain_rows)} settings; there hybrid '
            f'is at least as good as plain (median and worst seed) in '
            f'{len(plain_rows) - len(not_plain)} of them; not in: {_where(not_plain)};',
            '- lowest median (ties counted for each): '
            + ', '.join(f'{p} in {wins[p]}' for p in PROTOCOLS)
            + f' of {len(every)} settings; in the sensitivity runs below '
            + ', '.join(f'{p} in {sens_wins[p]}' for p in PROTOCOLS) + f' of {len(sens)}.',
            '', 'Rules (fixed before the runs; a diverged run counts as an infinite error): '
            '*converges where ntm does*: every seed in which ntm converged (largest error at '
            f'the horizon below {CONVERGED_FRACTION:g} x the initial one), hybrid converged '
            "too.  *As good as plain where plain beats ntm*: only where plain's median final "
            "error is below ntm's; hybrid's median and worst seed are both at most plain's.  "
            "*Beats both*: hybrid's median and worst seed are both below the other two's.  "
            f'Values within {TIE_RTOL:g} relative count as equal (solver noise).  '
            'Cells: final largest error over agents at the horizon, median / worst seed.', '',
            '### All packaged scenarios', ''] + three_way_table(every)


def rate_sensitivity_section(runs):
    """Write hybrid against the others as the failure rate varies."""
    packaged = {}
    for name in RATE_SCENARIOS:
        links = load_scenario(name).links
        lam, mu = links.failure_rate, links.repair_rate
        text = (f'mu = {mu:g} 1/s; the packaged value is lambda = {lam:g}, i.e. '
                f'{lam / mu:.2g}')
        packaged.setdefault(text, []).append(name)
    rates = ('; '.join(packaged) if len(packaged) == 1 else
             '; '.join(f'{", ".join(names)}: {text}' for text, names in packaged.items()))
    return ['', '### Sensitivity: failure and repair rates', '',
            'Sampled mode, seeds as above, the failure rate lambda set to '
            f'{_and(f"{r:g}" for r in RATE_RATIOS)} times the repair rate mu of the scenario '
            f'({rates}).', ''] + sensitivity_table(runs.rate_cmps, 'lambda / mu')


def dwell_sensitivity_section(runs):
    """Write hybrid against the others as the dwell of the cyclic scenarios varies."""
    packaged = {load_scenario(name).links.dwell for name in DWELL_SCENARIOS}
    held = _and([f'{d:g} s' + (' (packaged)' if d in packaged else '') for d in DWELLS_S],
                'or')
    return ['', '### Sensitivity: dwell time of the cyclic scenarios', '',
            f'Sampled mode, each topology held {held}.  In counterexample_3 no '
            'unreachable agent ever has a live in-arc, so hybrid is the mapping exactly '
            '(`test/unit/test_report.py` compares them: difference 0).', ''] \
        + sensitivity_table(runs.dwell_cmps, 'dwell')


def hybrid_theory_section(runs):
    """Write what of the paper's proofs carries over to hybrid (no theorem claimed)."""
    chains, limits = runs.chains, runs.limits
    pct = {k: f'{100 * v:.0f} %' for k, v in chains.items()}
    return ['', "### What of the paper's argument carries over", '',
            "No theorem is claimed for the hybrid protocol here.  What the paper's proofs "
            'give, read for it:', '',
            '- **The split (Lemma 3).**  With exact reachability no live arc runs from a '
            'reachable agent to an unreachable one (it would make it reachable), and hybrid '
            'removes the arcs from unreachable agents into reachable ones, so H = L + S is '
            "block diagonal: the reachable block is the mapping's H_star exactly, the other "
            'block a pin-free Laplacian L_diamond of the unreachable agents '
            '(`test/unit/test_graph.py`, 200 random graphs).  With announced reachability '
            '(Algorithm 1, one hop per tick) the blocks are those of the announcements, as '
            'for the mapping.',
            '- **Theorem 1 carries over unchanged**: its proof uses only xi_star = (H_star x '
            "I) e_star and the reachable agents' dynamics, which are the same under both "
            'protocols.  So does its adaptive counterpart on the reachable part, but not the '
            "boundedness of every gain: under hybrid an unreachable agent's xi_i is not "
            'zero, so its adaptive gain keeps growing while it disagrees with its unreachable '
            'neighbours (under the mapping it is frozen).',
            '- **Theorem 2, step 1 (the divergence rate of the unreachable agents) does not '
            'carry over in general.**  The paper writes that step with a coupling term '
            '-(Upsilon L_diamond x B calK) e_diamond and a Theta_diamond with sym(Theta '
            'L_diamond) >= 0; under the mapping L_diamond = 0 and the bound is the open-loop '
            'one.  Under hybrid, with V = e^T (Theta x P) e, the coupling adds -2 e^T '
            '(sym(Theta Upsilon L_diamond) x P B K K^T B^T P) e, which is <= 0 if sym(Theta '
            'Upsilon L_diamond) >= 0.  For one equal fixed gain that needs a positive '
            'diagonal Theta with sym(Theta L_diamond) >= 0: it exists when every connected '
            'part of the unreachable graph is strongly connected (Theta = its left null '
            'vector) and never for a directed chain (`test/unit/test_graph.py`).  Measured over '
            'the links of these runs (seeds as above), the unreachable graph has a part '
            f"that is not strongly connected {pct['paper_manipulators_30']} of the time on "
            'the manipulators, '
            f"{pct['clustered_manipulators']} on the clustered graph, "
            f"{pct['paper_motors_4']} on the motors and {pct['counterexample_3']} on the "
            'counterexample.  There, and for the adaptive gain (unequal gains), we have no '
            'bound on the divergence rate and claim none.',
            '- **Theorem 2, step 2 does not carry over as written**: it multiplies bounds '
            'agent by agent.  Under the mapping an unreachable agent evolves alone; under '
            'hybrid it is pulled towards its unreachable neighbours, so an agent that has '
            'just converged can be pulled back by one that has not.  At best a bound on the '
            'unreachable block as a whole survives.',
            '- **Remark 2** (synchronization is decided by the reachable agents; larger gains '
            'help) holds for hybrid exactly as far as for the mapping, since the reachable '
            'part is the same; for these plants it is limited by the saturating decay rate '
            f'({limits["best_closed_loop_decay"]:.3g} 1/s at best on the manipulator, see '
            'above).  In the unreachable part a larger gain only speeds up agreement: in the '
            'linear part of the dynamics the weighted mean error of a strongly connected '
            'unreachable part (weights: the left null vector of L_diamond) grows at the '
            'open-loop rate whatever the gain.  What hybrid changes is *which* error an '
            'agent carries into its next reachable interval: an average over its unreachable '
            'neighbours instead of its own.']


def observer_section(runs):
    """Write the observer section: sampled table, break-even fractions, continuous table."""
    seeds, c_seeds, obs_rows = runs.seeds, runs.c_seeds, runs.obs_rows
    pins = ', '.join(str(p) for p in load_scenario('observer_manipulators_30').topology.pins)
    lines = ['', '## The distributed observer (Sec. 5.2, Corollary 2)', '',
             'Estimation error |x_hat_i - x0| (largest over agents), sampled mode, seeds '
             f'{seeds[0]}-{seeds[-1]}, median [min, max].  `observer_manipulators_30`: the '
             f'manipulator as the external system, only the pins {pins} measure y0 = q1 '
             '(link angle), the network and faults of paper_manipulators_30.  '
             "`observer_counterexample_3`: Sec. 3.1's three-topology cycle, the agent the "
             'leader reaches measures y0 = (q1, q2).  The distributed nodes run the same '
             'observer and equal this simulation to 1e-6 in lockstep '
             '(`test/system/test_system.py`, '
             '`test/unit/test_agent.py`).', '',
             '| scenario | protocol | gain | '
             + ' | '.join(f'max err {t:g} s' for t in REPORT_TIMES_S)
             + ' | converged (seeds) | diverged (seeds) |',
             '|---|---|---|' + '---|' * len(REPORT_TIMES_S) + '---|---|']
    for name in OBSERVER_SCENARIOS:
        for protocol in PROTOCOLS:
            for gain in GAINS:
                sel = select(obs_rows, scenario=name, protocol=protocol, gain=gain)
                cells = []
                for t in REPORT_TIMES_S:
                    vals = [r['max_error_at'].get(f'{t:g}') for r in sel]
                    vals = [v for v in vals if v is not None]
                    cells.append(f'{np.median(vals):.3g} [{min(vals):.2g}, {max(vals):.2g}]'
                                 if vals else '-')
                lines.append(f'| {name} | {protocol} | {gain} | ' + ' | '.join(cells)
                             + f' | {sum(converged(r) for r in sel)}/{len(sel)}'
                             + f' | {sum(r["diverged"] for r in sel)}/{len(sel)} |')
    for name in OBSERVER_SCENARIOS:
        lim = runs.obs_limits[name]
        obs_ntm = select(obs_rows, scenario=name, protocol='ntm')
        fracs = [f for r in obs_ntm for f in r['reachable_fraction']]
        below = sum(f < lim['break_even_reachable_fraction'] for f in fracs)
        p_out = load_scenario(name).observer_c.shape[0]
        ntm_ok, plain_ok, total = observer_counts(obs_rows, name)
        lines += ['', f'`{name}`: with {p_out} measured output{"s" if p_out > 1 else ""} the '
                  'slowest mode of A - g calK C decays at best at '
                  f'{lim["best_closed_loop_decay"]:.3g} 1/s (g = {lim["gain_at_best"]:.3g}) '
                  f'against an open-loop growth of {lim["open_loop_growth"]:.3g} 1/s, so under '
                  'the mapping an agent must be reachable more than '
                  f'{lim["break_even_reachable_fraction"]:.0%} of the time; the median agent is '
                  f'reachable {np.median(fracs):.0%}, and {below} of {len(fracs)} agent-runs '
                  f'are below the break-even fraction.  ntm converged in '
                  f'{ntm_ok}/{total} runs, plain in {plain_ok}/{total}.']
    lines += ['', "Continuous mode (the paper's ideal: exact reachability, no hold), seeds "
              f'{c_seeds[0]}-{c_seeds[-1]}, largest estimation error at '
              f'{runs.horizon(OBSERVER_SCENARIOS, "continuous")}, median / worst seed:', '',
              '| scenario | ' + ' | '.join(f'{p} {g}' for p in PROTOCOLS for g in GAINS)
              + ' |', '|---|' + '---|' * (len(PROTOCOLS) * len(GAINS))]
    for name in OBSERVER_SCENARIOS:
        cells = []
        for protocol in PROTOCOLS:
            for gain in GAINS:
                f = finals(runs.obs_continuous, scenario=name, protocol=protocol, gain=gain)
                cells.append(med_worst(f) if f else '-')
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    one = load_scenario('observer_manipulators_30')
    lines += ['', f'With every link up, the {one.observer_c.shape[0]}-output observer converges '
              'too (`test/unit/test_observer.py`): what stops it on the '
              f'{one.n_agents}-agent network is the reachable fraction, not the gain design.']
    return lines


def tracking_sections(runs):
    """Write the tracking-error tables of both modes."""
    return (['', '## Tracking errors, sampled mode', ''] + error_table(runs.rows, 'sampled')
            + ['', "## Tracking errors, continuous mode (the paper's ideal)", '']
            + error_table(runs.rows, 'continuous'))


def zoh_section(runs):
    """Write where the zero-order hold breaks a fixed gain, and the uncapped adaptive gain."""
    sweep = runs.sweep
    period = load_scenario(ZOH_SCENARIO, ZOH_SETS).simulation.control_period
    lines = ['', '## Zero-order hold: where it breaks', '',
             f'Manipulator, h = {_ms([period])}: critical scalar gain g_crit = '
             f'{sweep["g_crit"]:.4g}; automatic cap {sweep["min_cap"]:.3g}-'
             f'{sweep["max_cap"]:.3g} per agent (0.5 g_crit / (2 d_i + iota_i)).  Fixed gain '
             f'kappa as a multiple of the smallest cap, {ZOH_HORIZON_S:g} s, seed {ZOH_SEED}:',
             '', '| kappa / min cap | kappa | result |', '|---|---|---|']
    for s in sweep['fixed']:
        lines.append(f'| {s["multiple_of_min_cap"]:g} | {s["kappa"]:.3g} | '
                     + ('diverged' if s['diverged'] else
                        f'final max error {s["final_max_error"]:.3g}') + ' |')
    lines += ['', 'Adaptive gain without the cap (`gain_cap=none`), sampled: '
              + (f'diverged at {sweep["adaptive_uncapped_diverged_at_s"]:.2f} s.'
                 if sweep['adaptive_uncapped_diverged']
                 else f'did not diverge in {ZOH_HORIZON_S:g} s.')]
    return lines


def reachability_section(runs):
    """Write how long agents wrongly believed themselves reachable, against the bound."""
    fp = [r['max_false_reachable_s']
          for r in select(runs.sampled, scenario='paper_manipulators_30', protocol='ntm')]
    sc = runs.scenario('paper_manipulators_30')
    hops = sc.max_hops()
    hops_text = (f'default max_hops = N = {hops}' if sc.control.max_hops is None
                 else f'max_hops = {hops}')
    bound = (hops - 1) * sc.simulation.control_period
    return ['', '## Reachability announcements (Algorithm 1) in these runs', '',
            'Largest total time any agent believed itself reachable while the centralized '
            f'answer said it was not, per {runs.horizon(["paper_manipulators_30"])} run '
            f'(manipulators, ntm, sampled): median {np.median(fp):.3g} s, max {max(fp):.3g} '
            's.  The bound of the rule per break is max_hops - 1 ticks '
            f'({hops_text}: {bound:.3g} s), measured in `test/unit/test_reachability.py`.']


def faults_section(path):
    """Return scripts/check_faults.py's section of ``path`` (loss and delay) as it is."""
    previous = path.read_text() if path.exists() else ''
    if FAULTS_BEGIN in previous and FAULTS_END in previous:
        return ['', FAULTS_BEGIN + previous.split(FAULTS_BEGIN, 1)[1].split(FAULTS_END, 1)[0]
                + FAULTS_END]
    return []


def claims_markdown(runs, elapsed_s, previous_path):
    """Return the whole of claims.md, section by section."""
    return (header_section(runs, elapsed_s) + verdicts_section(verdicts(runs))
            + mapping_section(runs) + hybrid_section(runs) + observer_section(runs)
            + tracking_sections(runs) + zoh_section(runs) + reachability_section(runs)
            + faults_section(previous_path))


def claims_json(runs):
    """Return the raw numbers behind claims.md (infinite errors as null)."""
    def finite(v):
        return v if np.isfinite(v) else None

    def plain_cmp(c):
        out = {k: v for k, v in c.items() if k not in ('finals', 'median', 'worst')}
        for key in ('median', 'worst'):
            out[key] = {p: finite(v) for p, v in c[key].items()}
        out['finals'] = {p: {str(k): finite(v) for k, v in f.items()}
                         for p, f in c['finals'].items()}
        return out

    return {
        'hybrid': {'comparisons': [plain_cmp(c) for c in runs.cmps + runs.obs_cmps],
                   'rate_sensitivity': [plain_cmp(c) for c in runs.rate_cmps],
                   'dwell_sensitivity': [plain_cmp(c) for c in runs.dwell_cmps],
                   'chain_time_fraction': runs.chains},
        'runs': [{k: v for k, v in r.items() if k not in ('max_error_series',)}
                 for r in runs.rows],
        'motor_reference': runs.mref, 'zoh_sweep': runs.sweep, 'rate_limits': runs.limits,
        'observer_runs': [{k: v for k, v in r.items() if k != 'max_error_series'}
                          for r in runs.obs_rows + runs.obs_continuous],
        'observer_rate_limits': runs.obs_limits}


def main(argv=None):
    args = parse_args(argv)
    started = time.time()
    runs = run_all(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / 'claims.json').write_text(json.dumps(claims_json(runs), indent=1))
    lines = claims_markdown(runs, time.time() - started, out / 'claims.md')
    (out / 'claims.md').write_text('\n'.join(lines) + '\n')
    print(f'wrote {out / "claims.md"}', file=sys.stderr)


if __name__ == '__main__':
    main()
