#!/usr/bin/env python3
"""
Check the paper's claims against real runs of the centralized simulator.

Runs the three packaged scenarios x {ntm, plain} x {fixed, adaptive} over several seeds in
the sampled mode (and one seed in the continuous mode), and the two observer scenarios the
same way in the sampled mode, measures what the claims are about and writes
``docs/claims.md`` (plus the raw numbers in ``docs/claims.json``).

    .venv/bin/python scripts/check_claims.py [--seeds 5] [--out docs]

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
from mas_sync_ros.core.integrate import rk4_hold
from mas_sync_ros.core.metrics import REPORT_TIMES_S, summarize
from mas_sync_ros.core.plants import motor
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np

SCENARIOS = ('paper_manipulators_30', 'paper_motors_4', 'counterexample_3')
#: The distributed observers (Sec. 5.2), run the same way.
OBSERVER_SCENARIOS = ('observer_manipulators_30', 'observer_counterexample_3')
PROTOCOLS = ('ntm', 'plain')
GAINS = ('fixed', 'adaptive')
#: "Converged": the largest error at the horizon is below this fraction of the initial one.
CONVERGED_FRACTION = 0.05
#: Motor reference "bounded" until the rotor angle first leaves [-2 pi, 2 pi].
SLIP_ANGLE_RAD = 2 * np.pi


def run_grid(seeds, mode, names=SCENARIOS):
    """Run ``names`` x {ntm, plain} x {fixed, adaptive} x ``seeds`` in ``mode``."""
    rows = []
    for name in names:
        for protocol in PROTOCOLS:
            for gain in GAINS:
                for seed in seeds:
                    sc = load_scenario(name, [f'mode={mode}', f'protocol={protocol}',
                                              f'gain={gain}'])
                    res = simulate(sc, seed=seed)
                    s = summarize(res)
                    err = res.error_norm.max(axis=1)
                    s['max_error_series'] = {'t': res.t[::20].tolist(),
                                             'max_error': err[::20].tolist()}
                    s['max_false_reachable_s'] = float(max(s['false_reachable_time_s']))
                    s['final_errors'] = res.error_norm[-1].tolist()
                    rows.append(s)
                    print(f'{mode:10s} {name:26s} {protocol:5s} {gain:8s} seed {seed}: '
                          f'final {s["final_max_error"]}  ({s["wall_time_s"]:.2f} s)',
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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--out', default='docs')
    args = parser.parse_args()
    started = time.time()
    seeds = list(range(1, args.seeds + 1))
    sampled = run_grid(seeds, 'sampled')
    continuous = run_grid([1], 'continuous')
    rows = sampled + continuous
    mref = motor_reference()
    sweep = zoh_sweep()
    limits = rate_limits('paper_manipulators_30')
    below, above = per_agent(rows, limits)
    obs_rows = run_grid(seeds, 'sampled', OBSERVER_SCENARIOS)
    obs_continuous = run_grid([1], 'continuous', OBSERVER_SCENARIOS)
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
    (out / 'claims.json').write_text(json.dumps({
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
        f'seeds {seeds[0]}-{seeds[-1]}; continuous mode: seed 1.  Cells: median '
        '[min, max] over seeds of the largest tracking error |x_i - x0| over agents.',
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
    lines += ['', "Continuous mode (the paper's ideal: exact reachability, no hold), seed 1, "
              'largest estimation error at 30 s:', '',
              '| scenario | ntm fixed | ntm adaptive | plain fixed | plain adaptive |',
              '|---|---|---|---|---|']
    for name in OBSERVER_SCENARIOS:
        cells = []
        for protocol in PROTOCOLS:
            for gain in GAINS:
                sel = select(obs_continuous, scenario=name, protocol=protocol, gain=gain)
                cells.append(fmt(sel[0]['final_max_error']) if sel else '-')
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
