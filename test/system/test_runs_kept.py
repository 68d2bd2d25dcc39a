"""A run never destroys another: the spawner twice into one --out, the first run intact."""

import json
import os
from pathlib import Path
import re
import subprocess
import time

from mas_sync_ros.core.difference import describe
from mas_sync_ros.core.scenario import load_scenario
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
        'simulation of its links (largest relative error difference |e_a - e_b| / '
        'max(1, |x0|) '), first.stdout[-1000:]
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


README = Path(__file__).resolve().parents[2] / 'README.md'
#: A figure as the tools print it (``601``, ``26.95``, ``1.01e-14``, ``1e-06``).
NUMBER = r'\d+(?:\.\d+)?(?:e[-+]\d+)?'


def printed_form(line: str) -> str:
    """Return a pattern of ``line`` with its figures (and the agent it names) left open."""
    line = re.sub(r'\((?:agent \d+|the leader) at ', '(WHERE at ', line)
    parts = re.split(NUMBER, line)
    return '(?:agent \\d+|the leader)'.join(
        NUMBER.join(re.escape(piece) for piece in parts).split('WHERE'))


def readme_demo_result() -> str:
    """Return the compare line the README's "Results of the demo" quotes (in backticks)."""
    text = README.read_text()
    section = text[text.index('## Results of the demo'):]
    section = section[:section.index('\n## ', 1)]
    (line,) = [quoted for quoted in re.findall(r'`([^`]+)`', section)
               if quoted.startswith('largest ')]
    return line


def check_readme_demo_result(stdout: str, out: Path) -> None:
    """
    Check that the README quotes a line run_demo.sh prints, in the form it prints it.

    The short run's compare line is of the form the README quotes; its figure is the one the
    spawner's reference check put into ``verdict.largest_difference`` (the one measure), and
    the README's record count is the demo's (run_demo.sh's horizon over the record period).
    """
    (printed,) = [line for line in stdout.splitlines()
                  if line.startswith('largest ') and line.endswith(': EQUAL')]
    quoted = readme_demo_result()
    assert re.fullmatch(printed_form(printed), quoted), (printed, quoted)
    verdict = json.loads((out / 'distributed' / 'summary.json').read_text())['verdict']
    assert printed.startswith(describe(verdict['largest_difference']) + ' ('), printed
    figure = float(re.search(r'\) (' + NUMBER + r') \(', quoted).group(1))
    tolerance = float(re.search(r'tolerance (' + NUMBER + '):', quoted).group(1))
    assert figure <= tolerance  # an EQUAL line says a figure within its tolerance
    demo = (Path(__file__).resolve().parents[2] / 'scripts' / 'run_demo.sh').read_text()
    horizon = float(re.search(r'^horizon=(\S+)$', demo, re.M).group(1))
    sc = load_scenario('paper_manipulators_30', [f'horizon={horizon:g}'])
    records = round(horizon / sc.simulation.record_period) + 1
    assert f'over {records} records:' in README.read_text()


def test_the_demo_twice_as_written_gives_two_complete_runs(tmp_path):
    """
    ``run_demo.sh`` twice (a short scenario): two new directories, latest the second.

    And the README's demo result is what such a run prints (:func:`check_readme_demo_result`).
    """
    clone = tmp_path / 'clone'
    runs.clone_of_this_tree(clone)
    argv = ['bash', str(clone / 'scripts' / 'run_demo.sh'), '--scenario', 'counterexample_3',
            '--horizon', '2']
    made = []
    for k in (1, 2):
        proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=clone,
                              env=runs.fresh_shell_environment())
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        demo = sorted(p for p in (clone / 'runs' / 'demo').iterdir() if not p.is_symlink())
        assert len(demo) == k, demo
        made.append((demo[-1], digests(demo[-1])))
        check_readme_demo_result(proc.stdout, demo[-1])
        assert (clone / 'runs' / 'demo' / 'latest').resolve() == demo[-1].resolve()
        # It says where mas-sync is (the venv's: .venv resolved).
        assert any(line.startswith('mas-sync: /') and '/bin/mas-sync (source ' in line
                   for line in proc.stdout.splitlines()), proc.stdout[-1000:]
        time.sleep(1.0)  # another second: another name (within one it would be -2)
    for path, before in made:
        assert digests(path) == before  # the second demo left the first as it was
        for part in ('distributed', 'simulated'):
            summary = json.loads((path / part / 'summary.json').read_text())
            assert summary['horizon_s'] == 2.0
        assert json.loads((path / 'distributed' / 'summary.json').read_text())[
            'verdict']['status'] == 'complete'
        assert (path / 'difference.png').is_file()
