"""The per-tick state machine (GroupStepper) driven by events, without ROS."""

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.core.group import GroupCore
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.stepping import GroupStepper, LinkTable, StepperConfig, WARNING
import numpy as np
import pytest
from support.events import run_events

pytestmark = pytest.mark.unit

TOLERANCE = 1e-12


class FakeWall:
    """A wall clock the test moves by hand, [s]."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize('name, sets, groups', [
    ('counterexample_3', ['horizon=3'], [(1, 2), (3,)]),
    ('counterexample_3', ['horizon=3'], [(1,), (2,), (3,)]),
    ('observer_counterexample_3', ['horizon=3'], [(1, 2, 3)]),
    ('paper_manipulators_30', ['horizon=1'], [range(1, 11), range(11, 21), range(21, 31)]),
])
def test_event_driven_lockstep_equals_the_sampled_simulator(name, sets, groups):
    # Whatever order the clock, leader and neighbour messages arrive in.
    sc = load_scenario(name, sets + ['mode=sampled'])
    res = simulate(sc, seed=2)
    for order in range(2):
        errs, believed = run_events(sc, 2, groups, np.random.default_rng(order),
                                    send=order == 1)
        np.testing.assert_allclose(errs, res.error_norm, rtol=0, atol=TOLERANCE)
        np.testing.assert_array_equal(believed, res.believed)


def _stepper(groups=(2,), name='counterexample_3', sets=(), **config):
    sc = load_scenario(name, ['horizon=1', *sets])
    wall = FakeWall()
    core = GroupCore.from_scenario(sc, list(groups), 1)
    cfg = StepperConfig(last_tick=100, **config)
    return sc, GroupStepper(core, cfg, wall_time=wall), wall


def _all_up(sc):
    return np.ones(sc.topology.n_arcs, dtype=bool)


def test_waits_for_the_link_state_then_goes_on_after_the_deadline():
    sc, st, wall = _stepper(sample_timeout_s=0.5)
    out = st.on_clock(0)
    assert out.waiting and not out.published
    wall.t = 0.4
    assert st.on_deadline().waiting
    wall.t = 0.6  # past the timeout: every link counts as down
    out = st.on_deadline()
    assert [p.agent_id for p in out.published] == [2]
    assert len(out.controlled) == 1 and out.controlled[0].neighbours_missing[0] == 0
    assert st.core.tick == 1 and not out.waiting


def test_a_pinned_agent_waits_for_its_leader_sample():
    sc, st, wall = _stepper(groups=(1,), sample_timeout_s=0.5)
    assert st.core.spec.pinned_ids  # agent 1 of counterexample_3 is pinned
    st.on_links(0.0, _all_up(sc))
    out = st.on_clock(0)
    assert out.waiting and not out.published
    out = st.on_leader(0, sc.initial.leader)
    assert [p.sample.tick for p in out.published] == [0]
    assert out.published[0].sample.hops == 0  # a live pin with fresh leader data


def test_a_silent_neighbour_is_waited_for_once_then_not_until_it_is_back():
    # Agent 3 of paper_manipulators_30 hears agents 1 and 30 and is not pinned.
    sc, st, wall = _stepper(groups=(3,), name='paper_manipulators_30', sample_timeout_s=0.5)
    assert st.core.spec.outside_sources == (1, 30) and not st.core.spec.pinned_ids
    src = 30
    up = _all_up(sc)
    st.on_links(0.0, up)
    others = [s for s in st.core.spec.outside_sources if s != src]
    out = st.on_clock(0)
    assert out.published and out.waiting  # announced; waits for the neighbours' samples
    for o in others:
        st.on_sample(o, Sample(0, np.zeros(4)))
    # The clock gives up on agent 30 (its tick_timeout) and moves on: the timeout runs.
    wall.t = 1.0
    assert st.on_clock(1).waiting
    wall.t = 1.6
    out = st.on_deadline()
    assert len(out.controlled) == 1 and src in st.silent
    assert any(n.level == WARNING and f'[{src}]' in n.text for n in out.notes)
    assert out.controlled[0].neighbours_missing[0] == 1 and out.controlled[0].late[0]
    # Tick 1: the silent neighbour is not waited for, the others are.
    assert out.waiting and [p.sample.tick for p in out.published] == [1]
    for o in others:
        out = st.on_sample(o, Sample(1, np.zeros(4)))
    assert len(out.controlled) == 1 and not out.waiting
    out = st.on_sample(src, Sample(2, np.zeros(4)))
    assert src not in st.silent and any('is back' in n.text for n in out.notes)
    assert st.core.late_ticks[0] == 2


def test_lockstep_waits_for_a_slow_sample_while_the_clock_is_at_its_tick():
    # 1000 agents as 10 x 100 on 2 cores: samples came more than the 1 s sample_timeout
    # after the wait began, from processes starved of CPU; 27 agent-ticks went on without
    # one, and the run differed from the simulation by 3.6.  The clock waits for the same
    # sender before it moves on, so the followers wait as long as the clock does.
    sc, st, wall = _stepper(groups=(3,), name='paper_manipulators_30', sample_timeout_s=0.5)
    st.on_links(0.0, _all_up(sc))
    assert st.on_clock(0).waiting
    st.on_sample(1, Sample(0, np.zeros(4)))
    for t in (0.6, 5.0, 100.0):  # far past sample_timeout: still waiting, nothing skipped
        wall.t = t
        out = st.on_deadline()
        assert out.waiting and not out.controlled and not st.silent
    out = st.on_sample(30, Sample(0, np.zeros(4)))
    assert len(out.controlled) == 1 and st.core.late_ticks[0] == 0


def test_lockstep_timeout_runs_once_the_clock_is_past_the_tick():
    # Once the clock has moved on, every sender it did not give up on has published: a
    # sample still missing is in flight, or will not come; sample_timeout runs from then.
    sc, st, wall = _stepper(groups=(3,), name='paper_manipulators_30', sample_timeout_s=0.5)
    st.on_links(0.0, _all_up(sc))
    st.on_clock(0)
    st.on_sample(1, Sample(0, np.zeros(4)))
    wall.t = 10.0
    assert st.on_clock(1).waiting
    wall.t = 10.4
    assert not st.on_deadline().controlled
    wall.t = 10.6
    out = st.on_deadline()
    assert len(out.controlled) == 1 and 30 in st.silent and st.core.late_ticks[0] == 1


def test_realtime_and_the_final_tick_keep_the_plain_timeout():
    # Realtime (max_lag_ticks > 0): the wall timeout runs from the start of the wait, as
    # before.  The clock never moves beyond the last tick: its inputs time out plainly.
    sc, st, wall = _stepper(groups=(3,), name='paper_manipulators_30', sample_timeout_s=0.5,
                            max_lag_ticks=5)
    st.on_links(0.0, _all_up(sc))
    st.on_clock(0)
    st.on_sample(1, Sample(0, np.zeros(4)))
    wall.t = 0.6
    assert len(st.on_deadline().controlled) == 1
    sc, st, wall = _stepper(groups=(1,), sample_timeout_s=0.5)
    st.config = StepperConfig(last_tick=0, sample_timeout_s=0.5)
    st.on_links(0.0, _all_up(sc))
    assert st.on_clock(0).waiting  # the pinned agent 1 waits for the leader's tick 0
    wall.t = 0.6
    out = st.on_deadline()
    assert [p.sample.tick for p in out.published] == [0] and not out.waiting


def test_a_group_far_behind_the_clock_skips_ahead_and_realtime_does_not_wait():
    sc, st, wall = _stepper(groups=(2, 3), sets=['max_delay_ticks=1'], max_lag_ticks=1)
    st.on_links(0.0, _all_up(sc))
    out = st.on_clock(0)
    # No outside neighbour (2 and 3 hear 1, the pin; 1 is outside): realtime lag 1.
    assert out.waiting
    out = st.on_clock(1)  # the clock moved on: go on without agent 1's sample
    assert len(out.controlled) >= 1
    jump = st.core.tick + st.core.spec.skip_lag_ticks + 5
    out = st.on_clock(jump)
    assert st.core.skipped_ticks > 0 and st.core.tick >= jump - 1
    assert any('skipped to tick' in n.text and n.throttled for n in out.notes)


def test_a_first_clock_tick_beyond_zero_joins_the_run():
    sc, st, wall = _stepper(groups=(1, 2, 3))
    st.on_links(0.0, _all_up(sc))
    out = st.on_clock(40)
    assert st.core.tick == 40 and any('joining a run' in n.text for n in out.notes)
    out = st.on_leader(40, sc.initial.leader)
    assert [p.sample.tick for p in out.published] == [40, 40, 40]


def test_link_table_orders_replaces_and_prunes():
    table = LinkTable()
    a, b, c = (np.array([v]) for v in (True, False, True))
    assert table.state_at(5.0) is None
    table.add(1.0, b)
    table.add(0.0, a)
    table.add(2.0, c)
    table.add(1.0 + 1e-12, a)  # the same effective time: replaced
    assert table.state_at(0.5) is a and table.state_at(1.0) is a and table.state_at(9) is c
    table.prune(1.5)
    assert len(table) == 2 and table.state_at(1.2) is a and table.state_at(0.1) is None


def test_announcement_waits_for_a_newly_live_neighbours_previous_sample():
    # Agent 3 of paper_manipulators_30 hears agents 1 and 30.  The arc 30 -> 3 is down at
    # tick 0 and up from tick 1: at tick 1 the announcement derives from agent 30's tick-0
    # one, which the tick-0 control did not wait for and which may arrive after clock tick 1.
    sc = load_scenario('paper_manipulators_30', ['horizon=1'])
    h = sc.simulation.control_period
    topo = sc.topology
    arc_30_3 = int(np.flatnonzero((topo.src == 30) & (topo.dst == 3))[0])
    stepper = GroupStepper(GroupCore.from_scenario(sc, [3], 1),
                           StepperConfig(last_tick=100), wall_time=lambda: 0.0)
    up = np.ones(topo.n_arcs, dtype=bool)
    down = up.copy()
    down[arc_30_3] = False
    stepper.on_links(0.0, down)
    stepper.on_links(h, up)
    x = sc.initial.leader.copy()
    assert stepper.on_clock(0).published  # tick 0: no announcement to wait for
    unreachable = Sample(0, x, stamp=-np.inf, hops=-1)
    reachable = Sample(0, x, stamp=0.0, hops=1)
    assert stepper.on_sample(1, unreachable).controlled  # agent 1 was all tick 0 waited for
    out = stepper.on_clock(1)
    assert not out.published and out.waiting  # agent 30's tick-0 sample is not in yet
    out = stepper.on_sample(30, reachable)
    assert [p.sample.tick for p in out.published] == [1]
    # Reachable through agent 30: what the simulator's announcement gives at tick 1.
    assert out.published[0].sample.stamp == 0.0 and out.published[0].sample.hops == 2


def test_clock_guard_follows_steps_refuses_jumps_and_rejoins_on_confirmation():
    from mas_sync_ros.core.stepping import ClockGuard, MAX_CLOCK_STEP_S
    guard = ClockGuard(0.01, last_tick=3000)
    step = int(round(MAX_CLOCK_STEP_S / 0.01))
    assert guard.accept(5)  # a first tick may be any tick of the run (a late joiner)
    assert guard.accept(6) and guard.accept(6 + step)
    assert not guard.accept(10)  # old: nothing to do, not counted
    assert guard.refused == 0
    # Outside the run: never, however often (a forged clock far in the future).
    assert not guard.accept(10 ** 8) and not guard.accept(10 ** 8 + 1)
    assert not guard.accept(-1)
    assert guard.refused == 3 and guard.tick == 6 + step
    # A long step (this node was cut off from the clock) is followed once confirmed.
    far = guard.tick + 3 * step
    assert not guard.accept(far)
    assert guard.accept(far + 1) and guard.tick == far + 1
    # An unconfirmed stray step is not.
    assert not guard.accept(guard.tick + 3 * step)
    assert not guard.accept(guard.tick + 10 * step)
    assert guard.tick == far + 1


def test_a_link_state_that_comes_after_its_tick_was_computed_is_counted():
    # A follower uses the newest link state it holds at a tick: one still on its way is
    # invisible (1000 agents differed from the simulation with nothing late or missing).
    # What came too late is counted and noted, so a run can tell.
    sc, st, wall = _stepper(groups=(1, 2, 3))
    up = _all_up(sc)
    for t in (0.0, 0.1):  # old states before anything was computed: not late
        st.on_links(t, up)
    st.on_leader(0, sc.initial.leader)
    for k in range(4):
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    assert st.core.tick == 4 and st.late_link_states == 0  # ticks 0..3 used the t = 0 state
    down = up.copy()
    down[0] = False
    out = st.on_links(0.015, down)  # effective before tick 2: ticks 2 and 3 used the old one
    assert st.late_link_states == 1
    assert any(n.level == WARNING and 'came after tick 3' in n.text for n in out.notes)
    st.on_links(0.015, down)  # the same state again (a republication): not counted again
    st.on_links(0.5, down)  # ahead of the ticks computed: in time
    assert st.late_link_states == 1


def test_a_republished_state_of_a_tick_gone_by_is_not_late():
    # The injector republishes the state of the clock's tick; it may come after the tick was
    # computed and the table pruned past its time (1000 agents: counted at t = 0 before).
    sc, st, wall = _stepper(groups=(1, 2, 3))
    up = _all_up(sc)
    st.on_links(0.0, up)
    down = up.copy()
    down[0] = False
    st.on_links(0.005, down)  # in effect from tick 1
    st.on_leader(0, sc.initial.leader)
    for k in range(3):
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    assert st.core.tick == 3
    st.on_links(0.0, up)  # the republication of t = 0, pruned by now
    st.on_links(0.02, down)  # that of tick 2, the state held for it
    assert st.late_link_states == 0


@pytest.mark.parametrize('name, sets, groups', [
    ('counterexample_3', ['horizon=3'], [(1, 2), (3,)]),
    ('paper_manipulators_30', ['horizon=2'], [range(1, 11), range(11, 21), range(21, 31)]),
])
def test_lockstep_equals_the_simulator_with_link_states_that_come_with_the_clock(
        name, sets, groups):
    # An injector with no lookahead (one starved on a loaded machine): the state of tick k
    # is published as the clock reaches k, and may reach a follower after the clock's tick.
    # Each state says until when it holds, so the follower waits for the next one.
    sc = load_scenario(name, sets + ['mode=sampled'])
    res = simulate(sc, seed=2)
    for order in range(3):
        errs, believed = run_events(sc, 2, groups, np.random.default_rng(order), feed=0.0)
        np.testing.assert_allclose(errs, res.error_norm, rtol=0, atol=TOLERANCE)
        np.testing.assert_array_equal(believed, res.believed)
    # Without it the same deliveries compute ticks with the state before (measured: 0.06 and
    # 0.2 from the simulation for the orders 0).
    errs, _ = run_events(sc, 2, groups, np.random.default_rng(0), feed=0.0, until=False)
    assert np.abs(errs - res.error_norm).max() > 1e-3


def test_link_table_knows_when_the_state_it_holds_ends():
    table = LinkTable()
    up, down = np.ones(2, dtype=bool), np.zeros(2, dtype=bool)
    table.add(0.0, up, until=0.015)
    assert table.holds_at(0.0) and table.holds_at(0.01)
    assert not table.holds_at(0.015) and not table.holds_at(0.02)  # the next one is due
    assert table.due_at(0.02) == 0.015 and table.state_at(0.02) is up
    table.add(0.015, down, until=float('inf'))
    assert table.holds_at(0.02) and table.holds_at(1e9) and table.state_at(0.02) is down
    legacy = LinkTable()
    legacy.add(0.0, up)  # a state that does not say: holds until a later one comes
    assert legacy.holds_at(5.0) and not LinkTable().holds_at(0.0)


def test_a_due_link_state_is_waited_for_then_given_up_once():
    # Waited for sample_timeout, in lockstep too: the clock does not wait for the injector,
    # and a dead one must cost one wait, not every tick (nor the records of followers the
    # clock gives up on).
    sc, st, wall = _stepper(groups=(1, 2, 3), sample_timeout_s=0.5)
    up = _all_up(sc)
    down = up.copy()
    down[0] = False
    st.on_links(0.0, up, until=0.02)  # the next state takes effect at tick 2
    st.on_leader(0, sc.initial.leader)
    for k in range(2):
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    st.on_leader(3, sc.initial.leader)
    out = st.on_clock(2)
    assert st.core.tick == 2 and out.waiting and not out.published
    wall.t = 0.4
    assert st.on_deadline().waiting and st.core.tick == 2
    out = st.on_links(0.02, down, until=0.05)
    assert out.published and st.core.tick == 3 and st.overdue_link_ticks == 0
    # The state due at 0.05 never comes: sample_timeout, then on with the state held.
    for k in range(3, 5):
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    st.on_leader(6, sc.initial.leader)
    wall.t = 1.0
    assert st.on_clock(5).waiting and st.core.tick == 5
    wall.t = 1.4
    assert st.on_deadline().waiting and st.overdue_link_ticks == 0
    wall.t = 1.6
    out = st.on_deadline()
    assert st.overdue_link_ticks == 1 and st.core.tick == 6
    assert any(n.level == WARNING and 'due at 0.050 s' in n.text for n in out.notes)
    for k in range(6, 10):  # not waited for again until a state comes
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    assert st.core.tick == 10 and st.overdue_link_ticks == 1
    # One that comes ends it: the next due state is waited for again.
    st.on_links(0.1, up, until=0.12)
    for k in range(10, 12):
        st.on_leader(k + 1, sc.initial.leader)
        st.on_clock(k)
    assert st.core.tick == 12 and st.on_clock(12).waiting


@pytest.mark.parametrize('name, groups', [
    ('counterexample_3', [(1, 2), (3,)]),
    ('paper_manipulators_30', [range(1, 11), range(11, 21), range(21, 31)]),
    ('paper_motors_4', [(1,), (2,), (3,), (4,)]),
])
def test_lockstep_with_external_plants_equals_the_sampled_simulator(name, groups):
    # The followers integrate nothing: each tick's states come from PlantSim (the plant
    # node's core) as joint states, after their commands, in a random delivery order.
    sc = load_scenario(name, ['horizon=1', 'mode=sampled'])
    res = simulate(sc, seed=2)
    errs, believed = run_events(sc, 2, groups, np.random.default_rng(5), plants=True)
    np.testing.assert_allclose(errs, res.error_norm, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(believed, res.believed)
    assert res.error_norm[-1].max() > 1e-3  # not trivially zero
