"""scripts/setup_env.sh refuses what cannot work: one line, exit 2, before making anything."""

import os
from pathlib import Path
import subprocess
import sys

from mas_sync_ros.spawner import build
import pytest

pytestmark = pytest.mark.unit

REPO = Path(__file__).resolve().parents[2]
SETUP = REPO / 'scripts' / 'setup_env.sh'
THIS_PYTHON = '%d.%d' % sys.version_info[:2]


def _setup(tmp_path, **env):
    """Run setup_env.sh with VENV in ``tmp_path`` and no sourced ROS 2 unless ``env`` says."""
    base = {k: v for k, v in os.environ.items()
            if k not in ('ROS_DISTRO', 'PYTHONPATH', 'PYTHON', 'VENV')}
    base['VENV'] = str(tmp_path / 'venv')
    base.update(env)
    return subprocess.run(['bash', str(SETUP)], env=base, capture_output=True, text=True,
                          timeout=60)


def _refused(proc, *words):
    """Assert exit 2 with one ``[setup] error:`` line holding ``words``; return the line."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('[setup] error: '), proc.stderr
    assert proc.stdout == '' and 'Traceback' not in proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _fake_python(tmp_path, version):
    """Write an executable that answers setup_env.sh's version probe as Python ``version``."""
    path = tmp_path / f'python{version}'
    path.write_text(f'#!/bin/sh\necho "{version} $0"\n')
    path.chmod(0o755)
    return path


def _fake_ros(tmp_path, version, rclpy_body=''):
    """Fake a sourced ROS 2 Jazzy as setup.bash leaves it: ROS_DISTRO, rclpy on PYTHONPATH."""
    site = tmp_path / 'opt_ros_jazzy' / 'lib' / f'python{version}' / 'site-packages'
    (site / 'rclpy').mkdir(parents=True)
    (site / 'rclpy' / '__init__.py').write_text(rclpy_body)
    return {'ROS_DISTRO': 'jazzy', 'PYTHONPATH': str(site)}, site


def test_a_python_that_does_not_run_is_refused(tmp_path):
    _refused(_setup(tmp_path, PYTHON=str(tmp_path / 'no_python3.12')), 'PYTHON=', 'does not run')
    assert not (tmp_path / 'venv').exists()


def test_a_python_older_than_3_11_is_refused(tmp_path):
    _refused(_setup(tmp_path, PYTHON=str(_fake_python(tmp_path, '3.10'))),
             'is Python 3.10', '3.11 or newer')
    assert not (tmp_path / 'venv').exists()


def test_another_ros_distribution_is_refused(tmp_path):
    _refused(_setup(tmp_path, ROS_DISTRO='humble'), 'ROS_DISTRO=humble', 'Jazzy')


def test_a_ros_distro_without_rclpy_on_the_path_is_refused(tmp_path):
    _refused(_setup(tmp_path, ROS_DISTRO='jazzy'), 'no rclpy is on PYTHONPATH',
             'source /opt/ros/jazzy/setup.bash')


def test_a_python_the_sourced_ros_is_not_built_for_is_refused_saying_which(tmp_path):
    env, site = _fake_ros(tmp_path, '3.99')
    line = _refused(_setup(tmp_path, PYTHON=sys.executable, **env),
                    'built for Python 3.99', f'is {THIS_PYTHON}', 'PYTHON=python3.99')
    assert str(site) in line
    # Without PYTHON the ROS 2's own Python is taken, and there is none here.
    _refused(_setup(tmp_path, **env), 'built for Python 3.99', 'python3.99 does not run')
    assert not (tmp_path / 'venv').exists()


def test_a_sourced_rclpy_that_does_not_load_is_refused_and_the_venv_kept(tmp_path):
    env, _ = _fake_ros(tmp_path, THIS_PYTHON, "raise ImportError('librcl.so: not found')")
    # A venv of another Python is there: it would be made again, but not before the new one
    # is known to work, so it stays as it was.
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    (venv / 'pyvenv.cfg').write_text('include-system-site-packages = false\n')
    (venv / 'bin' / 'python').symlink_to(_fake_python(tmp_path, '3.10'))
    _refused(_setup(tmp_path, PYTHON=sys.executable, **env),
             "cannot load the sourced ROS 2 jazzy's rclpy", 'librcl.so: not found', 'PYTHON=')
    assert sorted(p.name for p in venv.iterdir()) == ['bin', 'pyvenv.cfg']


def test_a_venv_place_that_is_not_a_venv_is_refused(tmp_path):
    (tmp_path / 'venv').mkdir()
    (tmp_path / 'venv' / 'notes.txt').write_text('mine')
    _refused(_setup(tmp_path), 'is not a venv', 'VENV=')
    assert (tmp_path / 'venv' / 'notes.txt').read_text() == 'mine'


def test_an_install_built_by_another_python_is_rebuilt(tmp_path):
    clock = build.executable(tmp_path, 'clock')
    clock.parent.mkdir(parents=True)
    clock.write_text(f'#!{sys.prefix}/bin/python\nimport sys\n')
    assert build.built_for_this_python(tmp_path)
    clock.write_text('#!/elsewhere/venv/bin/python\nimport sys\n')
    assert not build.built_for_this_python(tmp_path)
    clock.unlink()
    assert not build.built_for_this_python(tmp_path)
