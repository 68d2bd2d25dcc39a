"""
An intruder that copies the wire of a counterexample_3 run, then forges and replays (issue 30).

``python copier.py [--after-tick K]``: it reads the run's messages as any process on the
domain can, and takes from them what a run id check trusts: the run id (the frame prefix of
agent 2's samples, their MAC suffix too when there is one, copied verbatim), the clock's
tag (``/clock``'s nanoseconds beyond the tick) and, in a keyed run, a genuine ``/clock/auth``
tick.  From the first tick ``k >= K`` it hears, for every tick it writes:

- ``/agent_02/state``: agent 2's ticks ``k`` and ``k + 1``, state + 5 of its last genuine
  sample, announced reachable (hops 0, fresh stamp), under the copied frame;
- ``/links``: every link up, effective at ``k``, under the copied frame;
- ``/clock``: a far-future tick (t = 1e6 s) with the run's tag; ``/clock/auth``: the last
  genuine companion tick with its stamp moved 1000 ticks ahead;
- replays: agent 2's genuine sample of 50 ticks before, unchanged, and its genuine sample of
  tick ``k`` with the tick field rewritten to ``k + 1`` (the bytes otherwise its own).

It prints one line when it starts writing and counts what it wrote at the end.
"""

import argparse
import struct

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros.cdr import peek_header
from mas_sync_ros.ros.codec import SampleCodec
from mas_sync_ros.ros.headers import NANOSECONDS_PER_SECOND, to_time
from mas_sync_ros.ros.messages import links_to_msg, sample_to_msg
from mas_sync_ros.ros.topics import (CLOCK_QOS, CLOCK_READER_QOS, LINKS_QOS, STATE_QOS,
                                     STATE_READER_QOS, TOPIC_CLOCK, TOPIC_CLOCK_AUTH,
                                     TOPIC_LINKS)
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

TOPIC = '/agent_02/state'
#: How old the replayed genuine sample is, [ticks].
REPLAY_LAG_TICKS = 50
#: How far ahead the altered companion tick is moved, [ticks].
FUTURE_TICKS = 1000


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('--after-tick', type=int, default=0)
    args = parser.parse_args()
    sc = load_scenario('counterexample_3', ['mode=sampled'])
    h = sc.simulation.control_period
    h_ns = int(round(h * NANOSECONDS_PER_SECOND))
    labels = sc.plant.state_labels
    codec = SampleCodec(labels)
    rclpy.init()
    node = Node('copier')
    wire = {'frame': None, 'links_frame': None, 'tag': None, 'auth': None, 'x': None}
    genuine = {}  # tick -> agent 2's genuine message bytes
    pubs = {}
    sent = {'forged': 0, 'replayed': 0}

    mine = set()  # what it wrote itself (its reader hears its own writer too)

    def publish(topic, raw):
        mine.add(raw)
        pubs[topic].publish(raw)

    def on_sample(raw):
        if bytes(raw) in mine:
            return
        try:
            decoded = codec.decode(raw)
        except ValueError:
            return
        if decoded.frame.split('#')[0].endswith('agent_2'):
            wire['frame'] = decoded.frame  # verbatim, MAC suffix and all
            wire['x'] = decoded.sample.x
            genuine[decoded.sample.tick] = bytes(raw)
            for old in [t for t in genuine if t < decoded.sample.tick - 2 * REPLAY_LAG_TICKS]:
                del genuine[old]

    def on_links(raw):
        if wire['links_frame'] is None:
            wire['links_frame'] = peek_header(raw)[1]

    def on_auth(raw):
        wire['auth'] = bytes(raw)

    def forge(k):
        if 'state' not in pubs:
            pubs['state'] = node.create_publisher(JointState, TOPIC, STATE_QOS)
            pubs['links'] = node.create_publisher(JointState, TOPIC_LINKS, LINKS_QOS)
            pubs['clock'] = node.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
            pubs['auth'] = node.create_publisher(Header, TOPIC_CLOCK_AUTH, CLOCK_QOS)
            print(f'rogue: heard tick {k}, writing (run frame {wire["frame"]!r}, clock tag '
                  f'{wire["tag"]} ns, companion {"seen" if wire["auth"] else "none"})',
                  flush=True)
        x = np.asarray(wire['x'], dtype=float) + 5.0
        for tick in (k, k + 1):
            msg = sample_to_msg(wire['frame'], Sample(tick=tick, x=x, stamp=tick * h, hops=0),
                                tick * h, labels, gain=1.0)
            publish('state', serialize_message(msg))
        live = [True] * sc.topology.n_arcs
        msg = links_to_msg(sc.link_schedule(1, 1.0), live, k * h)
        msg.header.frame_id = wire['links_frame']
        pubs['links'].publish(msg)
        far = to_time(1e6)
        far.nanosec += wire['tag'] or 0
        pubs['clock'].publish(Clock(clock=far))
        sent['forged'] += 4
        if wire['auth'] is not None:
            raw = bytearray(wire['auth'])
            sec, nanosec = struct.unpack_from('<iI', raw, 4)
            ns = sec * NANOSECONDS_PER_SECOND + nanosec + FUTURE_TICKS * h_ns
            struct.pack_into('<iI', raw, 4, *divmod(ns, NANOSECONDS_PER_SECOND))
            pubs['auth'].publish(bytes(raw))
            sent['forged'] += 1
        old = genuine.get(k - REPLAY_LAG_TICKS)
        if old is not None:
            publish('state', old)
            sent['replayed'] += 1
        now = genuine.get(k)
        if now is not None:
            # The tick field is the fourth extra value, 5 doubles before the two counts.
            at = len(now) - 8 - 2 * 8
            moved = now[:at] + struct.pack('<d', float(k + 1)) + now[at + 8:]
            assert struct.unpack_from('<d', now, at)[0] == float(k)
            publish('state', moved)
            sent['replayed'] += 1

    def on_clock(msg):
        ns = msg.clock.sec * NANOSECONDS_PER_SECOND + msg.clock.nanosec
        k = (ns + h_ns // 2) // h_ns
        if k > 10 ** 6 // 2:
            return  # its own far-future tick
        wire['tag'] = ns - k * h_ns
        ready = wire['frame'] is not None and wire['links_frame'] is not None
        if k >= args.after_tick and ready and k > wire.get('tick', -1):
            wire['tick'] = k
            forge(k)

    node.create_subscription(JointState, TOPIC, on_sample, STATE_READER_QOS, raw=True)
    node.create_subscription(JointState, TOPIC_LINKS, on_links, LINKS_QOS, raw=True)
    node.create_subscription(Header, TOPIC_CLOCK_AUTH, on_auth, CLOCK_READER_QOS, raw=True)
    node.create_subscription(Clock, TOPIC_CLOCK, on_clock, CLOCK_READER_QOS)
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        print(f'rogue: wrote {sent["forged"]} forged and {sent["replayed"]} replayed messages',
              flush=True)


if __name__ == '__main__':
    main()
