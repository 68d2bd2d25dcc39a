"""Figures and comparison of run directories."""

import json
import subprocess
import sys

from mas_sync_ros.core.metrics import write_run
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.tool.report import axis_words, compare, grid_shape, report, versus
import numpy as np
import pytest

pytestmark = pytest.mark.unit

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp('runs')
    out = {}
    for protocol in ('ntm', 'plain', 'hybrid'):
        sc = load_scenario('counterexample_3', ['horizon=4', f'protocol={protocol}'])
        write_run(simulate(sc, seed=1), base / protocol)
        out[protocol] = base / protocol
    return out


def test_report_writes_every_figure(runs, tmp_path):
    paths = report(runs['ntm'], tmp_path, agent=2, against=runs['plain'])
    names = sorted(p.name for p in paths)
    assert names == ['agent_2.png', 'errors_grid.png', 'gains.png', 'leader.png',
                     'states_agent_2.png', 'unreachable.png', 'versus.png']
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000


def test_observer_run_is_labelled_as_estimation(runs, tmp_path):
    sc = load_scenario('observer_counterexample_3', ['horizon=2'])
    summary = write_run(simulate(sc, seed=1), tmp_path / 'obs')
    assert summary['observer'] and summary['error_quantity'].startswith('estimation error')
    assert axis_words(tmp_path / 'obs')['error'] == 'estimation error'
    assert axis_words(runs['ntm'])['error'] == 'tracking error'
    names = sorted(p.name for p in report(tmp_path / 'obs', agent=3))
    assert 'states_agent_3.png' in names and 'errors_grid.png' in names


def test_grid_shape():
    assert grid_shape(30) == (5, 6)
    rows, cols = grid_shape(7)
    assert rows * cols >= 7 and abs(rows - cols) <= 1


def test_compare_identical_equal_perturbed_different(runs, tmp_path):
    same = compare(runs['ntm'], runs['ntm'])
    assert same['equal'] and same['overall'] == 0.0
    # Perturb one agent's error by 1e-5 at one record: found, attributed, not equal.
    perturbed = tmp_path / 'perturbed'
    perturbed.mkdir()
    lines = (runs['ntm'] / 'trace.csv').read_text().splitlines()
    header = lines[0].split(',')
    col = header.index('e1')
    row = 1 + 4 * 10 + 2  # record 10, agent 2 (each record: leader + 3 agents)
    cells = lines[row].split(',')
    assert cells[1] == '2'
    leader = lines[row - 2].split(',')
    assert leader[1] == '0'
    x0 = [float(leader[header.index(f'x{k + 1}')]) for k in range(2)]
    cells[col] = repr(float(cells[col]) + 1e-5)
    lines[row] = ','.join(cells)
    (perturbed / 'trace.csv').write_text('\n'.join(lines) + '\n')
    diff = compare(runs['ntm'], perturbed, tolerance=1e-6, plot=tmp_path / 'diff.png')
    assert not diff['equal']
    # The relative error difference: over max(1, |x0|) at that record.
    assert diff['overall'] == pytest.approx(1e-5 / max(1.0, np.hypot(*x0)), rel=1e-6)
    assert int(np.argmax(diff['max_difference'])) == 1 and diff['agent'] == 2
    assert (tmp_path / 'diff.png').read_bytes()[:8] == PNG_MAGIC
    assert compare(runs['ntm'], perturbed, tolerance=1e-4)['equal']


def test_cli_compare_exit_codes(runs):
    def run(*args):
        return subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', *args],
                              capture_output=True, text=True, timeout=120)
    same = run('compare', str(runs['ntm']), str(runs['ntm']), '--json')
    assert same.returncode == 0 and 'EQUAL' in same.stdout
    assert json.loads(same.stdout.splitlines()[-1])['equal'] is True
    other = run('compare', str(runs['ntm']), str(runs['plain']))
    assert other.returncode == 1 and 'DIFFERENT' in other.stdout
    missing = run('report', '/nonexistent/run')
    assert missing.returncode == 2 and 'not found' in missing.stderr


def test_versus_draws_three_protocols_in_one_figure(runs, tmp_path):
    order = [runs['ntm'], runs['plain'], runs['hybrid']]
    path, labels = versus(order, tmp_path / 'three.png')
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert [lab.split(' | ')[2] for lab in labels] == ['ntm/adaptive', 'plain/adaptive',
                                                       'hybrid/adaptive']
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'report', str(runs['ntm']),
                           '--agent', '1', '--against', str(runs['plain']), '--against',
                           str(runs['hybrid']), '--out', str(tmp_path / 'fig')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / 'fig' / 'versus.png').read_bytes()[:8] == PNG_MAGIC


def test_compare_names_the_runs_and_hybrid_equals_ntm_on_the_counterexample(runs):
    # In Sec. 3.1's cycle an unreachable agent never has a live in-arc, so the hybrid
    # protocol's extra arcs (unreachable -> unreachable) never exist: it is the mapping,
    # exactly, and differs from plain.
    same = compare(runs['hybrid'], runs['ntm'], tolerance=0.0)
    assert same['equal'] and same['overall'] == 0.0
    assert [r.split(' | ')[2] for r in same['runs']] == ['hybrid/adaptive', 'ntm/adaptive']
    proc = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'compare',
                           str(runs['hybrid']), str(runs['plain'])],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and 'DIFFERENT' in proc.stdout
    assert 'A: counterexample_3 | sampled | hybrid/adaptive' in proc.stdout
    assert 'B: counterexample_3 | sampled | plain/adaptive' in proc.stdout
