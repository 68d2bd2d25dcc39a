"""Joints of a plant, joint states in and commands out, the follower's view of its plants."""

from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.joints import (JointMap, MISSING_JOINT, NON_FINITE, REPEATED_JOINT,
                                      WRONG_LENGTH)
from mas_sync_ros.core.plantlink import PlantLinkConfig, PlantLinks
from mas_sync_ros.core.plants import Joint, manipulator, motor
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.stepping import GroupStepper, StepperConfig, WARNING
from mas_sync_ros.core.userplants import plant_from_spec
import numpy as np
import pytest

pytestmark = pytest.mark.unit

USER = {'name': 'cart', 'A': [[0, 1], [0, 0]], 'B': [[0], [1]], 'f': ['0', '0'],
        'state_labels': ['p_m', 'v_m_s']}


def test_the_manipulator_has_joints_q1_and_q2_with_position_and_velocity():
    plant = manipulator()
    assert plant.joints == (Joint('q1', 0, 2), Joint('q2', 1, 3))
    joints = JointMap.for_plant(plant)
    # Another order, an extra joint: mapped by name.
    x = joints.decode(['extra', 'q2', 'q1'], [9.0, 2.0, 1.0], [9.0, 4.0, 3.0])
    np.testing.assert_array_equal(x, [1.0, 2.0, 3.0, 4.0])  # q1, q2, dq1, dq2
    names, pos, vel = joints.encode(x)
    assert names == ('q1', 'q2') and pos == [1.0, 2.0] and vel == [3.0, 4.0]


def test_a_plant_without_joints_has_one_per_state_named_by_its_label_position_only():
    plant = motor()
    assert [j.name for j in plant.joints] == list(plant.state_labels)
    assert all(j.velocity is None for j in plant.joints)
    joints = JointMap.for_plant(plant)
    x = joints.decode(['E_q_pu', 'delta_rad', 'ddelta_rad_s'], [3.0, 1.0, 2.0], [])
    np.testing.assert_array_equal(x, [1.0, 2.0, 3.0])
    assert joints.encode(x)[2] == []  # no velocities to send


def test_a_user_plant_names_its_joints_in_the_scenario():
    plant = plant_from_spec({**USER, 'joints': [{'name': 'slider', 'position': 'p_m',
                                                 'velocity': 'v_m_s'}]})
    assert plant.joints == (Joint('slider', 0, 1),)
    assert [j.name for j in plant_from_spec(USER).joints] == ['p_m', 'v_m_s']


@pytest.mark.parametrize('joints, words', [
    ([{'name': 'a', 'position': 'p_m'}], "['v_m_s'] are no joint"),
    ([{'name': 'a', 'position': 'p_m', 'velocity': 'p_m'}], 'already the position'),
    ([{'name': 'a', 'position': 'nope'}], "'nope' is not a state label"),
    ([{'name': 'a', 'position': 'p_m'}, {'name': 'a', 'position': 'v_m_s'}], 'given twice'),
    ([{'name': 'a/b', 'position': 'p_m', 'velocity': 'v_m_s'}], 'without'),
    ([{'position': 'p_m'}], 'mapping with name'),
    ('q1', 'must be a list'),
])
def test_bad_joints_are_a_clear_scenario_error(joints, words):
    with pytest.raises(ScenarioError, match='plant.joints') as err:
        plant_from_spec({**USER, 'joints': joints})
    assert words in str(err.value)


@pytest.mark.parametrize('names, position, velocity, reason', [
    (['q1'], [1.0], [3.0], MISSING_JOINT),
    (['q1', 'q2'], [1.0], [3.0, 4.0], WRONG_LENGTH),
    (['q1', 'q2'], [1.0, 2.0], [3.0], WRONG_LENGTH),
    (['q1', 'q2'], [1.0, 2.0], [], WRONG_LENGTH),  # the manipulator's joints have velocities
    (['q1', 'q2'], [1.0, float('nan')], [3.0, 4.0], NON_FINITE),
    (['q1', 'q2'], [1.0, 2.0], [3.0, float('inf')], NON_FINITE),
    (['q1', 'q2', 'q1'], [1.0, 2.0, 1.0], [3.0, 4.0, 3.0], REPEATED_JOINT),
])
def test_a_malformed_joint_state_is_refused_with_a_stable_reason(names, position, velocity,
                                                                 reason):
    links = PlantLinks([5], PlantLinkConfig(JointMap.for_plant(manipulator()), False, 0.01))
    assert links.offer(0, names, position, velocity, 0.0, 0, 0.0) == reason
    assert links.refused[0] == {reason: 1} and links.x[0] is None and links.received[0] == 0
    # A non-finite value of a joint the plant does not have is no reason to refuse.
    assert links.offer(0, ['q1', 'q2', 'x'], [1, 2, np.nan], [3, 4, 0], 0.0, 0, 0.0) is None


def test_commands_are_finite_and_within_the_saturation():
    joints = JointMap.for_plant(manipulator(), saturation=2.0)
    assert joints.command(np.array([1.0, -5.0])) == ([1.0, -2.0], True)
    assert joints.command(np.array([np.nan, 1.0])) == ([0.0, 0.0], True)
    assert joints.command(None) == ([0.0, 0.0], False)
    assert JointMap.for_plant(manipulator()).command(np.array([1e6, -5.0])) == \
        ([1e6, -5.0], False)
    with pytest.raises(ValueError):
        JointMap.for_plant(manipulator(), saturation=0.0)


class Wall:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _realtime_follower(timeout=0.5):
    # Agent 1 of counterexample_3 (pinned), its plant external, a realtime stepper.
    sc = load_scenario('counterexample_3', ['horizon=10', 'mode=sampled'])
    core = GroupCore.from_scenario(sc, [1], 1, external=True)
    joints = JointMap.for_plant(sc.plant)
    plants = PlantLinks([1], PlantLinkConfig(joints, False, 0.01, late_ticks=2,
                                             timeout_s=timeout, topics=('/agent_01/js',)))
    wall = Wall()
    st = GroupStepper(core, StepperConfig(last_tick=1000, max_lag_ticks=1), wall_time=wall,
                      plants=plants)
    st.on_links(0.0, sc.topology.is_leader_arc.copy())  # only the pin's link is up
    return sc, st, plants, joints, wall


def _tick(st, sc, k):
    st.on_leader(k, sc.initial.leader)
    return st.on_clock(k)


def test_realtime_uses_the_newest_state_counts_late_ones_and_holds_a_silent_plant_at_zero():
    sc, st, plants, joints, wall = _realtime_follower()
    zero = [0.0] * sc.plant.m
    x = np.array([0.5, -0.25, 0.1, 0.2])
    names, pos, vel = joints.encode(x)
    out = _tick(st, sc, 0)
    assert out.waiting and not out.commands  # no state yet: awaited, not invented
    out = st.on_plant_state(0, names, pos, vel, 123.0)
    np.testing.assert_array_equal(st.core.x[0], x)  # the plant's state, not the scenario's
    assert len(out.commands) == 1 and out.commands[0][0] != zero  # the control's u
    # Ticks go on with the newest state; 3 ticks old is late (limit 2).
    for k in range(1, 5):
        out = _tick(st, sc, k)
        assert out.commands[0][0] != zero
    assert plants.late[0] == 2 and plants.max_age_ticks[0] == 4  # ticks 3 and 4
    wall.t = 0.6  # silent beyond the timeout
    out = _tick(st, sc, 5)
    assert [n.level for n in out.notes] == [WARNING] and 'zero command' in out.notes[0].text
    assert '/agent_01/js' in out.notes[0].text
    assert out.commands == [[zero]]
    out = _tick(st, sc, 6)
    assert not out.notes and out.commands == [[zero]]  # one warning only
    assert plants.silent_intervals[0] == 1 and plants.held_ticks[0] == 2
    wall.t = 0.7
    st.on_plant_state(0, names, [1.0, 2.0], vel, 0.0)
    out = _tick(st, sc, 7)
    assert 'speaks again' in out.notes[0].text and not plants.silent[0]
    assert out.commands[0][0] != zero
    np.testing.assert_array_equal(st.core.x[0], [1.0, 2.0, 0.1, 0.2])
    stats = plants.statistics(0)
    assert stats['states_received'] == 2 and stats['silent_intervals'] == 1
    assert stats['commands_sent'] == 8 and stats['topic'] == '/agent_01/js'


def test_lockstep_waits_for_the_state_of_the_tick_and_a_silent_plant_is_not_waited_for():
    sc = load_scenario('counterexample_3', ['horizon=1', 'mode=sampled'])
    core = GroupCore.from_scenario(sc, [2], 1, external=True)
    joints = JointMap.for_plant(sc.plant)
    plants = PlantLinks([2], PlantLinkConfig(joints, True, 0.01, timeout_s=0.5))
    wall = Wall()
    st = GroupStepper(core, StepperConfig(last_tick=100), wall_time=wall, plants=plants)
    st.on_links(0.0, np.zeros(sc.topology.n_arcs, dtype=bool))
    names, pos, vel = joints.encode(np.array([0.5, -0.25, 0.1, 0.2]))
    st.on_clock(0)
    out = st.on_plant_state(0, names, pos, vel, 0.0)
    assert len(out.controlled) == 1 and st.core.tick == 1
    st.on_clock(1)
    out = st.on_plant_state(0, names, pos, vel, 0.0)  # tick 0's again (a republication)
    assert out.waiting and st.core.tick == 1
    out = st.on_plant_state(0, names, pos, vel, 0.01)  # tick 1's
    assert st.core.tick == 2 and not out.waiting
    st.on_clock(2)
    wall.t = 0.4
    assert st.on_deadline().waiting
    wall.t = 0.6
    out = st.on_deadline()
    assert st.core.tick == 3 and plants.silent[0] and out.commands == [[[0.0] * sc.plant.m]]
