"""Shared fixtures of the test suite."""

from mas_sync_ros.core.scenario import scenario_from_dict
import pytest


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


@pytest.fixture(autouse=True, scope='session')
def design_cache_dir(tmp_path_factory):
    """Keep the gain design cache of the whole session out of the user's ~/.cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv('MAS_SYNC_CACHE_DIR', str(tmp_path_factory.mktemp('design_cache')))
        yield
