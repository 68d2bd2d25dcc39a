"""What a node process loads, in the ROS-free parts: the digest, byte code, environment."""

import hashlib
import os
import subprocess
import sys

from mas_sync_ros.core.digest import sha256
from mas_sync_ros.spawner import build
import pytest


@pytest.mark.unit
def test_the_digest_is_sha256():
    for data in (b'', b'abc', bytes(range(256)) * 100):
        assert sha256(data).hexdigest() == hashlib.sha256(data).hexdigest()


@pytest.mark.unit
def test_byte_compile_writes_the_missing_byte_code(tmp_path, monkeypatch):
    # colcon under PYTHONDONTWRITEBYTECODE installs no byte code: the spawner writes it.
    monkeypatch.setenv('PYTHONDONTWRITEBYTECODE', '1')
    package = build.site_packages(tmp_path) / build.PACKAGE
    (package / 'sub').mkdir(parents=True)
    for f in (package / '__init__.py', package / 'sub' / 'mod.py'):
        f.write_text('VALUE = 1\n')
    assert build.byte_compile(tmp_path)
    tag = sys.implementation.cache_tag
    assert (package / '__pycache__' / f'__init__.{tag}.pyc').exists()
    assert (package / 'sub' / '__pycache__' / f'mod.{tag}.pyc').exists()
    assert build.package_environment(tmp_path, {})['PYTHONPATH'] == str(
        build.site_packages(tmp_path))


@pytest.mark.unit
def test_node_environment_gives_numpy_one_thread_unless_told_otherwise():
    assert build.node_environment({'A': 'b'}) == {'A': 'b', 'OPENBLAS_NUM_THREADS': '1'}
    assert build.node_environment({'OPENBLAS_NUM_THREADS': '4'})['OPENBLAS_NUM_THREADS'] == '4'


#: What a node process started by hand sees of OpenBLAS's thread setting, once the node
#: package is imported (as every node executable does first), and numpy's threads then.
BY_HAND_THREADS = """
import mas_sync_ros.nodes  # noqa: F401
import numpy
import os
print(os.environ.get('OPENBLAS_NUM_THREADS'),
      len(os.listdir(f'/proc/{os.getpid()}/task')))
"""


@pytest.mark.unit
@pytest.mark.parametrize('given', [None, '2'])
def test_a_node_started_by_hand_gives_numpy_one_thread_unless_told_otherwise(given):
    env = {k: v for k, v in os.environ.items() if k != 'OPENBLAS_NUM_THREADS'}
    if given is not None:
        env['OPENBLAS_NUM_THREADS'] = given
    out = subprocess.run([sys.executable, '-c', BY_HAND_THREADS], env=env, check=True,
                         capture_output=True, text=True, timeout=60).stdout.split()
    assert out[0] == (given or '1')
    # The main thread and OpenBLAS's extra ones (it starts no more than there are cores).
    assert int(out[1]) == min(int(given or 1), os.cpu_count())
