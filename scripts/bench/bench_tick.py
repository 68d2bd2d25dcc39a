#!/usr/bin/env python3
"""
Our own per-tick work, without the middleware: microseconds per agent-tick.

    .venv/bin/python scripts/bench/bench_tick.py [--scenario paper_manipulators_30] [--ticks 500]
                                           [--agents-per-process 1] [--run-key] [--profile]

A follower process spends each tick in three places: rclpy/DDS (taking and sending
messages), the codec (``ros/codec.py``: its sample encoded once, each outside
in-neighbour's and the leader's decoded) and the stepper and core (``core/stepping.py``
around ``core/group.py``).  This script runs the last two exactly as the nodes call them, in
one process and in lockstep (a clock, the leader one tick ahead, every sample encoded by its
sender and decoded by each receiving group), and prints the CPU time of this thread per
agent-tick of each (other processes on the machine move CPU time less than wall time).  It
checks on the way that the run equals the sampled simulation (the figure of a broken fast
path is not a figure).  ``--profile`` prints the cProfile of the run instead.  ``--run-key``:
with a run key (issue 30), as a keyed run's nodes do: every sample encoded with its MAC and
verified before it is decoded.

What rclpy and DDS cost on top is measured by ``scripts/bench/bench_distributed.py`` (the floor).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time
from typing import Dict, List

from mas_sync_ros.core.agent import LeaderCore, Sample
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.runkey import RunKey
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.stepping import GroupStepper, StepperConfig
from mas_sync_ros.ros.codec import SampleCodec
from mas_sync_ros.ros.headers import run_frame
from mas_sync_ros.ros.topics import agent_state_topic, TOPIC_LEADER_STATE
import numpy as np

#: The run id every frame carries (as a spawned run's).
RUN_ID = 'r3f9c01d2a4b6e8f0'
#: Largest difference to the sampled simulation a valid run may show.
EQUALITY_TOLERANCE = 1e-9


class Run:
    """Groups of followers, a leader and the codec, stepped in lockstep in memory."""

    def __init__(self, scenario_name: str, ticks: int, per_process: int, seed: int,
                 keyed: bool = False) -> None:
        h = load_scenario(scenario_name).simulation.control_period
        self.sc = load_scenario(scenario_name, [f'horizon={ticks * h}', 'mode=sampled'])
        self.seed = seed
        sc = self.sc
        self.h = sc.simulation.control_period
        self.last = int(round(sc.simulation.horizon / self.h))
        n = sc.n_agents
        ids = list(range(1, n + 1))
        self.groups = [ids[i:i + per_process] for i in range(0, n, per_process)]
        self.steppers = [GroupStepper(GroupCore.from_scenario(sc, g, seed),
                                      StepperConfig(last_tick=self.last), wall_time=lambda: 0.0)
                         for g in self.groups]
        # As the nodes lay the senders out (nodes/stepper_node.py): one layout per sender.
        key = RunKey(os.urandom(32)) if keyed else None
        self.codec = SampleCodec(sc.plant.state_labels, key, RUN_ID)
        self.encoders = {a: self.codec.sender(run_frame(f'agent_{a}', RUN_ID),
                                              agent_state_topic(a)) for a in ids}
        self.leader_codec = SampleCodec(sc.plant.state_labels, key, RUN_ID)
        self.leader_sender = self.leader_codec.sender(run_frame('leader', RUN_ID),
                                                      TOPIC_LEADER_STATE)
        self.leader = LeaderCore(sc.plant, sc.initial.leader, self.h, sc.simulation.substeps,
                                 sc.observer_c)
        schedule = sc.link_schedule(seed)
        times = sorted({0.0, *[float(t) for t in schedule.times
                               if t <= sc.simulation.horizon]})
        for t in times:
            for st in self.steppers:
                st.on_links(t, schedule.state_at(t))
        # Who hears whom, computed once (the nodes' subscriptions).
        self.hearers = {a: [st for st in self.steppers if a in st.core.spec.outside_sources]
                        for a in ids}
        self.pinned = [st for st in self.steppers if st.core.spec.pinned_ids]
        self.final: Dict[int, np.ndarray] = {}
        self.encode_s = 0.0
        self.decode_s = 0.0

    def run(self) -> float:
        """Step every tick; return the wall seconds spent (codec included)."""
        leader_msgs = {0: self._leader_msg(0)}
        self.leader.step()
        leader_msgs[1] = self._leader_msg(1)
        t_start = time.thread_time()
        for k in range(self.last + 1):
            if 0 < k < self.last:
                self.leader.step()
                leader_msgs[k + 1] = self._leader_msg(k + 1)
            queue: List[tuple] = [('clock', k), ('leader', [0, 1] if k == 0 else [k + 1])]
            while queue:
                kind, arg = queue.pop(0)
                outs = []
                if kind == 'clock':
                    outs = [st.on_clock(arg) for st in self.steppers]
                elif kind == 'leader':
                    for st in self.pinned:
                        for j in (j for j in arg if j in leader_msgs):
                            t0 = time.thread_time()
                            sample = self.leader_codec.decode(leader_msgs[j],
                                                              self.leader_sender).sample
                            self.decode_s += time.thread_time() - t0
                            outs.append(st.on_leader(sample.tick, sample.x))
                else:
                    for st in self.hearers[arg[0]]:
                        t0 = time.thread_time()
                        sample = self.codec.decode(arg[1], self.encoders[arg[0]]).sample
                        self.decode_s += time.thread_time() - t0
                        outs.append(st.on_sample(arg[0], sample))
                for o in outs:
                    if o.rejected:
                        raise RuntimeError(f'tick {k}: rejected {o.rejected}')
                    for p in o.published:
                        t0 = time.thread_time()
                        raw = self.encoders[p.agent_id].encode(p.sample, k * self.h, p.gain,
                                                               p.late_ticks)
                        self.encode_s += time.thread_time() - t0
                        queue.append(('sample', (p.agent_id, raw)))
                        if k == self.last:
                            self.final[p.agent_id] = p.sample.x
        return time.thread_time() - t_start

    def _leader_msg(self, tick: int) -> bytes:
        return self.leader_sender.encode(Sample(tick, self.leader.output(), tick * self.h, -1),
                                         tick * self.h)

    def check(self) -> float:
        """Largest difference of the final states to the sampled simulation (relative above 1)."""
        res = simulate(self.sc, seed=self.seed)
        if len(self.final) != self.sc.n_agents:
            raise RuntimeError(f'only {len(self.final)} agents reached the horizon')
        if abs(res.t[-1] - self.last * self.h) > 1e-9:
            raise RuntimeError('the horizon is not a record time')
        ref = res.e[-1] + res.x0[-1]
        # Relative to the state's size: the leader grows without bound over long horizons.
        return max(float(np.max(np.abs(self.final[i] - ref[i - 1])))
                   / max(1.0, float(np.max(np.abs(ref[i - 1])))) for i in self.final)


def main(argv=None) -> int:
    """Run the benchmark; print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1].strip())
    parser.add_argument('--scenario', default='paper_manipulators_30')
    parser.add_argument('--ticks', type=int, default=500)
    parser.add_argument('--agents-per-process', type=int, default=1)
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--run-key', action='store_true',
                        help='MAC every sample and verify it (a keyed run)')
    parser.add_argument('--profile', action='store_true')
    args = parser.parse_args(argv)
    if args.ticks < 2 or args.agents_per_process < 1:
        parser.error('--ticks must be >= 2 and --agents-per-process >= 1')
    run = Run(args.scenario, args.ticks, args.agents_per_process, args.seed, args.run_key)
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run.run()
        prof.disable()
        pstats.Stats(prof).sort_stats('tottime').print_stats(30)
        return 0
    wall = run.run()
    diff = run.check()
    agent_ticks = (run.last + 1) * run.sc.n_agents
    codec = run.encode_s + run.decode_s
    print(f'{args.scenario}, {args.agents_per_process} agent(s) per process, '
          f'{run.last + 1} ticks, {run.sc.n_agents} agents, '
          f'{"with" if args.run_key else "without"} a run key')
    print(f'  stepper + core : {1e6 * (wall - codec) / agent_ticks:7.1f} us per agent-tick')
    print(f'  encode         : {1e6 * run.encode_s / agent_ticks:7.1f} us per agent-tick')
    print(f'  decode         : {1e6 * run.decode_s / agent_ticks:7.1f} us per agent-tick')
    print(f'  total          : {1e6 * wall / agent_ticks:7.1f} us per agent-tick '
          f'({wall:.2f} s)')
    print(f'  final states vs sampled simulation: largest relative difference {diff:.2e}')
    if not diff <= EQUALITY_TOLERANCE:
        print(f'NOT EQUAL to the simulation (> {EQUALITY_TOLERANCE:g})', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
