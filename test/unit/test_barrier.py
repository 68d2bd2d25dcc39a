"""The clock's barrier and start-up (TickBarrier) driven by events, without ROS."""

from mas_sync_ros.core.barrier import BarrierConfig, LEADER, TickBarrier
from mas_sync_ros.core.stepping import INFO, WARNING
import pytest

pytestmark = pytest.mark.unit

#: Wall seconds a tick waits for a silent participant in these tests, [s].
TIMEOUT_S = 3.0
READY = frozenset({'/leader', '/monitor', '/agent_01/follower'})


def make(n_agents=3, last_tick=10, **kw):
    """Return a lockstep barrier that has started (tick 0 out at wall time 0)."""
    cfg = BarrierConfig(n_agents=n_agents, last_tick=last_tick, control_period=0.01,
                        must_be_ready=READY, **kw)
    barrier = TickBarrier(cfg, now=0.0)
    assert barrier.start(0.0).published == [0]
    return barrier


def complete(barrier, tick, now, frames=('1', '2', '3')):
    """Every process of the run (and the leader) reports ``tick``; return the ticks out."""
    out = barrier.on_leader(tick, now).published
    for frame in frames:
        ids = tuple(int(a) for a in frame.split(','))
        out += barrier.on_done(frame, ids, tick, now).published
    return out


def test_a_tick_goes_out_once_the_leader_and_every_agent_reported_the_last():
    barrier = make()
    assert barrier.awaited == {LEADER, 1, 2, 3}
    assert barrier.on_leader(0, 0.1).published == []
    assert barrier.on_done('1', (1,), 0, 0.1).published == []
    assert barrier.on_done('2', (2,), 0, 0.1).published == []
    assert barrier.awaited == {3}
    step = barrier.on_done('3', (3,), 0, 0.2)
    assert step.published == [1] and barrier.tick == 1 and barrier.tick_wall == 0.2
    assert barrier.awaited == {LEADER, 1, 2, 3}


def test_a_missing_participant_is_waited_for_until_the_tick_timeout():
    barrier = make()
    barrier.on_leader(0, 0.0)
    barrier.on_done('1', (1,), 0, 0.0)
    barrier.on_done('2', (2,), 0, 0.0)
    for now in (0.5, 2.0, TIMEOUT_S):  # counted from the tick's publication
        step = barrier.on_timer(now, TIMEOUT_S)
        assert step.published == [] and step.notes == []
    assert barrier.tick == 0 and barrier.awaited == {3} and not barrier.skipped


def test_a_silent_participant_is_skipped_and_taken_back_once_current_not_on_an_old_report():
    barrier = make()
    complete(barrier, 0, 0.0, frames=('1', '2'))
    step = barrier.on_timer(TIMEOUT_S + 0.01, TIMEOUT_S)
    assert step.published == [1] and barrier.skipped == {3}
    assert [n.level for n in step.notes] == [WARNING]
    assert 'no sample from [3]' in step.notes[0].text
    # Skipped: the next ticks go out without it.
    assert complete(barrier, 1, 3.1, frames=('1', '2')) == [2]
    assert barrier.awaited == {LEADER, 1, 2}
    # A resumed process publishes the ticks it missed first: an old one does not bring it
    # back (the clock would wait for it again at once).
    step = barrier.on_done('3', (3,), 0, 3.2)
    assert barrier.skipped == {3} and step.notes == [] and barrier.last_seen[3] == 0
    # Current again: back, and waited for from the next tick.
    step = barrier.on_done('3', (3,), 2, 3.3)
    assert not barrier.skipped and [n.level for n in step.notes] == [INFO]
    assert 'participant 3 is back at tick 2' in step.notes[0].text
    assert complete(barrier, 2, 3.4, frames=('1', '2')) == [3]
    assert barrier.awaited == {LEADER, 1, 2, 3}


def test_the_timeout_skips_every_participant_still_awaited_and_the_leader_too():
    barrier = make()
    barrier.on_done('1', (1,), 0, 0.0)
    step = barrier.on_timer(TIMEOUT_S + 0.5, TIMEOUT_S)
    assert step.published == [1] and barrier.skipped == {LEADER, 2, 3}
    assert barrier.awaited == {1}
    assert barrier.on_leader(1, 4.0).notes[0].text == 'participant 0 is back at tick 1'


def test_a_group_owns_its_agents_and_another_frame_reporting_one_is_refused_whole():
    barrier = make()
    assert complete(barrier, 0, 0.1, frames=('1,2', '3')) == [1]
    assert barrier.owner == {1: '1,2', 2: '1,2', 3: '3'}
    # A stray process (or a second run) reports agent 2 and 3: nothing of it counts.
    step = barrier.on_done('2,3', (2, 3), 1, 0.2)
    assert step.conflict == ('2,3', 2, '1,2') and barrier.foreign_claims == 1
    assert barrier.awaited == {LEADER, 1, 2, 3}
    assert barrier.last_seen[2] == 0 and barrier.last_seen[3] == 0
    # The owners still count.
    assert complete(barrier, 1, 0.3, frames=('1,2', '3')) == [2]


def test_a_single_follower_owns_its_agent_against_a_group_claiming_it_later():
    barrier = make()
    barrier.on_done('3', (3,), 0, 0.0)
    step = barrier.on_done('3,1', (3, 1), 0, 0.0)
    assert step.conflict == ('3,1', 3, '3') and barrier.awaited == {LEADER, 1, 2}


def test_a_report_beyond_the_leaders_lead_is_ignored():
    barrier = make(max_lead_ticks=1)
    assert barrier.on_leader(2, 0.0).notes == []  # the next tick + the lead: accepted
    step = barrier.on_done('1', (1,), 3, 0.0)
    assert barrier.future_samples == 1 and step.notes[0].throttled
    assert 1 not in barrier.last_seen and 1 in barrier.awaited


def test_reports_before_tick_0_count_once_it_is_out():
    cfg = BarrierConfig(n_agents=1, last_tick=10, control_period=0.01, must_be_ready=READY)
    barrier = TickBarrier(cfg, now=0.0)
    assert barrier.on_leader(0, 0.0).published == []  # not started: never advances
    assert barrier.on_leader(1, 0.0).published == []
    assert barrier.start(1.0).published == [0] and barrier.awaited == {1}
    assert barrier.on_done('1', (1,), 0, 1.1).published == [1]
    assert barrier.awaited == {1}  # the leader's tick 1 is in already


def test_the_last_tick_ends_the_barrier():
    barrier = make(last_tick=2)
    assert complete(barrier, 0, 0.1) == [1] and not barrier.done
    assert complete(barrier, 1, 0.2) == [2] and barrier.done
    assert complete(barrier, 2, 0.3) == []
    assert barrier.on_timer(100.0, TIMEOUT_S).published == [] and barrier.tick == 2


def test_start_up_waits_for_every_node_then_settles_then_the_start_window():
    cfg = BarrierConfig(n_agents=1, last_tick=10, control_period=0.01, must_be_ready=READY,
                        settle_time=1.0, start_window=3.5)
    barrier = TickBarrier(cfg, now=10.0)
    step = barrier.on_timer(10.5, TIMEOUT_S)
    assert not step.check_start and step.notes[0].throttled
    assert step.notes[0].text.startswith('start-up: waiting for 1: ["/ready (3 nodes')
    barrier.on_ready('/leader')
    barrier.on_ready('/stranger')  # not the run's: not waited for, not counted
    barrier.on_ready('/monitor')
    assert barrier.not_ready() == ['/ready (1 nodes not matched yet, e.g. '
                                   "['/agent_01/follower'])"]
    barrier.on_ready('/agent_01/follower')
    step = barrier.on_timer(11.0, TIMEOUT_S)
    assert step.notes[0].text == 'all nodes discovered after 1.00 s' and not step.check_start
    assert not barrier.on_timer(11.9, TIMEOUT_S).check_start  # settling
    assert not barrier.on_timer(13.4, TIMEOUT_S).check_start  # within the start window
    step = barrier.on_timer(13.5, TIMEOUT_S)
    assert step.check_start and step.notes == [] and step.published == []
    assert barrier.tick == -1  # the node decides: start() or stop()
    assert barrier.start(13.5).published == [0] and barrier.origin_wall == 13.5


def test_start_up_goes_on_without_the_missing_nodes_after_the_start_timeout():
    cfg = BarrierConfig(n_agents=1, last_tick=10, control_period=0.01, must_be_ready=READY,
                        start_timeout=5.0, settle_time=0.0)
    barrier = TickBarrier(cfg, now=0.0)
    assert not barrier.on_timer(4.9, TIMEOUT_S).check_start
    step = barrier.on_timer(5.0, TIMEOUT_S)
    assert step.check_start and step.notes[0].level == WARNING
    assert step.notes[0].text.startswith('starting after 5.00 s without')


def test_a_stopped_barrier_publishes_nothing():
    cfg = BarrierConfig(n_agents=1, last_tick=10, control_period=0.01, must_be_ready=READY,
                        start_timeout=0.0, settle_time=0.0)
    barrier = TickBarrier(cfg, now=0.0)
    assert barrier.on_timer(1.0, TIMEOUT_S).check_start
    barrier.stop()
    step = barrier.on_timer(2.0, TIMEOUT_S)
    assert not step.check_start and step.published == [] and barrier.tick == -1


def test_a_realtime_clock_follows_the_wall_clock_to_the_horizon():
    barrier = make(last_tick=10, lockstep=False, real_time_factor=2.0)
    complete(barrier, 0, 0.0)
    assert barrier.tick == 0  # reports do not move a realtime clock
    assert barrier.on_timer(0.004, TIMEOUT_S).published == []  # 0.008 s of sim time
    assert barrier.on_timer(0.005, TIMEOUT_S).published == [1]
    assert barrier.on_timer(0.021, TIMEOUT_S).published == [4]  # a late timer steps
    assert barrier.on_timer(1.0, TIMEOUT_S).published == [10] and barrier.done


def test_the_wait_line_names_the_runs_own_nodes_before_the_agents():
    names = frozenset({'/monitor', '/agent_01/follower', '/agent_02/follower', '/leader'})
    cfg = BarrierConfig(n_agents=2, last_tick=10, control_period=0.01, must_be_ready=names)
    barrier = TickBarrier(cfg, 0.0)
    barrier.on_ready('/leader')
    assert barrier.not_ready() == [
        "/ready (3 nodes not matched yet, e.g. ['/monitor', '/agent_01/follower', "
        "'/agent_02/follower'])"]


def test_a_node_that_left_the_graph_before_the_start_is_gone_once_confirmed():
    names = frozenset({'/monitor', '/agent_01/follower', '/leader'})
    cfg = BarrierConfig(n_agents=1, last_tick=10, control_period=0.01, must_be_ready=names)
    barrier = TickBarrier(cfg, 0.0)
    everyone = set(names) | {'/clock', '/someone_else'}
    assert barrier.on_graph(everyone, 1.0, 2.0) == []
    # Never seen, never gone: a node not started yet is waited for, not given up.
    assert barrier.on_graph({'/monitor'} | {'/clock'}, 2.0, 2.0) == []
    # Absent for less than the confirmation: a hiccup of discovery.
    assert barrier.on_graph(everyone - {'/monitor'}, 3.0, 2.0) == []
    assert barrier.on_graph(everyone, 4.0, 2.0) == []
    barrier.on_graph(everyone - {'/monitor', '/agent_01/follower'}, 5.0, 2.0)
    # The monitor and the follower gone for 2 s (the leader only just): run's nodes first.
    assert barrier.on_graph(set(), 7.0, 2.0) == ['/monitor', '/agent_01/follower']
    barrier.start(8.0)  # once started, a node's death is the run's to ride out
    assert barrier.on_graph(set(), 20.0, 2.0) == []
