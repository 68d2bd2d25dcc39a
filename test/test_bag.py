"""Recording a bag, and recovering it after the recorder was killed."""

import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.unit

pytest.importorskip('rosbags')

# A recorder that writes 300 messages, flushes, writes 50 more and is SIGKILLed.
KILLED_RECORDER = """
import os, sys
from pathlib import Path
from types import SimpleNamespace as NS
from mas_sync_ros.ros.bag import BagRecorder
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
    cli = subprocess.run([sys.executable, '-m', 'mas_sync_ros.cli', 'bag-recover', str(bag),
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
    again = subprocess.run([sys.executable, '-m', 'mas_sync_ros.cli', 'bag-recover', str(bag),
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
