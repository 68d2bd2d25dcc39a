"""
Peers a run did not start, each against a real run (issue 12).

A second run on the same domain, a forged clock, malformed and out-of-range messages on
every topic, a hung fault injector.
"""

import json
import os
from pathlib import Path
import sys
import time

from mas_sync_ros.core import codes
from mas_sync_ros.ros.dds import loopback_environment
from mas_sync_ros.spawner import build, plan, supervise
import pytest
from support import runs

pytestmark = [pytest.mark.system, pytest.mark.slow]

FORGED_CLOCK = """
from mas_sync_ros.ros.headers import to_time
from mas_sync_ros.ros.topics import CLOCK_QOS
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
rclpy.init()
node = Node('forger')
pub = node.create_publisher(Clock, '/clock', CLOCK_QOS)
while rclpy.ok():
    msg = Clock()
    msg.clock = to_time(1e6)  # far beyond any horizon
    pub.publish(msg)
    rclpy.spin_once(node, timeout_sec=0.2)
"""


def test_a_forged_clock_changes_nothing_and_the_run_says_degraded(prefix, tmp_path):
    out = tmp_path / 'run'
    # Long enough that the graph shows the forger (discovery, then a 2 s watch period); mid-run,
    # a stray node publishes a clock far beyond the horizon.
    code = runs.run_with_intruder(prefix, tmp_path, out, runs.domain(21), 30.0, 'forger',
                                  FORGED_CLOCK, timeout_s=180)
    summary = json.loads((out / 'summary.json').read_text())
    # Neither the leader nor a follower followed the jump: the run equals the simulation.
    runs.assert_matches_simulator(out, runs.simulated('counterexample_3', 1, ['horizon=30']))
    # And it says that something else wrote on its clock.
    assert code == codes.EXIT_DEGRADED
    assert '/clock' in summary['foreign_writers']
    assert any(r.startswith('foreign_writers') for r in summary['degraded_reasons'])


def test_a_clock_refuses_to_start_beside_a_foreign_clock(prefix, tmp_path):
    out = tmp_path / 'run'
    domain = runs.domain(23)
    env = build.package_environment(prefix, loopback_environment(domain, out / 'dds'))
    group = supervise.ProcessGroup(tmp_path / 'forger_logs')
    with group:
        group.start('forger', [sys.executable, '-c', FORGED_CLOCK], env)
        code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, out, domain,
                                            duration=120, horizon=3.0))
    assert code == 1
    log = (out / 'logs' / 'clock.log').read_text()
    assert 'refusing to start' in log and '/forger' in log


def test_a_second_run_on_the_same_domain_is_refused(prefix, tmp_path):
    domain = runs.domain(22)
    first, second = tmp_path / 'first', tmp_path / 'second'
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('first', runs.spawn_argv(prefix, first, domain, 40.0), dict(os.environ))
        runs.wait_under_way(first)
        code = supervise.run(plan.RunConfig(prefix, 'counterexample_3', 3, second, domain,
                                            duration=60, horizon=3.0))
        first_code = run.wait(timeout=180)
    clock_log = (second / 'logs' / 'clock.log').read_text()
    assert code == 1
    assert 'refusing to start' in clock_log and 'ROS_DOMAIN_ID' in clock_log
    # The first run was disturbed (it heard the second one's writers) and says so.
    summary = json.loads((first / 'summary.json').read_text())
    assert first_code == codes.EXIT_DEGRADED
    assert summary['foreign_writers']


#: How long the follower stays stopped after the clock has given up on it (its
#: ``tick_timeout``, 3 s), [s].  Each later tick can still cost its neighbours a
#: ``sample_timeout`` (1 s) while they wait for its sample, and it skips rather than replays
#: only once the clock is more than ``CATCH_UP_TICKS`` (2) ticks ahead: 3 ticks at 1 s each.
#: (A fixed 4 s stop in all left the clock 2 ticks on in one CI run: it replayed them.)
STOPPED_AFTER_SKIP_S = 3 * 1.0
#: Long enough that the run cannot end while the follower is stopped (it did at 30 s, with
#: a 10 s stop in all: 3000 ticks took 6.5 s once the clock went on without it).
STOPPED_RUN_HORIZON_S = 60.0


def test_a_stopped_follower_rejoins_at_the_clocks_tick(prefix, tmp_path):
    """SIGSTOP one follower, then SIGCONT: it skips ahead and the run reaches its end."""
    import signal
    out = tmp_path / 'run'
    domain = runs.domain(24)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', runs.spawn_argv(prefix, out, domain, STOPPED_RUN_HORIZON_S),
                          dict(os.environ))
        runs.wait_under_way(out)
        pid = _follower_pid(out / 'logs', 2)
        os.kill(pid, signal.SIGSTOP)
        try:
            runs.wait_for_line(out / 'logs' / 'clock.log', 'no sample from [2]', timeout_s=60.0)
            time.sleep(STOPPED_AFTER_SKIP_S)
        finally:
            os.kill(pid, signal.SIGCONT)
        code = run.wait(timeout=240)
    ticks = round(STOPPED_RUN_HORIZON_S / 0.01)
    stats = json.loads((out / 'agents' / 'agent_02.json').read_text())
    assert stats['tick'] == ticks  # it reached the horizon: it caught up
    assert stats['skipped_ticks'] > 0  # by skipping the ticks it missed, not replaying them
    summary = json.loads((out / 'summary.json').read_text())
    assert code == codes.EXIT_DEGRADED and summary['missing_records'][1] > 0
    assert summary['missing_records'][0] == summary['missing_records'][2] == 0
    # Agent 2 reported again after its stop, until the end.
    assert summary['simulated_s'] == STOPPED_RUN_HORIZON_S


def _follower_pid(log_dir, agent):
    """PID of a follower process of a run whose spawner logs to ``log_dir`` (from /proc)."""
    return _node_pid(log_dir.parent, 'follower', f'agent_id:={agent}')


#: Malformed and out-of-range messages on every topic of a counterexample_3 run, over and over.
HOSTILE = """
from mas_sync_ros.core.plants import manipulator
from mas_sync_ros.ros.headers import to_time
from mas_sync_ros.ros.messages import EXTRA_FIELDS
from mas_sync_ros.ros.topics import CLOCK_QOS, LINKS_QOS, READY_QOS, STATE_QOS, TICK_DONE_QOS
import math, rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String, UInt32
rclpy.init()
node = Node('hostile')
labels = list(manipulator().state_labels)
names = labels + list(EXTRA_FIELDS)
arcs = ['0->1', '2->1', '0->2', '3->2', '0->3', '1->3']
samples = {f'/agent_0{i}/{kind}': f'agent_{i}' for i in (1, 2, 3) for kind in ('state', 'record')}
samples['/leader/state'] = 'leader'
pubs = {topic: node.create_publisher(JointState, topic, STATE_QOS) for topic in samples}
clock = node.create_publisher(Clock, '/clock', CLOCK_QOS)
links = node.create_publisher(JointState, '/links', LINKS_QOS)
ready = node.create_publisher(String, '/ready', READY_QOS)
done = node.create_publisher(Header, '/tick_done', TICK_DONE_QOS)
mon_agents = node.create_publisher(JointState, '/monitor/agents', STATE_QOS)
mon_unreachable = node.create_publisher(UInt32, '/monitor/unreachable', STATE_QOS)
X = [0.1, 0.2, 0.3, 0.4]
#: (state, stamp, hops, gain, tick, late): each bad in one way.
BAD = [
    ([float('nan')] * 4, 0.0, 0, 1.0, 10, 0),           # non-finite state
    ([1e308] * 4, 0.0, 0, 1.0, 10, 0),                  # a magnitude no state has
    (X, 0.0, 10 ** 6, 1.0, 10, 0),                      # hop count far beyond N
    (X, 0.0, -5, 1.0, 10, 0),                           # hop count below -1
    (X, 0.0, 2.5, 1.0, 10, 0),                          # hop count not an integer
    (X, 0.0, 0, 1.0, 2.0 ** 60, 0),                     # tick beyond any horizon (int64)
    (X, 0.0, 0, 1.0, -3, 0),                            # negative tick
    (X, 0.0, 0, 1.0, 10.5, 0),                          # tick not an integer
    (X, 1e6, 0, 1.0, 10, 0),                            # announcement stamp in the future
    (X, 0.0, 0, 1.0, 10, -1),                           # negative late count
]
def sample(frame, state, stamp, hops, gain, tick, late, cut=0, name=None):
    msg = JointState()
    msg.header.stamp = to_time(0.1)
    msg.header.frame_id = frame
    msg.name = (name or names)[cut:]
    msg.position = [float(v) for v in (*state, stamp, hops, gain, tick, late)][cut:]
    return msg
while rclpy.ok():
    for topic, frame in samples.items():
        for bad in BAD:
            pubs[topic].publish(sample(frame, *bad))
        pubs[topic].publish(sample(frame, X, 0.0, 0, 1.0, 10, 0, cut=1))        # too short
        pubs[topic].publish(sample(frame, X, 0.0, 0, 1.0, 10, 0,
                                   name=['a', 'b', 'c', 'd'] + names[4:]))        # names
    for t in (-3.0, 1e4):                                       # outside the run
        msg = Clock()
        msg.clock = to_time(t) if t > 0 else to_time(0.0)
        if t < 0:
            msg.clock.sec = -3
        clock.publish(msg)
    for position, arc_names, sec in (([float('nan')] * 6, arcs, 1),     # NaN is not "down"
                                     ([7.0] * 6, arcs, 1),              # neither up nor down
                                     ([1.0] * 6, arcs, -5),             # before the run
                                     ([1.0] * 5, arcs[:5], 1),          # too short
                                     ([1.0] * 6, arcs[::-1], 1)):       # another topology
        msg = JointState()
        msg.header.stamp.sec = sec
        msg.header.frame_id = 'links'
        msg.name = arc_names
        msg.position = position
        links.publish(msg)
    ready.publish(String(data='/agent_01/follower'))
    for frame, sec in (('garbage', 1), ('0', 1), ('1,1', 1), ('99', 1), ('3,,4', 1),
                       ('1', -1), ('2', 10 ** 6), ('1,2,3', 10 ** 6)):
        msg = Header(frame_id=frame)                            # completions nobody made
        msg.stamp.sec = sec
        done.publish(msg)
    mon_agents.publish(JointState(name=['agent_1'], position=[float('nan')]))
    mon_unreachable.publish(UInt32(data=99))
    rclpy.spin_once(node, timeout_sec=0.2)
"""


def test_malformed_and_out_of_range_samples_on_every_topic_change_nothing(
        prefix, tmp_path):
    out = tmp_path / 'run'
    # 100 s of sim time: a 3-agent lockstep run goes at up to ~1000 ticks/s here, and the
    # intruder, started once the run is under way, must be heard before its end.
    code = runs.run_with_intruder(prefix, tmp_path, out, runs.domain(25), 100.0, 'hostile',
                                  HOSTILE, timeout_s=240)
    # Every sample was refused: the agents' results are the simulation's.
    runs.assert_matches_simulator(out, runs.simulated('counterexample_3', 1, ['horizon=100']))
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['simulated_s'] == 100.0 and summary['missing_records'] == [0, 0, 0]
    # And the run says that foreign writers were on its topics.
    assert code == codes.EXIT_DEGRADED
    assert {'/clock', '/links', '/leader/state', *[f'/agent_0{i}/{kind}' for i in (1, 2, 3)
                                                   for kind in ('state', 'record')]} \
        <= set(summary['foreign_writers'])
    assert summary['rejected_messages'] > 0  # the monitor refused its share
    for i in (1, 2, 3):  # each agent refused what came on the topics it reads
        stats = json.loads((out / 'agents' / f'agent_{i:02d}.json').read_text())
        assert stats['tick'] == 10000 and sum(stats['rejected'].values()) > 0, stats
        assert not stats['diverged'] and stats['late_ticks'] == 0


def test_a_hung_injector_leaves_the_results_untouched_or_the_run_degraded(
        prefix, tmp_path):
    """SIGSTOP the fault injector for 4 s mid-run, then SIGCONT (issue 12, item 6)."""
    import signal
    out = tmp_path / 'run'
    domain = runs.domain(26)
    group = supervise.ProcessGroup(tmp_path / 'logs')
    with group:
        run = group.start('run', runs.spawn_argv(prefix, out, domain, 30.0), dict(os.environ))
        runs.wait_under_way(out)
        pid = _node_pid(out, 'fault_injector')
        os.kill(pid, signal.SIGSTOP)
        time.sleep(4.0)
        os.kill(pid, signal.SIGCONT)
        code = run.wait(timeout=240)
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['simulated_s'] == 30.0  # the run went on to its end
    try:
        runs.assert_matches_simulator(out, runs.simulated('counterexample_3', 1, ['horizon=30']))
        untouched = True
    except AssertionError:
        untouched = False
    print(f'hung injector: exit {code}, results untouched: {untouched}, '
          f'links_silent_s {summary.get("links_silent_s")}, {summary["degraded_reasons"]}')
    if not untouched:  # the followers used frozen links: the run must say so
        assert code == codes.EXIT_DEGRADED, summary['degraded_reasons']
        assert any(r.startswith('links_silent') for r in summary['degraded_reasons'])
    else:
        assert code in (codes.EXIT_OK, codes.EXIT_DEGRADED)


def _node_pid(run_dir, executable, *args):
    """PID of a run's node process started from ``executable`` with ``args`` (from /proc)."""
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if any(a.endswith(f'/{executable}'.encode()) for a in argv) and \
                all(arg.encode() in argv for arg in (f'run_dir:={run_dir}', *args)):
            return int(proc.name)
    raise AssertionError(f'no {executable} {" ".join(args)} of {run_dir}')
