"""The installed node executables: the lean console-script template imports no metadata."""

import os
import subprocess

from mas_sync_ros.spawner import build
import pytest


def _unwanted(modules, unwanted):
    return [m for m in modules if any(m == u or m.startswith(u + '.') for u in unwanted)]


@pytest.mark.system
def test_the_installed_node_executables_do_not_import_importlib_metadata(prefix, tmp_path):
    # setuptools' console-script template finds its entry point through importlib.metadata;
    # the lean one imports the node module directly.  A bad scenario ends the follower with
    # status 2 once its node exists (type support loaded).
    from mas_sync_ros.ros.dds import loopback_environment
    env = build.package_environment(prefix, loopback_environment(
        os.getpid() % 90 + 5, tmp_path / 'dds', dict(os.environ, PYTHONPROFILEIMPORTTIME='1')))
    for node in ('follower', 'follower_group'):
        proc = subprocess.run([str(build.executable(prefix, node)), '--ros-args', '-p',
                               'scenario:=no_such_scenario'], capture_output=True, text=True,
                              env=env, timeout=60)
        assert proc.returncode == 2, proc.stderr[-2000:]
        imported = [line.rpartition('|')[2].strip() for line in proc.stderr.splitlines()
                    if line.startswith('import time:')]
        assert 'rclpy' in imported and 'rosidl_generator_py' in imported, node
        # (-X importtime lists a refused import too: the generator's and OpenSSL's are
        # checked by their importers above.)
        assert not _unwanted(imported, ('importlib.metadata', 'email', 'zipfile', 'lark',
                                        'em')), node
