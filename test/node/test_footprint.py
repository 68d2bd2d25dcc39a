"""
What a node process loads and runs with: imports, byte code, environment.

A follower process should carry rclpy, numpy, yaml and this package, not the modules that a
stray import drags in (``xml.sax.saxutils`` pulled ``urllib.request``, ``http.client`` and
``email``; ``hashlib`` loads OpenSSL; ``importlib.resources`` ``tempfile``): ~7 MB resident
in each of 100 processes (issue 22, item 5).
"""

import hashlib
import os
from pathlib import Path
import subprocess
import sys
import time
from types import SimpleNamespace

from mas_sync_ros import build
from mas_sync_ros.core.digest import sha256
import pytest

REPO = Path(__file__).resolve().parents[2]
#: Modules a follower process does not need at all.
UNWANTED = ('_hashlib', 'xml.sax', 'urllib.request', 'http.client', 'email', 'tempfile',
            'importlib.resources', 'scipy', 'matplotlib', 'pandas', 'mcap', 'rosbags',
            'foxglove')


@pytest.mark.node
@pytest.mark.parametrize('module', ['mas_sync_ros.nodes.follower',
                                    'mas_sync_ros.nodes.follower_group'])
def test_a_follower_process_imports_none_of_the_unwanted_modules(module):
    pytest.importorskip('rclpy')
    code = ('import sys, importlib; importlib.import_module(sys.argv[1]); '
            'print(" ".join(sorted(sys.modules)))')
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, '-c', code, module], capture_output=True, text=True,
                         env=env, check=True).stdout.split()
    loaded = [m for m in out if any(m == u or m.startswith(u + '.') for u in UNWANTED)]
    assert not loaded, f'{module} imports {loaded}'


#: Modules a node process loads only through rclpy's type support, numpy.random or the
#: console script, and never runs: rosidl_generator_py's code generator (lark, empy),
#: OpenSSL (through hashlib), importlib.metadata (email, zipfile).
RUNTIME_UNWANTED = ('rosidl_generator_py.generate_py_impl', 'lark', 'em', '_hashlib',
                    'importlib.metadata', 'email', 'zipfile')


def _unwanted(modules, unwanted=RUNTIME_UNWANTED):
    return [m for m in modules if any(m == u or m.startswith(u + '.') for u in unwanted)]


@pytest.mark.node
def test_what_a_node_process_loads_at_run_time_leaves_out_the_generator_and_openssl():
    # What run_node does first, then what a follower_group does while it starts: a node
    # (its publishers and services load type support) and random initial states.
    pytest.importorskip('rclpy')
    code = ('import sys\n'
            'from mas_sync_ros.nodes import common\n'
            'common.lean_imports()\n'
            'import rclpy\n'
            'from sensor_msgs.msg import JointState\n'
            'rclpy.init()\n'
            'node = rclpy.create_node("lean")\n'
            'node.create_publisher(JointState, "state", 1)\n'
            'from mas_sync_ros.core.scenario import load_scenario\n'
            'load_scenario("paper_manipulators_30").initial.follower_states(30, 1)\n'
            'import hashlib, hmac\n'
            'assert hmac.new(b"k", b"m", "sha256").digest() == hmac.digest(b"k", b"m", "sha256")\n'
            '# The refusals are lifted afterwards: an explicit import would work.\n'
            'assert all(sys.modules.get(m, 1) is not None for m in common.LEAN_REFUSED)\n'
            'print(" ".join(sorted(sys.modules)))\n'
            'node.destroy_node()\n'
            'rclpy.shutdown()\n')
    env = dict(os.environ, PYTHONPATH=str(REPO), ROS_DOMAIN_ID=str(os.getpid() % 90 + 5),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    modules = out.stdout.split()
    assert 'numpy.random' in modules and 'rosidl_generator_py' in modules  # did run
    assert not _unwanted(modules)


@pytest.mark.system
def test_the_installed_node_executables_do_not_import_importlib_metadata(prefix, tmp_path):
    # setuptools' console-script template finds its entry point through importlib.metadata;
    # the lean one imports the node module directly.  A bad scenario ends the follower with
    # status 2 once its node exists (type support loaded).
    from mas_sync_ros.dds import loopback_environment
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
import os
import mas_sync_ros.nodes  # noqa: F401
import numpy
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


class _SlowGraph:
    """A node stand-in whose graph queries take ``cost_s`` each; one extra writer on ``odd``."""

    def __init__(self, cost_s, odd):
        self.cost_s, self.odd, self.calls, self.callback = cost_s, odd, 0, None

    def create_timer(self, _period, callback, clock=None):
        self.callback = callback

    def count_publishers(self, topic):
        self.calls += 1
        time.sleep(self.cost_s)
        return 2 if topic == self.odd else 1

    def get_publishers_info_by_topic(self, topic):
        return [SimpleNamespace(node_namespace='/', node_name=n) for n in ('a', 'b')]

    def get_logger(self):
        return SimpleNamespace(error=lambda _text: None)

    def create_publisher(self, *_args, **_kwargs):
        # What the watch publishes its findings on (/foreign_writers).
        return SimpleNamespace(publish=lambda _msg: None)

    @property
    def context(self):
        return SimpleNamespace(ok=lambda: True)

    def get_fully_qualified_name(self):
        return '/stand_in'


@pytest.mark.node
def test_the_periodic_writer_check_holds_the_executor_briefly_and_covers_every_topic():
    # 1000 agents: the clock watches 1003 topics and one graph query took ~1 ms; a check of
    # every topic at every period held its executor for about a second.
    pytest.importorskip('rclpy')
    from mas_sync_ros.nodes import common
    topics = [f'/agent_{i}/state' for i in range(200)]
    node = _SlowGraph(0.002, odd=topics[-1])
    watch = common.WriterWatch(node, dict.fromkeys(topics, 1))
    rounds = 0
    while not watch.foreign:
        before = node.calls
        node.callback()
        # Each query takes at least cost_s: at most budget / cost_s + 1 of them per period.
        assert 1 <= node.calls - before <= common.WRITER_WATCH_BUDGET_S / node.cost_s + 1
        rounds += 1
        assert rounds < 100, 'the extra writer was never seen'
    # Every topic once before the last one (the round may go on into the next within its
    # budget).
    assert list(watch.foreign) == [topics[-1]]
    assert len(topics) <= node.calls <= len(topics) + common.WRITER_WATCH_BUDGET_S / node.cost_s
    assert rounds > 1
    # A few topics: all of them at every period, as before.
    few = _SlowGraph(0.0, odd='/b')
    watch = common.WriterWatch(few, {'/a': 1, '/b': 1, '/c': 1})
    few.callback()
    assert few.calls == 3 and list(watch.foreign) == ['/b']
