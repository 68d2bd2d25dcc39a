"""
What a node process loads and runs with: imports, byte code, environment.

A follower process should carry rclpy, numpy, yaml and this package, not the modules that a
stray import drags in (``xml.sax.saxutils`` pulled ``urllib.request``, ``http.client`` and
``email``; ``hashlib`` loads OpenSSL; ``importlib.resources`` ``tempfile``): ~7 MB resident
in each of 100 processes (issue 22, item 5).
"""

import os
from pathlib import Path
import subprocess
import sys
import time
from types import SimpleNamespace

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
            'from mas_sync_ros.nodes import lifecycle\n'
            'lifecycle.lean_imports()\n'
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
            'assert all(sys.modules.get(m, 1) is not None for m in lifecycle.LEAN_REFUSED)\n'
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
    from mas_sync_ros.nodes import writers
    topics = [f'/agent_{i}/state' for i in range(200)]
    node = _SlowGraph(0.002, odd=topics[-1])
    watch = writers.WriterWatch(node, dict.fromkeys(topics, 1))
    rounds = 0
    while not watch.foreign:
        before = node.calls
        node.callback()
        # Each query takes at least cost_s: at most budget / cost_s + 1 of them per period.
        assert 1 <= node.calls - before <= writers.WRITER_WATCH_BUDGET_S / node.cost_s + 1
        rounds += 1
        assert rounds < 100, 'the extra writer was never seen'
    # Every topic once before the last one (the round may go on into the next within its
    # budget).
    assert list(watch.foreign) == [topics[-1]]
    assert len(topics) <= node.calls <= len(topics) + writers.WRITER_WATCH_BUDGET_S / node.cost_s
    assert rounds > 1
    # A few topics: all of them at every period, as before.
    few = _SlowGraph(0.0, odd='/b')
    watch = writers.WriterWatch(few, {'/a': 1, '/b': 1, '/c': 1})
    few.callback()
    assert few.calls == 3 and list(watch.foreign) == ['/b']
