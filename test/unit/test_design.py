"""The gain design cache: hits equal fresh designs bit for bit; bad files are recomputed."""

import importlib.util
import json
import os
import subprocess
import sys

from conftest import small_scenario_dict
from mas_sync_ros.core import design as dz
from mas_sync_ros.core.gains import ObserverDesign
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.scenario import load_scenario, scenario_from_dict
import numpy as np
import pytest

pytestmark = pytest.mark.unit

PACKAGED = ('paper_manipulators_30', 'paper_motors_4', 'counterexample_3',
            'observer_manipulators_30')


def assert_identical(a, b):
    """Two SampledDesigns hold the same arrays, bit for bit."""
    assert type(a.design) is type(b.design)
    for name in ('K', 'P', 'calK'):
        x, y = getattr(a.design, name), getattr(b.design, name)
        assert x.dtype == y.dtype == np.float64 and x.shape == y.shape
        assert x.tobytes() == y.tobytes(), name
    assert a.design.k_star == b.design.k_star
    if isinstance(a.design, ObserverDesign):
        assert a.design.C.tobytes() == b.design.C.tobytes()
    assert (a.g_crit == b.g_crit) or (np.isnan(a.g_crit) and np.isnan(b.g_crit))
    if a.gain_cap is None:
        assert b.gain_cap is None
    else:
        assert a.gain_cap.tobytes() == b.gain_cap.tobytes()


def no_compute(monkeypatch):
    """Make a cache miss an error, so a passing call is a hit."""
    def fail(_scenario):
        raise AssertionError('the design was recomputed')
    monkeypatch.setattr(dz, 'compute_sampled_design', fail)


@pytest.mark.parametrize('name', PACKAGED)
def test_a_hit_gives_the_freshly_computed_design(name, tmp_path, monkeypatch):
    sc = load_scenario(name, ['mode=sampled'])
    fresh = dz.compute_sampled_design(sc)
    assert dz.load_cached(sc, tmp_path) is None
    first = dz.sampled_design(sc, directory=tmp_path)  # miss: computed and stored
    assert dz.cache_path(sc, tmp_path).is_file()
    assert not [p for p in tmp_path.iterdir() if p.suffix == '.tmp']
    no_compute(monkeypatch)
    hit = dz.sampled_design(sc, directory=tmp_path)
    assert_identical(first, fresh)
    assert_identical(hit, fresh)
    # The same as the simulator's path: scenario_design, then resolve_gain_cap.
    d = dz.scenario_design(sc)
    cap, g_crit = dz.resolve_gain_cap(sc, d, 'sampled')
    assert_identical(hit, dz.SampledDesign(d, cap, g_crit))


def test_a_follower_spec_from_a_warm_cache_equals_a_fresh_one(tmp_path, monkeypatch):
    monkeypatch.setenv(dz.CACHE_ENV, str(tmp_path))
    sc = load_scenario('paper_manipulators_30', ['mode=sampled'])
    assert dz.warm_cache(sc) == dz.cache_path(sc, tmp_path)
    fresh = dz.compute_sampled_design(sc)
    no_compute(monkeypatch)
    for agent in (1, 17, 30):
        spec = GroupSpec.from_scenario(sc, [agent])
        assert_identical(dz.SampledDesign(spec.design, spec.gain_cap, fresh.g_crit),
                         dz.SampledDesign(fresh.design, fresh.gain_cap[agent - 1:agent],
                                          fresh.g_crit))


def _edit(field, value):
    def change(record):
        record[field] = value
        return json.dumps(record)
    return change


CORRUPTIONS = {
    'empty': lambda r: '',
    'not json': lambda r: 'design: [1, 2',
    'truncated': lambda r: json.dumps(r)[:100],
    'a list': lambda r: json.dumps([r]),
    'another format': _edit('format', dz.FORMAT_VERSION + 1),
    'another key': _edit('key', '0' * 64),
    'another kind': _edit('kind', 'observer'),
    'wrong shape': _edit('K', [[1.0, 2.0]]),
    'NaN entry': lambda r: json.dumps(r).replace(str(r['P'][0][0]), 'NaN', 1),
    'non-numbers': _edit('calK', 'abc'),
    'missing P': lambda r: json.dumps({k: v for k, v in r.items() if k != 'P'}),
    'bad g_crit': _edit('g_crit', -1.0),
    'NaN g_crit': _edit('g_crit', float('nan')),
    'another k_star': _edit('k_star', 3.0),
}


@pytest.mark.parametrize('corruption', sorted(CORRUPTIONS))
def test_a_corrupt_or_mismatching_file_is_recomputed(corruption, tmp_path):
    sc = load_scenario('counterexample_3', ['mode=sampled'])
    fresh = dz.sampled_design(sc, directory=tmp_path)
    path = dz.cache_path(sc, tmp_path)
    record = json.loads(path.read_text())
    path.write_text(CORRUPTIONS[corruption](record))
    assert dz.load_cached(sc, tmp_path) is None
    again = dz.sampled_design(sc, directory=tmp_path)
    assert_identical(again, fresh)
    assert dz.load_cached(sc, tmp_path) is not None  # rewritten, valid again


def test_an_observer_file_with_another_c_is_recomputed(tmp_path):
    sc = load_scenario('observer_counterexample_3', ['mode=sampled'])
    fresh = dz.sampled_design(sc, directory=tmp_path)
    path = dz.cache_path(sc, tmp_path)
    record = json.loads(path.read_text())
    record['C'] = (np.array(record['C']) * 2.0).tolist()
    path.write_text(json.dumps(record))
    assert dz.load_cached(sc, tmp_path) is None
    assert_identical(dz.sampled_design(sc, directory=tmp_path), fresh)


def small(**sections):
    return scenario_from_dict(small_scenario_dict(**sections))


@pytest.mark.parametrize('changed', [
    {'control': {'k_star': 3.0}},
    {'simulation': {'control_period': 0.02, 'record_period': 0.1}},
    {'plant': 'motor', 'initial': {'leader': [0.5, 0.5, 0.0]}},
    {'observer': {'C': [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]}},
], ids=['k_star', 'control_period', 'plant', 'observer'])
def test_a_changed_design_input_gives_another_key(changed):
    assert dz.design_key(small(**changed)) != dz.design_key(small())


def test_a_changed_plant_matrix_gives_another_key():
    base = small(plant={'A': [[0.0, 1.0], [-1.0, 0.0]], 'B': [[0.0], [1.0]], 'f': ['0', '0']},
                 initial={'leader': [1.0, 0.0]})
    other = small(plant={'A': [[0.0, 1.0], [-1.0, 1e-12]], 'B': [[0.0], [1.0]],
                         'f': ['0', '0']},
                  initial={'leader': [1.0, 0.0]})
    assert dz.design_key(base) != dz.design_key(other)


@pytest.mark.parametrize('changed', [
    {'simulation': {'horizon': 9.0}},
    {'control': {'gain_cap': 'none'}},
    {'control': {'gain_cap': 7.5}},
    {'arcs': [[1, 2], [2, 3]]},
    {'pins': [1, 3]},
], ids=['horizon', 'cap none', 'cap number', 'arcs', 'pins'])
def test_what_the_design_does_not_depend_on_shares_the_entry(changed, tmp_path, monkeypatch):
    """Topology and gain_cap are not in the key: the cap is recomputed from the cached g_crit."""
    dz.sampled_design(small(), directory=tmp_path)
    sc = small(**changed)
    assert dz.design_key(sc) == dz.design_key(small())
    fresh = dz.compute_sampled_design(sc)
    no_compute(monkeypatch)
    assert_identical(dz.sampled_design(sc, directory=tmp_path), fresh)


def test_an_unwritable_cache_is_no_error(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    sc = small()
    assert dz.store(sc, *dz.compute_sampled_design(sc)[::2], directory=blocker) is None
    assert_identical(dz.sampled_design(sc, directory=blocker), dz.compute_sampled_design(sc))
    assert dz.warm_cache(sc, blocker) is None


def test_cache_directory_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv(dz.CACHE_ENV, str(tmp_path / 'explicit'))
    assert dz.cache_dir() == tmp_path / 'explicit'
    monkeypatch.delenv(dz.CACHE_ENV)
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'xdg'))
    assert dz.cache_dir() == tmp_path / 'xdg' / 'mas_sync_ros'
    monkeypatch.delenv('XDG_CACHE_HOME')
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    assert dz.cache_dir() == tmp_path / 'home' / '.cache' / 'mas_sync_ros'


FOLLOWER_IMPORTS = """
from mas_sync_ros.core.groupspec import GroupSpec
from mas_sync_ros.core.scenario import load_scenario
import mas_sync_ros.nodes.follower
import sys
spec = GroupSpec.from_scenario(load_scenario('paper_manipulators_30', ['mode=sampled']), [3])
print('scipy' in sys.modules, any(m.startswith('rosbags') for m in sys.modules))
"""


@pytest.mark.skipif(importlib.util.find_spec('rclpy') is None, reason='needs rclpy')
def test_a_follower_with_a_warm_cache_imports_no_scipy(tmp_path):
    env = dict(os.environ, **{dz.CACHE_ENV: str(tmp_path)})

    def modules():
        out = subprocess.run([sys.executable, '-c', FOLLOWER_IMPORTS], env=env, check=True,
                             capture_output=True, text=True, timeout=120).stdout.split()
        return out[-2:]

    assert modules() == ['True', 'False']  # cold: it computes the design, with scipy
    assert modules() == ['False', 'False']  # warm (the cold run stored it): no scipy
