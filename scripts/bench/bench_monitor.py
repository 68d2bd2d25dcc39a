#!/usr/bin/env python3
"""
The monitor's own work per agent-record, without the middleware.

    PYTHONPATH=. .venv/bin/python scripts/bench/bench_monitor.py [--agents 1000] [--records 41]
        [--bag] [--profile]

Builds the monitor node of ``clustered_manipulators`` with ``--agents`` agents in-process
(a private context on a domain of its own, loopback only) and hands it, record by record,
the leader's and every agent's serialized samples of the recorded ticks, as its raw
subscriptions would, plus a link state every record; it prints the CPU time per
agent-record and agent-records per second of CPU.  With ``--profile`` it prints cProfile's
20 most expensive functions.  The DDS side of a real run (one callback per message in
rclpy's executor) comes on top; ``py-spy`` on a running monitor shows both.
"""

import argparse
import cProfile
import os
from pathlib import Path
import pstats
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def main(argv=None) -> int:
    """Run the benchmark; return the exit status."""
    p = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    p.add_argument('--agents', type=int, default=1000)
    p.add_argument('--records', type=int, default=41)
    p.add_argument('--bag', action='store_true', help='record the bag too (the default run)')
    p.add_argument('--profile', action='store_true')
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='bench_monitor_'))
    from mas_sync_ros.ros.dds import loopback_environment
    os.environ.update(loopback_environment(os.getpid() % 90 + 5, tmp / 'dds'))
    os.environ.setdefault('ROS_LOG_DIR', str(tmp / 'ros_log'))
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from mas_sync_ros.core.agent import Sample
    from mas_sync_ros.core.scenario import load_scenario
    from mas_sync_ros.nodes.monitor import Monitor
    from mas_sync_ros.ros.codec import LinkStateCodec, SampleCodec
    from mas_sync_ros.ros.headers import LEADER_FRAME
    horizon = args.records * 0.05
    sc = load_scenario('clustered_manipulators', [f'agents={args.agents}',
                                                  f'horizon={horizon}', 'mode=sampled'])
    ctx = Context()
    rclpy.init(context=ctx)
    node = Monitor(context=ctx, parameter_overrides=[
        Parameter('scenario', value='clustered_manipulators'),
        Parameter('agents', value=args.agents), Parameter('horizon', value=horizon),
        Parameter('run_dir', value=str(tmp / 'mon')),
        Parameter('record_bag', value=args.bag), Parameter('diagnostics_period', value=0.0)])
    h, n = sc.simulation.control_period, sc.plant.n
    samples = SampleCodec(sc.plant.state_labels)
    leader = samples.sender(LEADER_FRAME)
    encoders = [samples.sender(f'agent_{i}') for i in range(1, args.agents + 1)]
    codec = LinkStateCodec(sc.topology.arcs)
    rng = np.random.default_rng(1)
    ticks = range(0, args.records * node.every, node.every)
    # Serialized beforehand: what the node is handed, not what the senders cost.
    links = [codec.encode(rng.random(len(sc.topology.arcs)) < 0.9, k * h) for k in ticks]
    raw = [(leader.encode(Sample(k, np.ones(n), k * h, -1), k * h),
            [enc.encode(Sample(k, np.ones(n) + 0.01 * i, k * h, 1), k * h, 1.0, 0)
             for i, enc in enumerate(encoders)]) for k in ticks]

    def feed() -> None:
        for (lead, agents), link in zip(raw, links):
            node.on_links(link)
            node.on_leader(lead)
            for i, msg in enumerate(agents, start=1):
                node.on_agent(i, msg)

    prof = cProfile.Profile() if args.profile else None
    c0, w0 = time.process_time(), time.perf_counter()
    if prof is not None:
        prof.enable()
    feed()
    if prof is not None:
        prof.disable()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    records = args.records * args.agents
    written = node.summary()['records'] if node.summary() else 0
    print(f'{args.agents} agents x {args.records} records ({written} written), bag '
          f'{"on" if args.bag else "off"}: {cpu:.2f} s CPU, {wall:.2f} s wall; '
          f'{1e6 * cpu / records:.1f} us CPU per agent-record, '
          f'{records / cpu:.0f} agent-records per CPU second')
    if prof is not None:
        pstats.Stats(prof, stream=sys.stdout).sort_stats('tottime').print_stats(20)
    # What the monitor does on its timers besides: the summary (diagnostics every 1 s,
    # summary.json every 3 s) and the statuses on /diagnostics.
    for name, call in (('summary()', node.summary),
                       ('on_diagnostics()', node.on_diagnostics),
                       ('write_summary()', node.write_summary)):
        c0 = time.process_time()
        if args.profile and name == 'on_diagnostics()':
            cProfile.runctx('call()', globals(), {'call': call}, sort='tottime')
        call()
        print(f'{name}: {1e3 * (time.process_time() - c0):.1f} ms CPU with {written} records')
    node.on_exit()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return 0


if __name__ == '__main__':
    sys.exit(main())
