"""Shared fixtures of the test suite."""

import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.core.scenario import scenario_from_dict
import pytest

REPO = Path(__file__).resolve().parents[1]


def small_scenario_dict(**sections):
    """Return a 3-agent manipulator scenario with a cycle (2 <-> 3) behind pin 1."""
    data = {
        'name': 'small', 'plant': 'manipulator', 'agents': 3, 'pins': [1],
        'arcs': [[1, 2], [2, 3], [3, 2]],
        'links': {'model': 'exponential', 'failure_rate': 1.0, 'repair_rate': 1.5,
                  'initially_broken': 1},
        'simulation': {'horizon': 4.0, 'control_period': 0.01, 'record_period': 0.05},
        'initial': {'leader': [0.5, 0.5, 0.0, 0.0], 'spread': 1.0},
    }
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return data


@pytest.fixture
def small_scenario():
    return scenario_from_dict(small_scenario_dict())


@pytest.fixture(scope='session')
def prefix(tmp_path_factory):
    """Build the package with colcon once per session; return its install prefix."""
    pytest.importorskip('rclpy')
    colcon = Path(sys.executable).parent / 'colcon'
    if not colcon.exists():
        pytest.skip('colcon is not installed in this environment')
    base = tmp_path_factory.mktemp('colcon')
    proc = subprocess.run([str(colcon), 'build', '--base-paths', str(REPO), '--build-base',
                           str(base / 'build'), '--install-base', str(base / 'install')],
                          cwd=base, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return base / 'install'


@pytest.fixture
def context(tmp_path, monkeypatch):
    """Return a private rclpy context on this process's own DDS domain, loopback only."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context
    monkeypatch.setenv('ROS_DOMAIN_ID', str(os.getpid() % 90 + 5))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_LOG_DIR' not in os.environ:
        monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'ros_log'))
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture(autouse=True, scope='session')
def design_cache_dir(tmp_path_factory):
    """Keep the gain design cache of the whole session out of the user's ~/.cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('MAS_SYNC_CACHE_DIR', str(tmp_path_factory.mktemp('design_cache')))
        yield


# --- layers: per-layer counts, and no silently skipped layer under CI=true ------------------

#: The suite's layers, by marker, most specific first (a system test may also be slow).
LAYERS = ('linter', 'system', 'node', 'unit')
#: Layers whose skip is a failure under CI=true: CI has ROS, colcon and the linters.
REQUIRED_UNDER_CI = ('linter', 'system', 'node')


def _ci() -> bool:
    return os.environ.get('CI', '').lower() == 'true'


def _layer(item) -> str:
    return next((name for name in LAYERS if item.get_closest_marker(name)), 'unmarked')


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    return longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


#: The layer each test folder holds (its tests' marker); test/multihost has its own marker.
FOLDER_LAYERS = {'unit': 'unit', 'node': 'node', 'system': 'system', 'lint': 'linter'}


def pytest_collection_modifyitems(config, items):
    """Refuse a test whose layer (marker) is not that of its folder (test/unit: unit, ...)."""
    misplaced = [f'{item.nodeid} ({_layer(item)})' for item in items
                 if FOLDER_LAYERS.get(Path(str(item.fspath)).parent.name, _layer(item))
                 != _layer(item)]
    if misplaced:
        raise pytest.UsageError('tests outside the folder of their marker: '
                                + ', '.join(misplaced))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Tag each report with its layer; under CI=true a skipped node/system/linter test fails."""
    outcome = yield
    report = outcome.get_result()
    report.layer = _layer(item)
    if (_ci() and report.skipped and not hasattr(report, 'wasxfail')
            and report.layer in REQUIRED_UNDER_CI):
        report.outcome = 'failed'
        report.longrepr = (f'CI=true: a {report.layer} test may not be skipped '
                           f'({_skip_reason(report)})')


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """Under CI=true a test module that skips itself whole (importorskip) fails."""
    outcome = yield
    report = outcome.get_result()
    if _ci() and report.skipped:
        report.outcome = 'failed'
        report.longrepr = (f'CI=true: {collector.nodeid} may not be skipped '
                           f'({_skip_reason(report)})')


def pytest_terminal_summary(terminalreporter):
    """Print how many tests of each layer passed, failed and were skipped."""
    counts = {}
    for outcome in ('passed', 'failed', 'skipped', 'error', 'xfailed', 'xpassed'):
        for report in terminalreporter.stats.get(outcome, []):
            if getattr(report, 'when', 'call') != 'call' and outcome == 'passed':
                continue
            layer = getattr(report, 'layer', None)
            if layer is None:  # a collection report: a whole module
                layer = 'module'
            per = counts.setdefault(layer, {})
            per[outcome] = per.get(outcome, 0) + 1
    if not counts:
        return
    order = [*reversed(LAYERS), 'unmarked', 'module']
    parts = [f'{layer} ' + ', '.join(f'{n} {outcome}' for outcome, n in counts[layer].items())
             for layer in order if layer in counts]
    terminalreporter.write_line('tests per layer: ' + '; '.join(parts)
                                + ('  (CI=true: skipped layers fail)' if _ci() else ''))
