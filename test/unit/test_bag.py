"""Recording a bag, and recovering it after the recorder was killed."""

import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.unit

pytest.importorskip('rosbags')
pytest.importorskip('mcap')

JS = 'sensor_msgs/msg/JointState'

# A recorder that writes 300 messages, flushes, writes 50 more and is SIGKILLed.
KILLED_RECORDER = """
from mas_sync_ros.ros.bag import BagRecorder
import os, sys
from pathlib import Path
from types import SimpleNamespace as NS
bag = BagRecorder(Path(sys.argv[1]))
def msg(k):
    return NS(header=NS(stamp=NS(sec=k, nanosec=5), frame_id='agent_1'),
              name=['q1', 'tick'], position=[0.5 * k, float(k)], velocity=[], effort=[])
for k in range(300):
    bag.write('/agent_01/state', 'sensor_msgs/msg/JointState', msg(k), k * 10**9)
    if k % 100 == 99:
        bag.write('/monitor/unreachable', 'std_msgs/msg/UInt32', NS(data=k), k * 10**9)
assert bag.flush()
for k in range(300, 350):
    bag.write('/agent_01/state', 'sensor_msgs/msg/JointState', msg(k), k * 10**9)
os.kill(os.getpid(), 9)
"""


def test_a_killed_recorder_loses_only_what_it_had_not_flushed(tmp_path):
    bag = tmp_path / 'bag'
    proc = subprocess.run([sys.executable, '-c', KILLED_RECORDER, str(bag)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == -9, proc.stderr
    assert not (bag / 'metadata.yaml').exists()  # unfinished: no reader opens it as it is
    out = tmp_path / 'recovered'
    cli = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'bag-recover', str(bag),
                          '--out', str(out)], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    assert 'recovered 303 messages on 2 topics' in cli.stdout
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {'/agent_01/state': 300, '/monitor/unreachable': 3}
        conn = next(c for c in reader.connections if c.topic == '/agent_01/state')
        got = [(ts, reader.deserialize(raw, conn.msgtype))
               for _, ts, raw in reader.messages(connections=[conn])]
    assert [ts for ts, _ in got] == [k * 10**9 for k in range(300)]
    np.testing.assert_array_equal([m.position[1] for _, m in got], np.arange(300))
    assert got[7][1].header.frame_id == 'agent_1' and got[7][1].header.stamp.nanosec == 5
    # A second recovery into the same place is refused, not overwritten.
    again = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'bag-recover', str(bag),
                            '--out', str(out)], capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and 'exists already' in again.stderr


def test_recover_refuses_what_is_not_a_bag(tmp_path):
    from mas_sync_ros.ros.bag import recover
    with pytest.raises(ValueError, match='no .mcap file'):
        recover(tmp_path, tmp_path / 'out')
    (tmp_path / 'x.mcap').write_bytes(b'not an mcap file')
    with pytest.raises(ValueError, match='not an MCAP file'):
        recover(tmp_path, tmp_path / 'out')


def test_a_file_cut_anywhere_yields_the_flushed_messages_and_no_torn_one(tmp_path):
    from types import SimpleNamespace as NS

    from mas_sync_ros.ros.bag import BagRecorder, read_unfinished_mcap
    bag = BagRecorder(tmp_path / 'bag')
    for k in range(1000):
        msg = NS(header=NS(stamp=NS(sec=k, nanosec=0), frame_id='agent_1'), name=['q1'],
                 position=[0.5 * k], velocity=[], effort=[])
        bag.write('/agent_01/state', 'sensor_msgs/msg/JointState', msg, k)
        if k % 250 == 249:
            assert bag.flush()
    buf = next((tmp_path / 'bag').glob('*.mcap')).read_bytes()
    cut = tmp_path / 'cut.mcap'
    found = set()
    for end in range(0, len(buf) + 1, 331):
        cut.write_bytes(buf[:end])
        channels, messages = read_unfinished_mcap(cut)
        # Whole chunks only, in order, each message intact.
        assert [stamp for _, stamp, _ in messages] == list(range(len(messages)))
        assert all(len(data) == len(messages[0][2]) for _, _, data in messages)
        found.add(len(messages))
        if messages:
            assert channels == {messages[0][0]: ('/agent_01/state',
                                                 'sensor_msgs/msg/JointState')}
    assert found == {0, 250, 500, 750, 1000}
    bag.close()


def _joint_state(k):
    from types import SimpleNamespace as NS
    return NS(header=NS(stamp=NS(sec=k, nanosec=0), frame_id='agent_2'), name=['q1'],
              position=[0.25 * k], velocity=[1.0], effort=[])


def test_a_closed_bag_reads_back_with_rosbags_and_with_mcap(tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from mas_sync_ros.ros.bag import BagRecorder
    bag = BagRecorder(tmp_path / 'bag')
    for k in range(40):
        bag.write('/agent_02/state', 'sensor_msgs/msg/JointState', _joint_state(k), k * 10**8)
        if k % 10 == 9:
            bag.write('/monitor/unreachable', 'std_msgs/msg/UInt32',
                      type('U', (), {'data': k})(), k * 10**8)
            bag.flush()
    raw = bytes(bag._typestore.serialize_cdr(bag._convert(_joint_state(99), JS), JS))
    bag.write_raw('/agent_03/state', JS, raw, 41 * 10**8)
    with pytest.raises(ValueError, match='recorded as'):
        bag.write_raw('/agent_03/state', 'std_msgs/msg/UInt32', b'', 0)
    bag.close()
    assert (tmp_path / 'bag' / 'metadata.yaml').exists()
    with AnyReader([tmp_path / 'bag']) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {'/agent_02/state': 40, '/monitor/unreachable': 4,
                          '/agent_03/state': 1}
        assert reader.duration == 41 * 10**8 + 1
        conn = next(c for c in reader.connections if c.topic == '/agent_02/state')
        got = [(ts, reader.deserialize(data, conn.msgtype))
               for _, ts, data in reader.messages(connections=[conn])]
    assert [ts for ts, _ in got] == [k * 10**8 for k in range(40)]
    assert [m.position[0] for _, m in got] == [0.25 * k for k in range(40)]
    assert got[3][1].header.frame_id == 'agent_2' and list(got[3][1].name) == ['q1']
    # The mcap library's indexed reader: rosbag2's profile, schemas and channels, a summary.
    with open(next((tmp_path / 'bag').glob('*.mcap')), 'rb') as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        assert summary.statistics.message_count == 45 and len(summary.chunk_indexes) == 5
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            JS: 'ros2msg', 'std_msgs/msg/UInt32': 'ros2msg'}
        assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
        assert b'float64[] position' in next(s.data for s in summary.schemas.values()
                                             if s.name == JS)
        last = list(reader.iter_messages(topics=['/agent_03/state']))
        assert len(last) == 1 and last[0][2].data == raw and last[0][2].log_time == 41 * 10**8
        assert [m.name for m in reader.iter_metadata()] == ['rosbag2']


# Writes PER_FLUSH messages, flushes, reports how many are on file, forever (until killed).
FLUSHING_RECORDER = """
from mas_sync_ros.ros.bag import BagRecorder
from pathlib import Path
import sys
from types import SimpleNamespace as NS
bag = BagRecorder(Path(sys.argv[1]))
per_flush = int(sys.argv[2])
k = 0
while True:
    for _ in range(per_flush):
        msg = NS(header=NS(stamp=NS(sec=k, nanosec=0), frame_id='agent_1'), name=['q1'],
                 position=[float(k)], velocity=[], effort=[])
        bag.write('/agent_01/state', 'sensor_msgs/msg/JointState', msg, k)
        k += 1
    print(bag.flush(), flush=True)
"""
PER_FLUSH = 400


@pytest.mark.parametrize('after_flushes', [1, 3, 7])
def test_a_recorder_killed_at_any_moment_loses_only_its_unflushed_tail(tmp_path,
                                                                       after_flushes):
    """SIGKILL from outside, mid-write: every flushed message is kept, nothing torn."""
    import random
    import signal
    import time

    from mas_sync_ros.ros.bag import read_unfinished_mcap
    bag = tmp_path / 'bag'
    proc = subprocess.Popen([sys.executable, '-c', FLUSHING_RECORDER, str(bag),
                             str(PER_FLUSH)], stdout=subprocess.PIPE, text=True)
    try:
        for _ in range(after_flushes):
            flushed = int(proc.stdout.readline())
        time.sleep(random.uniform(0.0, 0.05))  # somewhere in the writes that follow
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert flushed == after_flushes * PER_FLUSH
    channels, messages = read_unfinished_mcap(next(bag.glob('*.mcap')))
    stamps = [stamp for _, stamp, _ in messages]
    # Every message of the last reported flush, and whole flushes only (those that finished
    # before the kill): the loss is the unflushed tail, less than PER_FLUSH messages here.
    assert len(stamps) >= flushed and len(stamps) % PER_FLUSH == 0
    assert stamps == list(range(len(stamps)))
    out = tmp_path / 'recovered'
    cli = subprocess.run([sys.executable, '-m', 'mas_sync_ros.tool', 'bag-recover', str(bag),
                          '--out', str(out)], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0, cli.stderr
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:
        assert [c.msgcount for c in reader.connections] == [len(stamps)]
        conn = reader.connections[0]
        positions = [reader.deserialize(raw, conn.msgtype).position[0]
                     for _, _, raw in reader.messages(connections=[conn])]
    np.testing.assert_array_equal(positions, np.arange(len(stamps)))
