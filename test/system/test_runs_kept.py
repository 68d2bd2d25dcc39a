"""A run never destroys another: the spawner twice into one --out, the first run intact."""

import json
import os
from pathlib import Path
import subprocess
import time

import pytest
from support import runs

pytestmark = pytest.mark.system


def digests(root: Path) -> dict:
    """Every file of a run directory (relative path -> bytes)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob('*'))
            if p.is_file()}


def test_a_second_spawn_into_the_same_out_is_refused_and_the_first_stays_byte_identical(
        prefix, tmp_path):
    out = tmp_path / 'run'
    argv = runs.spawn_argv(prefix, out, runs.domain(36), 2.0)
    first = subprocess.run(argv, capture_output=True, text=True, timeout=180,
                           env=dict(os.environ))
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    # The run says what it is, last, and so does its summary.
    assert first.stdout.strip().splitlines()[-1].startswith(
        '[spawn] COMPLETE: reached the horizon, every agent-record in, equal to the sampled '
        'simulation of its links (largest state difference '), first.stdout[-1000:]
    verdict = json.loads((out / 'summary.json').read_text())['verdict']
    assert verdict['status'] == 'complete' and verdict['exit_status'] == 0
    assert verdict['equal_to_simulation'] is True and verdict['largest_difference'] < 1e-9
    before = digests(out)
    assert {'trace.csv', 'summary.json', 'links.json', 'spawn.json', 'logs/monitor.log',
            'agents/agent_01.json', 'bag/metadata.yaml'} <= set(before)
    t0 = time.monotonic()
    second = subprocess.run(argv, capture_output=True, text=True, timeout=60,
                            env=dict(os.environ))
    took = time.monotonic() - t0
    assert second.returncode == 2, second.stdout + second.stderr
    assert second.stderr.strip().splitlines() == [
        f'spawn: error: --out: {out} holds a run already (trace.csv, summary.json, bag, '
        'links.json, ...); nothing was written: give another --out, or none for a new '
        'runs/<scenario>-<time>'] and second.stdout == ''
    assert took < 10.0  # nothing was built or started
    assert digests(out) == before
