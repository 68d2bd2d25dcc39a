#!/usr/bin/env python3
"""
Cost per message of the run id (issue 21) and of refusing a message without it.

``python scripts/bench/bench_run_id.py [--n 200000]``: for the messages a follower reads (samples,
link states, clock ticks) and the ones it writes, microseconds per message with and
without a run id, and for the refusal of another writer's message; CPU of this process only
(no DDS), the median of 5 rounds.  The graph queries of the writer watch
(``count_publishers``, ``get_publishers_info_by_topic``) are timed on a node of their own.
"""

import argparse
import statistics
import time

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.tells import ConflictTell
from mas_sync_ros.ros.codec import LinkStateCodec, SampleCodec
from mas_sync_ros.ros.headers import (agent_id_of, base_frame, clock_tag, run_frame, stamp_tick,
                                      tick_stamp)
import numpy as np

RUN = 'r3f9c01d2a4b6e8f0'
ROUNDS = 5


def per_message_us(fn, n: int) -> float:
    """Median over :data:`ROUNDS` rounds of the CPU microseconds of one ``fn()``."""
    times = []
    for _ in range(ROUNDS):
        t0 = time.process_time()
        for _ in range(n):
            fn()
        times.append((time.process_time() - t0) / n * 1e6)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--n', type=int, default=200000, help='messages per round')
    parser.add_argument('--graph', action='store_true', help='time the graph queries too')
    args = parser.parse_args()
    n = args.n
    sc = load_scenario('paper_manipulators_30', ['mode=sampled'])
    labels = sc.plant.state_labels
    codec = SampleCodec(labels)
    h = sc.simulation.control_period
    sample = Sample(tick=1234, x=np.arange(len(labels), dtype=float), stamp=12.34, hops=2)
    rows = []
    for run_id in ('', RUN):
        enc = codec.sender(run_frame('agent_7', run_id))
        raw = enc.encode(sample, 12.34)
        tell = ConflictTell()

        def read(raw=raw, run_id=run_id, tell=tell, enc=enc):
            frame, _, s, _, _ = codec.decode(raw, enc)
            base = base_frame(frame, run_id)
            assert agent_id_of(base) == 7
            tell.offer(7, s.tick, raw)

        rows.append((f'sample: encode ({"run id" if run_id else "none"})',
                     per_message_us(lambda enc=enc: enc.encode(sample, 12.34), n)))
        rows.append((f'sample: decode + frame + tell ({"run id" if run_id else "none"})',
                     per_message_us(read, n)))
        link_codec = LinkStateCodec(sc.topology.arcs, run_id)
        live = np.ones(sc.topology.n_arcs, dtype=bool)
        links = link_codec.encode(live, 12.34)
        rows.append((f'links: decode ({"run id" if run_id else "none"}, '
                     f'{sc.topology.n_arcs} arcs)',
                     per_message_us(lambda c=link_codec, r=links: c.decode(r), n)))
        tag = clock_tag(run_id)
        stamp = tick_stamp(1234, h, tag)
        rows.append((f'clock: tick of a stamp ({"run id" if run_id else "none"})',
                     per_message_us(lambda s=stamp, t=tag: stamp_tick(s, h, t), n)))
    # Refusals: another writer's message (no run id) on a run with one.
    bare = codec.sender('agent_7').encode(sample, 12.34)
    expected = codec.sender(run_frame('agent_7', RUN))

    def refuse_sample():
        frame = codec.decode(bare, expected).frame
        assert base_frame(frame, RUN) is None
    rows.append(('refuse: sample without the run id', per_message_us(refuse_sample, n)))
    mine = LinkStateCodec(sc.topology.arcs, RUN)
    bare_links = LinkStateCodec(sc.topology.arcs).encode(
        np.ones(sc.topology.n_arcs, dtype=bool), 12.34)

    def refuse_links():
        try:
            mine.decode(bare_links)
        except ValueError:
            return
        raise AssertionError('taken')
    rows.append(('refuse: link state without the run id', per_message_us(refuse_links, n)))
    tag = clock_tag(RUN)
    untagged = tick_stamp(1234, h, 0)
    rows.append(('refuse: clock tick without the tag',
                 per_message_us(lambda: stamp_tick(untagged, h, tag), n)))
    width = max(len(r[0]) for r in rows)
    print(f'{"per message":<{width}}  CPU us (median of {ROUNDS} x {n})')
    for name, us in rows:
        print(f'{name:<{width}}  {us:7.2f}')
    if args.graph:
        graph_queries(n=2000)


def graph_queries(n: int) -> None:
    """Time the writer watch's graph queries on a node with 60 topics of its own."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = Node('bench_graph')
    topics = [f'/agent_{i:02d}/state' for i in range(1, 61)]
    pubs = [node.create_publisher(JointState, t, 10) for t in topics]
    time.sleep(1.0)
    count = per_message_us(lambda: node.count_publishers(topics[7]), n)
    info = per_message_us(lambda: node.get_publishers_info_by_topic(topics[7]), n)
    print(f'graph: count_publishers per topic               {count:7.2f}')
    print(f'graph: get_publishers_info_by_topic per topic   {info:7.2f}')
    print(f'writer watch check of 63 topics (30 agents)     {63 * count:7.1f} us every 2 s')
    del pubs
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
