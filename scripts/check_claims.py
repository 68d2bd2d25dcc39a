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
from dataclasses import asdict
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
#: Sensitivity: failure/repair-rate ratios lambda/mu, at each scenario's repair rate mu.
RATE_RATIOS = (0.5, 1.0, 2.0)
RATE_SCENARIOS = ('paper_manipulators_30', 'clustered_manipulators')
#: Sensitivity: dwell times of the cyclic scenarios, [s].
DWELLS_S = (1.0, 4.0)
DWELL_SCENARIOS = ('counterexample_3', 'paper_motors_4')
GAINS = ('fixed', 'adaptive')
#: "Converged": the largest error at the horizon is below this fraction of the initial one.
CONVERGED_FRACTION = 0.05
#: Motor reference "bounded" until the rotor angle first leaves [-2 pi, 2 pi].
SLIP_ANGLE_RAD = 2 * np.pi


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
        h, t, slip = 0.001, 0.0, None
        norms = {}
        while t < 30.0 - 1e-9:
            x = rk4_hold(plant.rhs, x, h, 1)
            t += h
            if slip is None and abs(x[0, 0]) > SLIP_ANGLE_RAD:
                slip = t
            for mark in (5.0, 10.0, 11.0, 12.0, 20.0, 30.0):
                if abs(t - mark) < h / 2:
                    norms[f'{mark:g}'] = float(np.linalg.norm(x[0]))
            if not np.all(np.isfinite(x)) or np.abs(x).max() > 1e200:
                break
        out[damping] = {'slip_time_s': slip, 'leader_norm_at': norms}
    return out


def zoh_sweep():
    """Where a sampled fixed-gain run breaks, in multiples of the automatic cap."""
    sc = load_scenario('paper_manipulators_30', ['gain=fixed', 'horizon=10'])
    d = design_gains(sc.plant, k_star=sc.control.k_star)
    res0 = simulate(sc, seed=1)
    cap = zoh_gain_cap(sc.topology, res0.zoh_critical_gain)
    out = []
    for mult in (0.5, 1.0, 1.5, 2.0, 3.0, 4.0):
        kappa = float(mult * cap.min())
        s = summarize(simulate(load_scenario(
            'paper_manipulators_30', ['gain=fixed', 'horizon=10', f'kappa={kappa}']), seed=1))
        out.append({'multiple_of_min_cap': mult, 'kappa': kappa, 'diverged': s['diverged'],
                    'final_max_error': s['final_max_error']})
    unc = summarize(simulate(load_scenario('paper_manipulators_30',
                                           ['gain_cap=none', 'horizon=10']), seed=1))
    del d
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


def hybrid_section(cmps, obs_cmps, rate_cmps, dwell_cmps, chains, seeds, limits):
    """Write the hybrid protocol's section of claims.md: verdicts, tables, what carries over."""
    every = cmps + obs_cmps
    no_conv = [c for c in every if not c['converges_where_ntm_does']]
    plain_rows = [c for c in every if c['plain_beats_ntm']]
    not_plain = [c for c in plain_rows if not c['as_good_as_plain']]
    both = [c for c in every if c['beats_both']]
    wins = {p: sum(p in c['winner'].split('=') for c in every) for p in PROTOCOLS}
    sens = rate_cmps + dwell_cmps
    sens_wins = {p: sum(p in c['winner'].split('=') for c in sens) for p in PROTOCOLS}
    overall = 'beats both' if len(both) == len(every) else 'does not beat both'
    lines = ['', '## Beyond the paper: the hybrid protocol (issue 10)', '',
             'beta_ij = alpha_ij where agent i is unreachable, alpha_ij l_j where it is '
             'reachable: a reachable agent drops its unreachable in-neighbours as under the '
             'mapping, and the unreachable agents keep plain consensus among themselves (a '
             'live in-neighbour of an unreachable agent is itself unreachable).  Each agent '
             "decides from its own announcement and its neighbours', so the distributed rule "
             'needs no new message; a lockstep distributed run equals the sampled simulation '
             'to 1e-9 (`test/test_system.py`).  Every run below uses the same links and '
             'initial states for the three protocols (same seed).', '',
             '### Verdict', '',
             f'Over {len(every)} settings (4 tracking and 2 observer scenarios x sampled and '
             f'continuous x fixed and adaptive gain, {len(seeds)} seeds each), the hybrid '
             f'protocol **{overall}** other protocols:', '',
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
    lines += ['', '### Sensitivity: failure and repair rates', '',
              'Sampled mode, seeds as above, the failure rate lambda set to 0.5, 1 and 2 times '
              'the repair rate mu of the scenario (mu = 1.5 1/s; the packaged value is lambda '
              '= 1, i.e. 0.67).', ''] + sensitivity_table(rate_cmps, 'lambda / mu')
    lines += ['', '### Sensitivity: dwell time of the cyclic scenarios', '',
              'Sampled mode, each topology held 1 s (packaged) or 4 s.  In counterexample_3 no '
              'unreachable agent ever has a live in-arc, so hybrid is the mapping exactly '
              '(`test/test_report.py` compares them: difference 0).', ''] \
        + sensitivity_table(dwell_cmps, 'dwell')
    pct = {k: f'{100 * v:.0f} %' for k, v in chains.items()}
    lines += ['', "### What of the paper's argument carries over", '',
              "No theorem is claimed for the hybrid protocol here.  What the paper's proofs "
              'give, read for it:', '',
              '- **The split (Lemma 3).**  With exact reachability no live arc runs from a '
              'reachable agent to an unreachable one (it would make it reachable), and hybrid '
              'removes the arcs from unreachable agents into reachable ones, so H = L + S is '
              "block diagonal: the reachable block is the mapping's H_star exactly, the other "
              'block a pin-free Laplacian L_diamond of the unreachable agents '
              '(`test/test_graph.py`, 200 random graphs).  With announced reachability '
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
              'vector) and never for a directed chain (`test/test_graph.py`).  Measured over '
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
    return lines


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--horizon', type=float, default=None,
                        help="override every grid run's horizon [s] (a quick smoke test only)")
    parser.add_argument('--continuous-seeds', type=int, default=None,
                        help='seeds of the continuous mode (default: --seeds)')
    parser.add_argument('--out', default='docs')
    args = parser.parse_args()
    started = time.time()
    seeds = list(range(1, args.seeds + 1))
    c_seeds = list(range(1, (args.seeds if args.continuous_seeds is None
                             else args.continuous_seeds) + 1))
    quick = [] if args.horizon is None else [f'horizon={args.horizon}']

    def grid(seeds_, mode, names=SCENARIOS, sets=(), setting='default'):
        return run_grid(seeds_, mode, names, [*sets, *quick], setting)

    sampled = grid(seeds, 'sampled')
    continuous = grid(c_seeds, 'continuous')
    rows = sampled + continuous
    mref = motor_reference()
    sweep = zoh_sweep()
    limits = rate_limits('paper_manipulators_30')
    below, above = per_agent(rows, limits)
    obs_rows = grid(seeds, 'sampled', OBSERVER_SCENARIOS)
    obs_continuous = grid(c_seeds, 'continuous', OBSERVER_SCENARIOS)
    rate_rows, rate_cmps = [], []
    for name in RATE_SCENARIOS:
        mu = load_scenario(name).links.repair_rate
        for ratio in RATE_RATIOS:
            setting = f'{ratio:g}'
            rate_rows += grid(seeds, 'sampled', [name], [
                f'links.failure_rate={ratio * mu}', f'links.repair_rate={mu}'], setting)
            rate_cmps += [three_way(rate_rows, name, 'sampled', g, setting) for g in GAINS]
    dwell_rows, dwell_cmps = [], []
    for name in DWELL_SCENARIOS:
        for dwell in DWELLS_S:
            setting = f'{dwell:g} s'
            dwell_rows += grid(seeds, 'sampled', [name], [f'links.dwell={dwell}'], setting)
            dwell_cmps += [three_way(dwell_rows, name, 'sampled', g, setting) for g in GAINS]
    cmps = [three_way(sampled + continuous, name, mode, g)
            for mode in ('sampled', 'continuous') for name in SCENARIOS for g in GAINS]
    obs_cmps = [three_way(obs_rows + obs_continuous, name, mode, g)
                for mode in ('sampled', 'continuous') for name in OBSERVER_SCENARIOS
                for g in GAINS]
    chains = {name: chain_time_fraction(name, seeds, load_scenario(name).simulation.horizon)
              for name in ('paper_manipulators_30', 'clustered_manipulators', 'paper_motors_4',
                           'counterexample_3')}
    obs_limits = {name: rate_limits(name) for name in OBSERVER_SCENARIOS}
    sc = load_scenario('paper_manipulators_30')
    design = design_gains(sc.plant, k_star=sc.control.k_star)
    tq = theorem_quantities(sc.plant, sc.topology, design, sc.control.kappa,
                            sc.links.failure_rate, sc.links.repair_rate)

    def conv_count(name, protocol, gain, mode='sampled'):
        sel = select(rows, scenario=name, protocol=protocol, gain=gain, mode=mode)
        return sum(converged(r) for r in sel), len(sel)

    def final_median(name, protocol, gain, mode='sampled'):
        vals = [r['final_max_error'] for r in select(rows, scenario=name, protocol=protocol,
                                                     gain=gain, mode=mode)]
        vals = [np.inf if v is None else v for v in vals]
        return float(np.median(vals))

    verdicts = []

    def claim(text, ok, evidence, rule):
        verdicts.append((text, 'holds' if ok is True else ('does not hold' if ok is False
                                                           else ok), evidence, rule))

    # 1. With the mapping, the 30 manipulators synchronize under exponential faults.
    c = [conv_count('paper_manipulators_30', 'ntm', g) for g in GAINS]
    claim('Sec. 6.1 / Fig. 6: with the mapping, all 30 manipulators track the leader under '
          'exponential link faults (fixed and adaptive gain)',
          all(a == b for a, b in c),
          f'converged in {c[0][0]}/{c[0][1]} seeds (fixed), {c[1][0]}/{c[1][1]} (adaptive); '
          f'median final max error {final_median("paper_manipulators_30", "ntm", "fixed"):.3g}'
          f' / {final_median("paper_manipulators_30", "ntm", "adaptive"):.3g}',
          f'converged = max error at 30 s < {CONVERGED_FRACTION:g} x initial, every seed')
    # 2. Without the mapping it fails (the paper's motivation, Sec. 1 / 3.1).
    p = [conv_count('paper_manipulators_30', 'plain', g) for g in GAINS]
    better = all(final_median('paper_manipulators_30', 'plain', g)
                 > final_median('paper_manipulators_30', 'ntm', g) for g in GAINS)
    claim('Sec. 1: without the mapping, synchronization fails for the manipulators',
          (not any(a for a, _ in p)) and better,
          f'plain converged in {p[0][0]}/{p[0][1]} (fixed), {p[1][0]}/{p[1][1]} (adaptive); '
          'median final max error plain vs ntm: '
          + ', '.join(f'{g} {final_median("paper_manipulators_30", "plain", g):.3g} vs '
                      f'{final_median("paper_manipulators_30", "ntm", g):.3g}' for g in GAINS),
          'holds if plain converges in no seed and ends worse than ntm')
    # 3. Motor reference bounded ~11 s, then unbounded.
    eq, pr = mref['equation']['slip_time_s'], mref['printed']['slip_time_s']
    claim('Sec. 6.2: the motor reference is bounded for about 11 s, then unbounded',
          eq is not None and 9.0 <= eq <= 13.0,
          f'with A[1,1] = -D/M (the equation) the leader rotor first slips past 2 pi at '
          f'{fmt(eq)} s and its angle then grows without bound; with the printed +D/M it '
          f'slips at {fmt(pr)} s (mode e^(4t)), so the default is -D/M',
          'holds if the slip time is within 9-13 s for the default plant')
    # 4. Motors: mapping converges, plain diverges after 11 s.
    mc = [conv_count('paper_motors_4', 'ntm', g) for g in GAINS]
    mp = [final_median('paper_motors_4', 'plain', g) for g in GAINS]
    mn = [final_median('paper_motors_4', 'ntm', g) for g in GAINS]
    claim('Sec. 6.2 / Fig. 10: for the motors the mapping converges while the plain protocol '
          'diverges after 11 s', all(a == b for a, b in mc) and all(x > y for x, y in zip(mp, mn)),
          f'ntm converged in {mc[0][0]}/{mc[0][1]} (fixed), {mc[1][0]}/{mc[1][1]} (adaptive); '
          f'median final max error ntm {mn[0]:.3g}/{mn[1]:.3g}, plain {mp[0]:.3g}/{mp[1]:.3g} '
          '(fixed/adaptive)', 'holds if ntm converges in every seed and ends below plain')
    # 5. Counterexample.
    cc = [conv_count('counterexample_3', 'ntm', g) for g in GAINS]
    cp = [conv_count('counterexample_3', 'plain', g) for g in GAINS]
    claim('Sec. 3.1: in the three-topology cycle the plain protocol never synchronizes, the '
          'mapping does', all(a == b for a, b in cc) and not any(a for a, _ in cp),
          f'ntm converged {cc[0][0]}/{cc[0][1]}, {cc[1][0]}/{cc[1][1]}; plain converged '
          f'{cp[0][0]}/{cp[0][1]}, {cp[1][0]}/{cp[1][1]} (fixed, adaptive); median final error '
          f'ntm {final_median("counterexample_3", "ntm", "fixed"):.3g}, plain '
          f'{final_median("counterexample_3", "plain", "fixed"):.3g} (fixed)',
          'holds if ntm converges in every seed and plain in none')
    # 6. Adaptive gains converge to constants (Theorem 3's remark).
    growth = []
    for r in select(rows, scenario='paper_manipulators_30', protocol='ntm', gain='adaptive',
                    mode='continuous'):
        growth.append(max(r['final_gains']))
    claim('Theorem 3: the adaptive gains stay bounded (converge to constants)',
          'see evidence',
          f'continuous mode, uncapped: largest final gamma {fmt(max(growth))}; sampled mode '
          'caps the gain (see the ZOH section)', 'reported, no verdict rule')
    # 7. Corollary 2: the distributed observer with the mapping.
    oc = {name: (sum(converged(r) for r in select(obs_rows, scenario=name, protocol='ntm')),
                 sum(converged(r) for r in select(obs_rows, scenario=name, protocol='plain')),
                 len(select(obs_rows, scenario=name, protocol='ntm')))
          for name in OBSERVER_SCENARIOS}
    for name in OBSERVER_SCENARIOS:
        ntm_ok, plain_ok, total = oc[name]
        med = {pr: float(np.median([r['final_max_error'] for r in select(
            obs_rows, scenario=name, protocol=pr) if r['final_max_error'] is not None]))
            for pr in PROTOCOLS}
        claim(f'Corollary 2 ({name}): with the mapping, the distributed observer estimates '
              'the unbounded external system although no topology has a spanning tree',
              ntm_ok == total,
              f'ntm converged in {ntm_ok}/{total} runs (fixed and adaptive x seeds), median '
              f'final max error {med["ntm"]:.3g}; for comparison plain converged in '
              f'{plain_ok}/{total}, median {med["plain"]:.3g}; see the observer section',
              'holds if ntm converges in every run (the corollary says nothing of plain)')
    # 8. The sufficient condition.
    claim('Theorem 2: the sufficient condition wp_star > (1 - m_c)/m_c wp_diamond can be met',
          tq.condition_paper or tq.condition_depth,
          f'kappa = {sc.control.kappa:g}: guaranteed rate wp_star = {tq.convergence_rate:.3g} 1/s,'
          f' wp_diamond = {tq.divergence_rate:.3g} 1/s, m_c = {tq.m_c_paper:.3g} '
          f'(depth-based {tq.m_c_depth:.3g})', 'evaluated by mas-sync design on the healthy graph')

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def finite(v):
        return v if np.isfinite(v) else None

    def plain_cmp(c):
        out = {k: v for k, v in c.items() if k not in ('finals', 'median', 'worst')}
        for key in ('median', 'worst'):
            out[key] = {p: finite(v) for p, v in c[key].items()}
        out['finals'] = {p: {str(k): finite(v) for k, v in f.items()}
                         for p, f in c['finals'].items()}
        return out

    (out / 'claims.json').write_text(json.dumps({
        'hybrid': {'comparisons': [plain_cmp(c) for c in cmps + obs_cmps],
                   'rate_sensitivity': [plain_cmp(c) for c in rate_cmps],
                   'dwell_sensitivity': [plain_cmp(c) for c in dwell_cmps],
                   'chain_time_fraction': chains},
        'runs': [{k: v for k, v in r.items() if k not in ('max_error_series',)} for r in rows],
        'motor_reference': mref, 'zoh_sweep': sweep, 'rate_limits': limits,
        'observer_runs': [{k: v for k, v in r.items() if k != 'max_error_series'}
                          for r in obs_rows + obs_continuous],
        'observer_rate_limits': obs_limits},
        indent=1))
    fp = [r['max_false_reachable_s']
          for r in select(sampled, scenario='paper_manipulators_30', protocol='ntm')]
    lines = [
        "# The paper's claims, checked",
        '',
        f'Generated by `scripts/check_claims.py --seeds {args.seeds}` in '
        f'{time.time() - started:.0f} s (numbers: `docs/claims.json`).  Sampled mode: 10 ms '
        'control period, zero-order hold, the sampled contract of `core/simulate.py`, '
        f'seeds {seeds[0]}-{seeds[-1]}; continuous mode: seeds {c_seeds[0]}-{c_seeds[-1]}.  '
        'Cells: median [min, max] over seeds of the largest tracking error |x_i - x0| over '
        'agents.  Protocols: `ntm` (the mapping, beta_ij = alpha_ij l_i l_j), `plain` '
        '(beta = alpha) and `hybrid` (issue 10, not in the paper: beta_ij = alpha_ij where i '
        "is unreachable, alpha_ij l_j where it is reachable).  The paper's claims are about "
        'the first two; the hybrid protocol has its own section.',
        '',
        '## Verdicts',
        '',
        '| claim | verdict | evidence | rule |',
        '|---|---|---|---|',
    ]
    for text, verdict, evidence, rule in verdicts:
        lines.append(f'| {text} | **{verdict}** | {evidence} | {rule} |')
    lines += ['', '## Why the mapping does not win for the manipulators', '',
              f'Open-loop, the error of an isolated agent grows at most at max Re eig(A) = '
              f'{limits["open_loop_growth"]:.3g} 1/s.  Reachable, it decays at most at '
              f'{limits["best_closed_loop_decay"]:.3g} 1/s: the slowest mode of A - g B calK '
              f'stops improving as g grows (best at g = {limits["gain_at_best"]:.3g}; it '
              'tends to the zeros of the loop), so Remark 2\'s "larger gains give a larger '
              'rate" fails for this plant with calK = K K^T B^T P.  Under the mapping an agent '
              'reachable a fraction m of the time converges only if m x decay > (1 - m) x '
              f'growth, i.e. m > {limits["break_even_reachable_fraction"]:.3f}.  Over the 5 '
              'seeds (ntm, sampled), agents below that fraction end with median error '
              f'{np.median(below) if below else float("nan"):.3g} ({len(below)} agent-runs), '
              f'those above with {np.median(above):.3g} ({len(above)} agent-runs).  Without '
              'the mapping the unreachable agents still couple to each other and, through the '
              'links that come and go, to the reachable ones; with a reference this weakly '
              'unstable that coupling helps more than the contamination hurts.']
    lines += hybrid_section(cmps, obs_cmps, rate_cmps, dwell_cmps, chains, seeds, limits)
    lines += ['', '## The distributed observer (Sec. 5.2, Corollary 2)', '',
              'Estimation error |x_hat_i - x0| (largest over agents), sampled mode, seeds '
              f'{seeds[0]}-{seeds[-1]}, median [min, max].  `observer_manipulators_30`: the '
              'manipulator as the external system, only the pins 1, 2, 16, 23 measure y0 = q1 '
              '(link angle), the network and faults of paper_manipulators_30.  '
              "`observer_counterexample_3`: Sec. 3.1's three-topology cycle, the agent the "
              'leader reaches measures y0 = (q1, q2).  The distributed nodes run the same '
              'observer and equal this simulation to 1e-6 in lockstep (`test/test_system.py`, '
              '`test/test_agent.py`).', '',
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
        lim = obs_limits[name]
        obs_ntm = select(obs_rows, scenario=name, protocol='ntm')
        fracs = [f for r in obs_ntm for f in r['reachable_fraction']]
        below = sum(f < lim['break_even_reachable_fraction'] for f in fracs)
        p_out = load_scenario(name).observer_c.shape[0]
        lines += ['', f'`{name}`: with {p_out} measured output{"s" if p_out > 1 else ""} the '
                  'slowest mode of A - g calK C decays at best at '
                  f'{lim["best_closed_loop_decay"]:.3g} 1/s (g = {lim["gain_at_best"]:.3g}) '
                  f'against an open-loop growth of {lim["open_loop_growth"]:.3g} 1/s, so under '
                  'the mapping an agent must be reachable more than '
                  f'{lim["break_even_reachable_fraction"]:.0%} of the time; the median agent is '
                  f'reachable {np.median(fracs):.0%}, and {below} of {len(fracs)} agent-runs '
                  f'are below the break-even fraction.  ntm converged in '
                  f'{oc[name][0]}/{oc[name][2]} runs, plain in {oc[name][1]}/{oc[name][2]}.']
    lines += ['', "Continuous mode (the paper's ideal: exact reachability, no hold), seeds "
              f'{c_seeds[0]}-{c_seeds[-1]}, largest estimation error at 30 s, median / worst '
              'seed:', '',
              '| scenario | ' + ' | '.join(f'{p} {g}' for p in PROTOCOLS for g in GAINS)
              + ' |', '|---|' + '---|' * (len(PROTOCOLS) * len(GAINS))]
    for name in OBSERVER_SCENARIOS:
        cells = []
        for protocol in PROTOCOLS:
            for gain in GAINS:
                f = finals(obs_continuous, scenario=name, protocol=protocol, gain=gain)
                cells.append(med_worst(f) if f else '-')
        lines.append(f'| {name} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'With every link up, the 1-output observer converges too '
              '(`test/test_observer.py`): what stops it on the 30-agent network is the '
              'reachable fraction, not the gain design.']
    lines += ['', '## Tracking errors, sampled mode', ''] + error_table(rows, 'sampled')
    lines += ['', "## Tracking errors, continuous mode (the paper's ideal)", ''] \
        + error_table(rows, 'continuous')
    lines += ['', '## Zero-order hold: where it breaks', '',
              f'Manipulator, h = 10 ms: critical scalar gain g_crit = {sweep["g_crit"]:.4g}; '
              f'automatic cap {sweep["min_cap"]:.3g}-{sweep["max_cap"]:.3g} per agent '
              '(0.5 g_crit / (2 d_i + iota_i)).  Fixed gain kappa as a multiple of the smallest '
              'cap, 10 s, seed 1:', '',
              '| kappa / min cap | kappa | result |', '|---|---|---|']
    for s in sweep['fixed']:
        lines.append(f'| {s["multiple_of_min_cap"]:g} | {s["kappa"]:.3g} | '
                     + ('diverged' if s['diverged'] else
                        f'final max error {s["final_max_error"]:.3g}') + ' |')
    lines += ['', 'Adaptive gain without the cap (`gain_cap=none`), sampled: '
              + (f'diverged at {sweep["adaptive_uncapped_diverged_at_s"]:.2f} s.'
                 if sweep['adaptive_uncapped_diverged'] else 'did not diverge in 10 s.'),
              '',
              '## Reachability announcements (Algorithm 1) in these runs', '',
              'Largest total time any agent believed itself reachable while the centralized '
              'answer said it was not, per 30 s run (manipulators, ntm, sampled): '
              f'median {np.median(fp):.3g} s, max {max(fp):.3g} s.  The bound of the rule per '
              'break is max_hops - 1 ticks (default max_hops = N = 30: 0.29 s), measured in '
              '`test/test_reachability.py`.']
    # scripts/check_faults.py's section (message loss and delay) is its own: keep it.
    previous = (out / 'claims.md').read_text() if (out / 'claims.md').exists() else ''
    begin, end = '<!-- faults:begin -->', '<!-- faults:end -->'
    if begin in previous and end in previous:
        lines += ['', begin + previous.split(begin, 1)[1].split(end, 1)[0] + end]
    (out / 'claims.md').write_text('\n'.join(lines) + '\n')
    print(f'wrote {out / "claims.md"}', file=sys.stderr)


if __name__ == '__main__':
    main()
