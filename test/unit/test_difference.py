"""One difference measure wherever a run is compared: the reference check, compare, the plot."""

import subprocess
import sys

from mas_sync_ros.core.difference import (common_records, describe, DIFFERENCE_FORMULA,
                                          DIFFERENCE_NAME, error_difference, largest)
from mas_sync_ros.core.metrics import write_run
from mas_sync_ros.core.reference import compare_to_reference
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.spawner.verdict import verdict_line, verdict_record
from mas_sync_ros.tool.report import compare, compare_line, plot_difference
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_a_hand_built_pair_of_traces_has_the_difference_worked_out_by_hand():
    # Two records, two agents of a 2-state plant.  Record 0: the reference leader at
    # (3, 4), |x0| = 5; record 1: at (0.5, 0), below 1, so the scale is 1.
    x0_b = np.array([[3.0, 4.0], [0.5, 0.0]])
    x0_a = np.array([[3.0, 4.5], [0.5, 0.0]])  # the run's leader off by 0.5 in record 0
    e_b = np.zeros((2, 2, 2))
    e_a = np.array([[[0.0, -2.0], [1.0, 0.0]],      # record 0: agent 1 off by 2, agent 2 by 1
                    [[0.25, 0.1], [np.nan, np.nan]]])  # record 1: agent 2 did not report
    diff = error_difference(e_a, e_b, x0_a, x0_b)
    expected = np.array([[0.5 / 5, 2.0 / 5, 1.0 / 5],
                         [0.0, 0.25, np.nan]])
    np.testing.assert_array_equal(np.isnan(diff), np.isnan(expected))
    np.testing.assert_allclose(diff[~np.isnan(diff)], expected[~np.isnan(expected)],
                               rtol=1e-15)
    assert largest(diff) == (0.4, 0, 1)
    assert largest(np.full((2, 3), np.nan)) is None
    with pytest.raises(ValueError, match='not the same records'):
        error_difference(e_a[:1], e_b, x0_a, x0_b)


def test_records_are_matched_by_time_and_the_unmatched_left_out():
    ia, ib = common_records(np.array([0.0, 0.05, 0.1, 0.3]),
                            np.array([0.05 + 5e-10, 0.1, 0.2, 0.3]))
    assert ia.tolist() == [1, 2, 3] and ib.tolist() == [0, 1, 3]


@pytest.fixture(scope='module')
def pair(tmp_path_factory):
    """Return a simulated run, and a copy of it with one component of agent 2 off at 0.5 s."""
    base = tmp_path_factory.mktemp('pair')
    sc = load_scenario('counterexample_3', ['horizon=2'])
    result = simulate(sc, seed=1)
    write_run(result, base / 'sim')
    lines = (base / 'sim' / 'trace.csv').read_text().splitlines()
    header = lines[0].split(',')
    row = next(k for k, line in enumerate(lines[1:], 1)
               if line.split(',')[:2] == ['0.5', '2'])
    cells = lines[row].split(',')
    leader = lines[row - 2].split(',')  # the record's leader row comes first
    assert leader[1] == '0'
    x0 = np.array([float(leader[header.index(f'x{k + 1}')]) for k in range(2)])
    cells[header.index('e2')] = repr(float(cells[header.index('e2')]) + 3e-6)
    lines[row] = ','.join(cells)
    (base / 'run').mkdir()
    (base / 'run' / 'trace.csv').write_text('\n'.join(lines) + '\n')
    # What the difference is, worked out apart from the code: 3e-6 over max(1, |x0|).
    return base, result, 3e-6 / max(1.0, float(np.hypot(*x0)))


def test_the_reference_check_and_compare_report_the_same_figure(pair):
    base, result, expected = pair
    check = compare_to_reference(read_trace(base / 'run'), result)
    compared = compare(base / 'run', base / 'sim')
    assert check['max_difference'] == pytest.approx(expected, rel=1e-9)
    assert compared['overall'] == check['max_difference']
    assert (check['agent'], check['t_s']) == (compared['agent'], compared['t_s']) == (2, 0.5)
    assert check['measure'] == compared['measure'] == DIFFERENCE_NAME
    assert compared['max_difference'][1] == compared['overall']  # agent 2's
    assert compared['max_difference'][0] == 0.0 and compared['leader_difference'] == 0.0


def test_every_output_names_the_measure_the_same_way(pair, tmp_path):
    base, result, expected = pair
    named = f'largest {DIFFERENCE_NAME} {DIFFERENCE_FORMULA}'
    check = compare_to_reference(read_trace(base / 'run'), result, tolerance=1e-3)
    verdict = verdict_record(0, [], check)
    assert verdict['difference_measure'] == f'{DIFFERENCE_NAME} {DIFFERENCE_FORMULA}'
    assert f'({describe(expected)})' in verdict_line(verdict)
    assert describe(expected).startswith(named)
    line = compare_line(compare(base / 'run', base / 'sim', tolerance=1e-3))
    assert line == f'{describe(expected)} (agent 2 at 0.5 s); tolerance 0.001: EQUAL'
    assert compare_line(compare(base / 'sim', base / 'sim')) == (
        f'{describe(0.0)} (every agent-record alike); tolerance 1e-06: EQUAL')
    printed = subprocess.run(
        [sys.executable, '-m', 'mas_sync_ros.tool', 'compare', str(base / 'run'),
         str(base / 'sim'), '--plot', str(tmp_path / 'difference.png')],
        capture_output=True, text=True, timeout=120)
    assert printed.returncode == 1  # 1e-6 by default: different
    assert f'{describe(expected)} (agent 2 at 0.5 s); tolerance 1e-06: DIFFERENT' in \
        printed.stdout.splitlines(), printed.stdout
    assert (tmp_path / 'difference.png').stat().st_size > 5000


def test_difference_png_marks_and_labels_its_floor(tmp_path):
    t = np.array([0.0, 0.05, 0.1])
    diff = np.array([[0.0, 0.0], [0.0, 2.5e-14], [0.0, 4e-13]])  # record 0: equal
    legend = plot_difference(t, diff, 1e-6, tmp_path / 'difference.png')
    assert legend == [f'largest {DIFFERENCE_NAME} {DIFFERENCE_FORMULA} of the record (the '
                      'leader and every agent)',
                      'tolerance 1e-06', 'floor 1e-15: a difference of 0 is drawn here']
    assert (tmp_path / 'difference.png').read_bytes()[:4] == b'\x89PNG'
