"""
Lockstep steppers driven by events, without ROS.

The clock's, the leader's and the neighbours' messages arrive in a random order (the unit
tests of the stepper and of the fault model).
"""

from mas_sync_ros.core.agent import LeaderCore
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.joints import JointMap
from mas_sync_ros.core.links import LinkFeed
from mas_sync_ros.core.plantlink import PlantLinkConfig, PlantLinks
from mas_sync_ros.core.plantsim import PlantSim
from mas_sync_ros.core.stepping import GroupStepper, StepperConfig
import numpy as np


def link_states(schedule, horizon):
    """Return ``[(t, live arcs)]``: the schedule's state at 0 and at each change to ``horizon``."""
    times = sorted({0.0, *[float(t) for t in schedule.times if t <= horizon]})
    return [(t, schedule.state_at(t)) for t in times]


def run_events(sc, seed, groups, rng, lead=1, send=False, feed=None, until=True,
               plants=False):
    """
    Run steppers in lockstep: a clock, a leader ``lead`` ticks ahead, random delivery order.

    ``send``: the steppers hand their samples to a ``send`` callable as they announce them
    (checked to come before that tick is integrated), as nodes run them.  ``feed``: None
    hands every link state over before the run; a lookahead [s] makes them come from a
    :class:`LinkFeed` as the injector publishes them, one delivery per clock tick in the
    same random order as the rest (with ``until`` False, without the time each holds until).
    ``plants``: each group drives external plants (a :class:`PlantSim` per group, stepped
    once per command, its states delivered as joint states in the same random order).
    Returns the error norms and the believed reachability at the record ticks.
    """
    sim = sc.simulation
    h = sim.control_period
    last = int(round(sim.horizon / h))
    every = int(round(sim.record_period / h))
    schedule = sc.link_schedule(seed)
    sent = []
    cores = [GroupCore.from_scenario(sc, g, seed, external=plants) for g in groups]
    sims = [PlantSim(sc, g, seed) for g in groups] if plants else []
    joints = JointMap.for_plant(sc.plant)

    def sender(core):
        def take(published):
            assert all(p.sample.tick == core.tick for p in published)  # not integrated yet
            sent.extend(published)
        return take if send else None

    def links_of(core):
        if not plants:
            return None
        return PlantLinks(core.spec.agent_ids, PlantLinkConfig(joints, True, h))
    commanded = []  # (group, a tick's commands), as the steppers hand them over
    steppers = [GroupStepper(core, StepperConfig(last_tick=last), wall_time=lambda: 0.0,
                             send=sender(core), plants=links_of(core),
                             command=lambda data, g=g: commanded.append((g, data)))
                for g, core in enumerate(cores)]

    def plant_state(g, row):
        # What the plant node publishes: the joint state, stamped with its tick's time.
        names, position, velocity = joints.encode(sims[g].x[row])
        return ('plant', (g, row, names, position, velocity, sims[g].steps[row] * h))
    if feed is None:
        for t, live in link_states(schedule, sim.horizon):
            for st in steppers:
                st.on_links(t, live)
    else:
        # What the injector publishes at its start, then per clock tick (nodes/fault_injector.py).
        links = LinkFeed(schedule, feed, 100, h)
        first = schedule.next_event_after(0.0) if until else None
        for st in steppers:
            st.on_links(0.0, schedule.state_at(0.0), until=first)
    leader = LeaderCore(sc.plant, sc.initial.leader, h, sim.substeps, sc.observer_c)
    leader_out = {0: (leader.x.copy(), leader.output())}
    for k in range(1, lead + 1):
        leader.step()
        leader_out[k] = (leader.x.copy(), leader.output())
    n = sc.n_agents
    errs, believed = [], []
    for k in range(last + 1):
        queue = [('clock', k)]
        if k + lead <= last and k > 0:
            leader.step()
            leader_out[k + lead] = (leader.x.copy(), leader.output())
        # One writer's messages arrive in order: the first ticks as one delivery.
        queue.append(('leader', list(range(lead + 1)) if k == 0 else [k + lead]))
        if feed is not None:
            queue.append(('links', links.due(k * h)))
        if plants and k == 0:
            queue += [plant_state(g, r) for g, sim in enumerate(sims)
                      for r in range(len(sim.agent_ids))]
        states = {}
        stamps = {}
        while queue:
            kind, arg = queue.pop(int(rng.integers(len(queue))))
            outs = []
            if kind == 'plant':
                g, row, *state = arg
                outs.append(steppers[g].on_plant_state(row, *state))
            for st in steppers if kind != 'plant' else ():
                if kind == 'clock':
                    outs.append(st.on_clock(arg))
                elif kind == 'leader' and st.core.spec.pinned_ids:
                    outs += [st.on_leader(j, leader_out[j][1]) for j in arg if j in leader_out]
                elif kind == 'sample' and arg.agent_id in st.core.spec.outside_sources:
                    outs.append(st.on_sample(arg.agent_id, arg.sample))
                elif kind == 'links':
                    outs += [st.on_links(c.t, c.live, until=c.until if until else None)
                             for c in arg]
            for out in outs:
                assert out.rejected is None
                assert not (send and out.published)
            for g, data in commanded:
                for row, d in enumerate(data):
                    assert sims[g].command(row, d) is None
                    sims[g].step([row])
                    queue.append(plant_state(g, row))
            commanded.clear()
            published = [p for out in outs for p in out.published] + sent
            sent.clear()
            for p in published:
                queue.append(('sample', p))
                states[p.agent_id] = p.sample.x
                stamps[p.agent_id] = p.sample.stamp
                assert p.sample.tick == k and p.late_ticks == 0
        assert sorted(states) == list(range(1, n + 1)), f'tick {k}: not every agent published'
        for st in steppers:
            assert st.core.tick == min(k + 1, last) and not st.waiting
        if k % every == 0:
            x0 = leader_out[k][0]
            errs.append([np.linalg.norm(states[i] - x0) for i in range(1, n + 1)])
            believed.append([np.isfinite(stamps[i]) for i in range(1, n + 1)])
    return np.array(errs), np.array(believed)
