#!/usr/bin/env python3
"""
Write the continuous mode's reference figures (test/data/continuous_reference.json).

    PYTHONPATH=. .venv/bin/python scripts/continuous_reference.py [--out FILE]

Every packaged scenario x {ntm, plain} x {fixed, adaptive} in the continuous mode, seed 1,
its own horizon: every agent's error norm at the record times of :data:`CHECK_TIMES_S`
(those within the horizon), the final adaptive gains and ``final_max_error``.
``test/unit/test_continuous_reference.py`` checks today's simulator against the file; it was
written by the simulator as it was before its continuous mode was made faster (the file says
at which commit), and is not to be rewritten after a change of the solver.
"""

import argparse
import json
from pathlib import Path
import subprocess

from mas_sync_ros.core.metrics import summarize
from mas_sync_ros.core.scenario import load_scenario, packaged_scenarios
from mas_sync_ros.core.simulate import simulate
import numpy as np

#: Record times [s] whose error norms are kept.
CHECK_TIMES_S = (1.0, 5.0, 10.0, 20.0, 30.0)
PROTOCOLS = ('ntm', 'plain')
GAINS = ('fixed', 'adaptive')
DEFAULT_OUT = Path(__file__).resolve().parent.parent / 'test' / 'data' / \
    'continuous_reference.json'


def reference_run(name: str, protocol: str, gain: str) -> dict:
    """Run one case and return its figures (see the module docstring)."""
    sc = load_scenario(name, ['mode=continuous', f'protocol={protocol}', f'gain={gain}'])
    res = simulate(sc, seed=1)
    norms = res.error_norm
    times = {}
    for when in CHECK_TIMES_S:
        idx = np.flatnonzero(np.abs(res.t - when) < 1e-9)
        if len(idx):
            times[f'{when:g}'] = norms[idx[0]].tolist()
    summary = summarize(res)
    return {'scenario': name, 'protocol': protocol, 'gain': gain,
            'final_max_error': summary['final_max_error'],
            'final_gamma': np.asarray(res.final_gamma, dtype=float).tolist(),
            'error_norm_at': times, 'wall_time_s': res.wall_time_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT)
    args = parser.parse_args()
    commit = subprocess.run(['git', 'rev-parse', 'HEAD'], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parent).stdout.strip()
    cases = []
    for name in packaged_scenarios():
        for protocol in PROTOCOLS:
            for gain in GAINS:
                case = reference_run(name, protocol, gain)
                print(f'{name:26s} {protocol:6s} {gain:9s} '
                      f"{case['final_max_error']:.6g} {case['wall_time_s']:.2f} s", flush=True)
                cases.append(case)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        'command': 'PYTHONPATH=. .venv/bin/python scripts/continuous_reference.py',
        'commit': commit, 'seed': 1, 'cases': cases}, indent=1) + '\n')
    print(f'wrote {args.out}')


if __name__ == '__main__':
    main()
