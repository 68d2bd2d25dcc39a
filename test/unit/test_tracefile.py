"""One trace writer: simulator and monitor write traces (CSV, Parquet) through TraceRecord."""

import json
import subprocess
import sys

from mas_sync_ros.core.metrics import write_run
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace, trace_columns, TraceRecord, TraceWriter
import numpy as np
import pytest


@pytest.mark.unit
def test_absent_agents_get_no_row_and_cells_keep_their_format(tmp_path):
    x0 = np.array([1.0, -2.0])
    rec = TraceRecord.from_states(0.25, x0, {1: (np.array([1.5, -2.0]), 3.0, True),
                                             3: (np.array([1.0, -1.0]), np.nan, False)},
                                  true=np.array([True, True, False]))
    np.testing.assert_array_equal(rec.reported, [True, False, True])
    np.testing.assert_array_equal(rec.error_norm, [0.5, np.nan, 1.0])
    with TraceWriter(tmp_path / 'trace.csv', 2) as writer:
        writer.write(rec)
    lines = (tmp_path / 'trace.csv').read_text().splitlines()
    assert lines == [
        ','.join(trace_columns(2)),
        '0.25,0,1.0,-2.0,0.0,0.0,0.0,0.0,,1,1',
        f'0.25,1,1.5,-2.0,0.5,0.0,0.5,{0.5 / 5.0 ** 0.5!r},3.0,1,1',
        f'0.25,3,1.0,-1.0,0.0,1.0,1.0,{1.0 / 5.0 ** 0.5!r},,0,0',
    ]
    tr = read_trace(tmp_path / 'trace.csv')
    assert np.isnan(tr['error_norm'][0, 2]) and tr['error_norm'][0, 3] == 1.0


@pytest.mark.unit
def test_a_zero_reference_gives_an_infinite_relative_error(tmp_path):
    rec = TraceRecord(t=0.0, x0=np.zeros(2), e=np.ones((2, 2)), gain=np.ones(2),
                      believed=np.ones(2, bool), true=np.ones(2, bool),
                      present=np.array([True, False]))
    np.testing.assert_array_equal(rec.relative_error, [np.inf, np.nan])


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', *args],
                          capture_output=True, text=True, timeout=120)


def _both_formats(tmp_path, res):
    """Write ``res`` as CSV and as Parquet; return the two run directories."""
    write_run(res, tmp_path / 'csv', 'csv')
    write_run(res, tmp_path / 'parquet', 'parquet')
    assert (tmp_path / 'csv' / 'trace.csv').is_file()
    assert (tmp_path / 'parquet' / 'trace.parquet').is_file()
    assert not (tmp_path / 'parquet' / 'trace.csv').exists()
    return tmp_path / 'csv', tmp_path / 'parquet'


@pytest.mark.unit
@pytest.mark.parametrize('mode', ['sampled', 'continuous'])
def test_a_parquet_and_a_csv_trace_of_one_run_hold_the_same_values(tmp_path, mode):
    pytest.importorskip('pyarrow')
    res = simulate(load_scenario('counterexample_3', ['horizon=2', f'mode={mode}',
                                                      'gain=adaptive']), seed=4)
    csv_dir, parquet_dir = _both_formats(tmp_path, res)
    a, b = read_trace(csv_dir), read_trace(parquet_dir)
    assert a['columns'] == b['columns'] == trace_columns(4)
    for key in ('t', 'x', 'e', 'error_norm', 'relative_error', 'gain', 'reachable',
                'reachable_true'):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert np.isnan(b['gain'][:, 0]).all() and np.isfinite(b['gain'][:, 1:]).all()
    # What pandas or polars see: the Parquet columns, typed, the leader's gain null.
    import pyarrow.parquet as pq
    table = pq.read_table(parquet_dir / 'trace.parquet')
    assert table.num_rows == len(res.t) * 4
    assert str(table.schema.field('agent').type) == 'int64'
    assert str(table.schema.field('reachable').type) == 'int8'
    assert table.column('gain').null_count == len(res.t)


@pytest.mark.unit
def test_absent_agents_and_row_groups_read_back_the_same_from_parquet(tmp_path, monkeypatch):
    pytest.importorskip('pyarrow')
    import pyarrow.parquet as pq

    from mas_sync_ros.core import tracefile
    monkeypatch.setattr(tracefile, 'PARQUET_ROW_GROUP_ROWS', 5)
    x0 = np.array([1.0, -2.0])
    records = [TraceRecord.from_states(0.25 * k, x0 * k, {
        1: (np.array([1.5, -2.0]) * k, 3.0, True),
        3: (np.array([1.0, -1.0]), np.nan, False)}, true=np.array([True, True, False]))
        for k in range(7)]
    for name in ('trace.csv', 'trace.parquet'):
        with TraceWriter(tmp_path / name, 2) as writer:
            for rec in records:
                writer.write(rec)
    a, b = read_trace(tmp_path / 'trace.csv'), read_trace(tmp_path / 'trace.parquet')
    for key in ('t', 'x', 'e', 'error_norm', 'relative_error', 'gain', 'reachable'):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert np.isnan(b['error_norm'][:, 2]).all() and np.isinf(b['relative_error'][0, 1])
    # 21 rows in groups of at most 5 (+ a record's rows): the writer never held them all.
    meta = pq.ParquetFile(tmp_path / 'trace.parquet').metadata
    assert meta.num_rows == 21 and meta.num_row_groups == 4


@pytest.mark.unit
def test_auto_writes_parquet_for_large_traces_and_drops_the_other(tmp_path, monkeypatch):
    pytest.importorskip('pyarrow')
    from mas_sync_ros.core import tracefile
    assert tracefile.choose_trace_format('auto', tracefile.AUTO_PARQUET_MIN_ROWS) == 'parquet'
    assert tracefile.choose_trace_format('auto', tracefile.AUTO_PARQUET_MIN_ROWS - 1) == 'csv'
    with pytest.raises(ValueError, match='trace format'):
        tracefile.choose_trace_format('json', 1)
    res = simulate(load_scenario('counterexample_3', ['horizon=1']), seed=1)
    rows = len(res.t) * 4
    write_run(res, tmp_path, 'auto')
    assert (tmp_path / 'trace.csv').is_file()
    monkeypatch.setattr(tracefile, 'AUTO_PARQUET_MIN_ROWS', rows)
    write_run(res, tmp_path, 'auto')
    assert (tmp_path / 'trace.parquet').is_file() and not (tmp_path / 'trace.csv').exists()
    assert tracefile.trace_path(tmp_path).name == 'trace.parquet'


@pytest.mark.unit
def test_compare_report_and_coverage_read_a_parquet_run(tmp_path):
    pytest.importorskip('pyarrow')
    pytest.importorskip('matplotlib')
    out = tmp_path / 'pq'
    proc = _cli('simulate', 'counterexample_3', '--set', 'horizon=2', '--trace-format',
                'parquet', '--out', str(out), '--quiet')
    assert proc.returncode == 0, proc.stderr
    assert (out / 'trace.parquet').is_file() and not (out / 'trace.csv').exists()
    proc = _cli('simulate', 'counterexample_3', '--set', 'horizon=2', '--trace-format', 'csv',
                '--out', str(tmp_path / 'csv'), '--quiet')
    assert proc.returncode == 0, proc.stderr
    cmp = _cli('compare', str(out), str(tmp_path / 'csv'), '--tol', '0', '--json')
    assert cmp.returncode == 0, cmp.stdout + cmp.stderr
    result = json.loads(cmp.stdout.splitlines()[-1])
    assert result['overall'] == 0.0 and result['common_records'] == 41
    rep = _cli('report', str(out))
    assert rep.returncode == 0, rep.stderr
    assert list((out / 'report').glob('*.png'))


@pytest.mark.unit
def test_a_parquet_run_without_pyarrow_stops_before_it_simulates(tmp_path, monkeypatch,
                                                                 capsys):
    from mas_sync_ros.tool import cli

    def missing():
        raise ImportError('trace.parquet needs pyarrow')
    monkeypatch.setattr(cli, 'pyarrow_modules', missing)
    monkeypatch.setattr(cli, 'simulate', lambda *a, **k: pytest.fail('simulated'))
    assert cli.main(['simulate', 'counterexample_3', '--trace-format', 'parquet', '--out',
                     str(tmp_path / 'run'), '--quiet']) == 2
    assert '--trace-format csv' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()


@pytest.mark.unit
def test_csv_rows_are_the_shortest_exact_text_of_every_value():
    # The monitor's CSV writer formats a record's rows through tolist and map(repr): the
    # same text as one repr per numpy cell (what it did before), NaN as an empty cell.
    from mas_sync_ros.core.tracefile import _csv_lines

    def per_cell(block):
        lines = []
        for row in block:
            cells = [repr(float(row[0])), str(int(row[1]))]
            cells += ['' if np.isnan(v) else repr(float(v)) for v in row[2:-2]]
            cells += [str(int(row[-2])), str(int(row[-1]))]
            lines.append(','.join(cells))
        return '\n'.join(lines) + '\n'
    rng = np.random.default_rng(3)
    block = rng.normal(size=(301, 15)) * 10.0 ** rng.integers(-300, 300, size=(301, 15))
    block[:, 0] = 0.35
    block[:, 1] = np.arange(301)
    block[:, -2:] = rng.integers(0, 2, size=(301, 2))
    block[5, 3] = block[7, -3] = np.nan
    block[6, 4], block[8, 4], block[9, 5], block[10, 6] = np.inf, -np.inf, -0.0, -np.nan
    block[11, 7], block[12, 8] = 5e-324, 1.7976931348623157e308
    assert _csv_lines(block) == per_cell(block)
    assert ',,' in _csv_lines(block) and 'nan' not in _csv_lines(block)
