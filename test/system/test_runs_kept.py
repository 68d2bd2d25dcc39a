"""A run never destroys another: the spawner twice into one --out, the first run intact."""

import json
import os
from pathlib import Path
import re
import subprocess
import time
from typing import List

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


#: Where compare's line says the largest difference is (or that there is none).
PLACE = r' \((?:(?:agent \d+|the leader) at [^)]* s|every agent-record alike)\)'


def printed_form(line: str) -> str:
    """Return a pattern of ``line`` with its figures and the place it names left open."""
    line, places = re.subn(PLACE, ' PLACE', line)
    assert places == 1, line
    parts = re.split(NUMBER, line)
    pattern = NUMBER.join(re.escape(piece) for piece in parts)
    return pattern.replace('PLACE', PLACE[1:].replace('[^)]*', NUMBER))


def readme_demo_result() -> str:
    """Return the compare line the README's "Results of the demo" quotes (in backticks)."""
    text = README.read_text()
    section = text[text.index('## Results of the demo'):]
    section = section[:section.index('\n## ', 1)]
    (line,) = [quoted for quoted in re.findall(r'`([^`]+)`', section)
               if quoted.startswith('largest ')]
    return line


def readme_block(section: str) -> List[str]:
    """Return the README's first ```bash block under ``## section``: its lines, comments cut."""
    text = README.read_text()
    start = text.index(f'\n## {section}\n')
    end = text.find('\n## ', start + 1)
    block = re.search(r'```bash\n(.*?)```', text[start:end], re.S).group(1)
    return [line.split('  #')[0].strip() for line in block.strip().splitlines()]


#: Appended to the README's demo command: the 3-agent counterexample for 2 s, not 30 agents.
SHORT_DEMO = ' --scenario counterexample_3 --horizon 2'


def readme_demo_command() -> str:
    """Return the README's demo command ("Two commands"), as written."""
    (line,) = [line for line in readme_block('Two commands') if 'run_demo.sh' in line]
    assert line == 'bash scripts/run_demo.sh', line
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
    made = []
    for k in (1, 2):
        proc = subprocess.run(['bash', '-c', readme_demo_command() + SHORT_DEMO],
                              capture_output=True, text=True, timeout=300, cwd=clone,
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


def run_files(root: Path) -> dict:
    """Every file under ``root`` but the figures ``report`` draws again (path -> bytes)."""
    return {path: data for path, data in digests(root).items() if '/report/' not in f'/{path}'}


def test_the_readme_mas_sync_commands_twice_as_written(tmp_path):
    """
    The README's ``mas-sync`` block as written, twice, in a clone with a (short) demo run.

    The first time every line succeeds.  The second, the three simulations into runs/a, runs/b
    and runs/c are refused with one line each, status 2 (an ``--out`` that holds a run is never
    written over), and so is bag-recover into the bag_recovered it made; the other lines run
    again; no file of the first time's runs changed (the figures are drawn again).
    """
    clone = tmp_path / 'clone'
    runs.clone_of_this_tree(clone)
    env = runs.fresh_shell_environment()
    demo = subprocess.run(['bash', '-c', readme_demo_command() + SHORT_DEMO],
                          capture_output=True, text=True, timeout=300, cwd=clone, env=env)
    assert demo.returncode == 0, demo.stdout[-3000:] + demo.stderr[-3000:]
    # "mas-sync below is .venv/bin/mas-sync, and source .venv/bin/activate puts it on the PATH"
    lines = [re.sub(r' \[[^]]*\]', '', line) for line in readme_block('The `mas-sync` command')]
    assert all(line.startswith('mas-sync ') for line in lines) and len(lines) >= 8, lines
    refused_again = ('mas-sync simulate ', 'mas-sync bag-recover ')
    before = None
    for k in (1, 2):
        for line in lines:
            proc = subprocess.run(['bash', '-c', f'source .venv/bin/activate && {line}'],
                                  capture_output=True, text=True, timeout=300, cwd=clone,
                                  env=env)
            if k == 2 and line.startswith(refused_again):
                assert proc.returncode == 2, (line, proc.stdout[-2000:], proc.stderr[-2000:])
                (error,) = proc.stderr.strip().splitlines()  # one line
                assert 'holds a run already' in error or 'exists already' in error, error
                continue
            assert proc.returncode == 0, (line, proc.stdout[-2000:], proc.stderr[-2000:])
        made = {name: run_files(clone / 'runs' / name) for name in ('a', 'b', 'c')}
        made['demo'] = run_files((clone / 'runs' / 'demo' / 'latest').resolve())
        if before is None:
            before = made
    assert made == before  # the second time left the first time's runs as they were
    assert {'trace.csv', 'summary.json', 'links.json'} <= set(before['a'])
    assert 'distributed/bag_recovered/metadata.yaml' in before['demo']
    assert (clone / 'runs' / 'a' / 'report' / 'network.gif').is_file()
    assert (clone / 'runs' / 'a' / 'report' / 'versus.png').is_file()
