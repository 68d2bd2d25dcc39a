"""The leader's reference from an external plant (``plant:=external`` on the leader), no ROS."""

import json

from mas_sync_ros.core.agent import LeaderCore
from mas_sync_ros.core.joints import JointMap, JointStateRefused, WRONG_LENGTH
from mas_sync_ros.core.leaderstep import LeaderStepper, WARN
from mas_sync_ros.core.metrics import plant_reasons
from mas_sync_ros.core.plantlink import PlantLinkConfig, PlantLinks
from mas_sync_ros.core.plantsim import PlantSim
from mas_sync_ros.core.rundir import LEADER_FILE
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.spawner.verdict import merge_plant_statistics
import numpy as np
import pytest

pytestmark = pytest.mark.unit

H = 0.01


def _scenario():
    return load_scenario('paper_manipulators_30', ['horizon=0.1', 'mode=sampled'])


def _core(sc):
    return LeaderCore(sc.plant, sc.initial.leader, H, sc.simulation.substeps)


def _external(sc, lockstep, timeout_s=0.5, late_ticks=2):
    links = PlantLinks((0,), PlantLinkConfig(JointMap.for_leader(sc.plant), lockstep, H,
                                             late_ticks=late_ticks, timeout_s=timeout_s,
                                             topics=('/leader/joint_states',)))
    return LeaderStepper(_core(sc), 10, links)


def test_the_leaders_plant_has_the_plants_joints_and_no_input():
    sc = _scenario()
    joints = JointMap.for_leader(sc.plant)
    assert joints.names == ('q1', 'q2') and joints.m == 0
    assert joints.read_command([]).shape == (0,)
    with pytest.raises(JointStateRefused) as err:
        joints.read_command([0.0])
    assert err.value.reason == WRONG_LENGTH


def test_the_plant_node_of_the_leader_integrates_what_the_leader_does():
    # Agent 0 of a plant node starts at the leader's initial state and, stepped once per
    # (empty) command, follows LeaderCore's reference exactly: the same integration.
    sc = _scenario()
    sim = PlantSim(sc, [0], seed=3)
    core = _core(sc)
    np.testing.assert_array_equal(sim.x[0], np.asarray(sc.initial.leader, dtype=float))
    assert sim.command(0, []) is None and sim.command(0, [1.0]) == WRONG_LENGTH
    for _ in range(10):
        sim.step([0])
        core.step()
        np.testing.assert_array_equal(sim.x[0], core.x)
    assert np.abs(core.x - np.asarray(sc.initial.leader)).max() > 1e-3  # it moved
    assert sim.steps[0] == 10 and sim.commands[0] == 1


def test_internal_ticks_are_the_cores_integration():
    sc = _scenario()
    st = LeaderStepper(_core(sc), 10)
    ref = _core(sc)
    out = st.advance(1, 0.0, clock_tick=0)
    assert [k for k, _ in out.samples] == [0, 1] and out.commands == 0
    np.testing.assert_array_equal(out.samples[0][1], np.asarray(sc.initial.leader, float))
    ref.step()
    np.testing.assert_array_equal(out.samples[1][1], ref.x)
    out = st.advance(20, 0.0, clock_tick=19)  # capped at the horizon's tick
    assert [k for k, _ in out.samples] == list(range(2, 11)) and out.finished and st.done
    assert not st.advance(30, 0.0).samples


def test_lockstep_waits_for_the_state_of_each_tick_and_commands_one_step_each():
    sc = _scenario()
    st = _external(sc, lockstep=True)
    joints = JointMap.for_leader(sc.plant)
    x = [np.array([0.1 * k, 0.2, -0.1 * k, 0.3]) for k in range(12)]
    assert not st.advance(1, 0.0, clock_tick=0).samples  # no state yet: tick 0 waits
    out = st.offer(*joints.encode(x[0]), 0.0, 0.01)
    assert [k for k, _ in out.samples] == [0] and out.commands == 1
    np.testing.assert_array_equal(out.samples[0][1], x[0])
    assert not st.offer(*joints.encode(x[0]), 0.0, 0.02).samples  # a republication of 0
    out = st.offer(*joints.encode(x[1]), H, 0.03)
    assert [k for k, _ in out.samples] == [1] and out.commands == 1
    assert not st.offer(*joints.encode(x[2]), 2 * H, 0.04).samples  # beyond the target
    out = st.advance(2, 0.05, clock_tick=1)
    assert [k for k, _ in out.samples] == [2]
    np.testing.assert_array_equal(out.samples[0][1], x[2])
    # The state of each tick, not the core's own integration.
    assert not np.allclose(out.samples[0][1], _core(sc).x)
    refused = st.offer(['q1'], [0.0], [0.0], 3 * H, 0.06)
    assert refused.rejected == 'missing_joint' and not refused.samples
    assert st.plant.statistics(0)['commands_sent'] == 3


def test_lockstep_a_silent_plant_leaves_the_reference_at_its_newest_state():
    sc = _scenario()
    st = _external(sc, lockstep=True, timeout_s=0.5)
    joints = JointMap.for_leader(sc.plant)
    x0 = np.array([1.0, 0.0, -1.0, 0.5])
    st.offer(*joints.encode(x0), 0.0, 0.0)
    out = st.advance(3, 0.1, clock_tick=2)
    assert [k for k, _ in out.samples] == [0]  # tick 1's state is awaited
    assert not st.advance(3, 0.55).samples  # the timeout runs from the wait's start
    out = st.advance(3, 0.7)
    assert [k for k, _ in out.samples] == [1, 2, 3]
    assert [s for s, _ in out.notes] == [WARN] and 'silent for 0.5 s' in out.notes[0][1]
    for _, x in out.samples:
        np.testing.assert_array_equal(x, x0)
    out = st.offer(*joints.encode(x0 + 1.0), 4 * H, 0.8)  # it speaks again
    assert st.target == 3 and not out.samples
    out = st.advance(4, 0.8, clock_tick=3)
    np.testing.assert_array_equal(out.samples[0][1], x0 + 1.0)
    assert any('speaks again' in text for _, text in out.notes)
    stats = st.plant.statistics(0)
    assert stats['silent_intervals'] == 1 and stats['held_ticks'] >= 2


def test_realtime_uses_the_newest_state_and_counts_late_ones():
    sc = _scenario()
    st = _external(sc, lockstep=False, late_ticks=2)
    joints = JointMap.for_leader(sc.plant)
    assert not st.advance(0, 0.0, clock_tick=0).samples  # nothing heard yet
    out = st.offer(*joints.encode(np.ones(4)), 123.0, 0.0)  # a robot's own stamp: no tick
    assert [k for k, _ in out.samples] == [0]
    out = st.advance(5, 0.05, clock_tick=5)  # no news for 5 ticks: the newest, late
    assert [k for k, _ in out.samples] == [1, 2, 3, 4, 5]
    stats = st.plant.statistics(0)
    assert stats['late'] == 5 and stats['max_age_ticks'] == 5 and stats['states_used'] == 6


def test_the_leaders_plant_counts_reach_the_summary_and_its_reasons(tmp_path):
    (tmp_path / 'agents').mkdir()
    (tmp_path / 'summary.json').write_text(json.dumps({'records': 1}))
    leader = {'topic': '/leader/joint_states', 'states_received': 5, 'states_used': 5,
              'late': 0, 'max_age_ticks': 0, 'refused': {'non_finite': 2},
              'silent_intervals': 1, 'held_ticks': 7, 'commands_sent': 4,
              'commands_clipped': 0}
    (tmp_path / LEADER_FILE).write_text(json.dumps({'agent_id': 0, 'plant': leader}))
    plants = merge_plant_statistics(tmp_path)
    assert plants == {'0': leader}
    assert json.loads((tmp_path / 'summary.json').read_text())['plants'] == {'0': leader}
    reasons = plant_reasons(plants, lockstep=True)
    assert any(r.startswith('plant_silent') and
               "the leader's plant (/leader/joint_states) 1 time(s), 7 ticks held" in r
               for r in reasons), reasons
    assert any(r.startswith('plant_refused') and 'the leader: non_finite 2' in r
               for r in reasons), reasons
