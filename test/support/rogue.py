"""
A writer the run did not start, on one topic of a counterexample_3 run (issue 21).

``python rogue.py TOPIC [--flood RATE] [--run-id ID] [--after-tick K]``: it follows the run's
``/clock`` and, from the first tick ``k >= K`` it hears, creates its writer (it appears mid-run,
from a participant the run may already know) and for each tick writes what would change the
run if it were taken:

- ``/links``: every link up, effective at ``k``;
- ``/clock``: tick ``k + 1`` at once (the lockstep barrier skipped), and t = 1e6 s;
- ``/leader/state``: the leader's tick ``k + 1`` moved by 5;
- ``/agent_NN/state``: agent NN's ticks ``k`` and ``k + 1`` moved by 5, announced reachable;
- ``/tick_done``: every agent's completion of tick ``k + 1``;
- ``/ready``: a follower's name (once a tick).

``--flood RATE``: instead, RATE messages per second of forged samples on the topic (an
agent's or the leader's state).  ``--run-id``: the run id the forgeries carry (a peer that
copied it from the wire; default none, a writer of another run or a stray tool).
"""

import argparse
import time

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros.cdr import encode_tick_done
from mas_sync_ros.ros.codec import LinkStateCodec, SampleCodec
from mas_sync_ros.ros.headers import agent_id_of, LEADER_FRAME, to_time
from mas_sync_ros.ros.topics import (CLOCK_QOS, CLOCK_READER_QOS, LINKS_QOS, READY_QOS, STATE_QOS,
                                     TICK_DONE_QOS, TOPIC_CLOCK)
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String

#: Seconds between two bursts of a flood.
FLOOD_PERIOD_S = 0.01


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument('topic')
    parser.add_argument('--flood', type=float, default=0.0)
    parser.add_argument('--run-id', default='')
    parser.add_argument('--after-tick', type=int, default=0)
    args = parser.parse_args()
    sc = load_scenario('counterexample_3', ['mode=sampled'])
    h = sc.simulation.control_period
    n = sc.plant.n
    samples = SampleCodec(sc.plant.state_labels)
    tag = (args.run_id + '/') if args.run_id else ''
    rclpy.init()
    node = Node('rogue')
    topic = args.topic
    heard = {'tick': -1}
    forged_ticks = set()

    def appear():
        """Create the writer and return what forges tick ``k``'s messages."""
        if topic == '/links':
            pub = node.create_publisher(JointState, topic, LINKS_QOS)
            codec = (LinkStateCodec(sc.topology.arcs, args.run_id) if args.run_id
                     else LinkStateCodec(sc.topology.arcs))
            all_up = [True] * sc.topology.n_arcs

            def forge(k):
                pub.publish(codec.encode(all_up, k * h))
        elif topic == TOPIC_CLOCK:
            pub = node.create_publisher(Clock, topic, CLOCK_QOS)

            def forge(k):
                forged_ticks.add(k + 1)
                pub.publish(Clock(clock=to_time((k + 1) * h)))
                pub.publish(Clock(clock=to_time(1e6)))
        elif topic == '/tick_done':
            pub = node.create_publisher(Header, topic, TICK_DONE_QOS)
            frame = tag + ','.join(str(a) for a in range(1, sc.n_agents + 1))

            def forge(k):
                pub.publish(encode_tick_done(frame, int(round((k + 1) * h * 1e9))))
        elif topic == '/ready':
            pub = node.create_publisher(String, topic, READY_QOS)

            def forge(k):
                pub.publish(String(data=tag + 'agent_01/follower'))
        else:
            pub = node.create_publisher(JointState, topic, STATE_QOS)
            frame = LEADER_FRAME if topic == '/leader/state' else \
                f'agent_{int(topic.split("/")[1].split("_")[1])}'
            assert frame == LEADER_FRAME or agent_id_of(frame) is not None, topic
            encoder = samples.sender(tag + frame)
            x = [5.0] * n
            hops = -1 if frame == LEADER_FRAME else 0

            def forge(k):
                ticks = (k + 1,) if frame == LEADER_FRAME or args.flood else (k, k + 1)
                for tick in ticks:
                    pub.publish(encoder.encode(Sample(tick=tick, x=x, stamp=tick * h, hops=hops),
                                               tick * h))
        return forge

    forgery = {}

    def on_clock(msg):
        k = int(round((msg.clock.sec + msg.clock.nanosec * 1e-9) / h))
        if k in forged_ticks or k <= heard['tick'] or k > 10 ** 6:
            return  # its own forgery, or old
        if k < args.after_tick:
            return
        if 'forge' not in forgery:
            forgery['forge'] = appear()
            print(f'rogue: heard tick {k}, writing on {topic}', flush=True)
        heard['tick'] = k
        if not args.flood:
            forgery['forge'](k)

    node.create_subscription(Clock, TOPIC_CLOCK, on_clock, CLOCK_READER_QOS)
    if args.flood:
        burst = max(1, int(round(args.flood * FLOOD_PERIOD_S)))
        sent = 0
        while rclpy.ok() and 'forge' not in forgery:
            rclpy.spin_once(node, timeout_sec=0.2)
        start = time.monotonic()
        try:
            while rclpy.ok():
                k = max(heard['tick'], 0)
                for _ in range(burst):
                    forgery['forge'](k)
                sent += burst
                # Keep the average rate whatever a burst cost.
                delay = start + sent / args.flood - time.monotonic()
                rclpy.spin_once(node, timeout_sec=max(0.0, delay))
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        wall = time.monotonic() - start
        print(f'rogue: sent {sent} messages in {wall:.1f} s ({sent / wall:.0f}/s)', flush=True)
    else:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.2)


if __name__ == '__main__':
    main()
