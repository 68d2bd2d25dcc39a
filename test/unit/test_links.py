from mas_sync_ros.core.errors import ScenarioError
from mas_sync_ros.core.graph import has_spanning_tree
from mas_sync_ros.core.links import CyclicLinks, ExponentialLinks, LinkFeed, LinkSchedule
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.stepping import LinkTable
import numpy as np
import pytest


pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def topo():
    return load_scenario('paper_manipulators_30').topology


def test_exponential_schedule_is_seeded_and_prefix_stable(topo):
    proc = ExponentialLinks(1.0, 1.5, initially_broken=10)
    a = proc.schedule(topo, seed=7, horizon=20.0)
    b = proc.schedule(topo, seed=7, horizon=20.0)
    c = proc.schedule(topo, seed=7, horizon=50.0)
    other = proc.schedule(topo, seed=8, horizon=20.0)
    np.testing.assert_array_equal(a.times, b.times)
    k = len(a.times)
    np.testing.assert_array_equal(c.times[:k], a.times)  # does not depend on the horizon
    np.testing.assert_array_equal(c.arc[:k], a.arc)
    assert c.times[k] > 20.0
    assert not np.array_equal(other.times[:10], a.times[:10])


def test_initial_graph_has_no_spanning_tree(topo):
    proc = ExponentialLinks(1.0, 1.5, initially_broken=10)
    for seed in range(20):
        up0 = proc.initial_up(topo, seed)
        assert (~up0).sum() == 10
        assert not has_spanning_tree(topo, up0)


def test_exponential_statistics(topo):
    lam, mu = 1.0, 1.5
    sched = ExponentialLinks(lam, mu).schedule(topo, seed=3, horizon=400.0)
    # Long-run up fraction mu / (lambda + mu) and mean durations 1/lambda, 1/mu.
    ups, downs = [], []
    up_time = 0.0
    for a in range(topo.n_arcs):
        sel = sched.arc == a
        t = np.concatenate([[0.0], sched.times[sel], [400.0]])
        state = np.concatenate([[sched.initial_up[a]], sched.up[sel]])
        dur = np.diff(t)
        up_time += dur[state].sum()
        ups += list(dur[1:-1][state[1:-1]])
        downs += list(dur[1:-1][~state[1:-1]])
    frac = up_time / (400.0 * topo.n_arcs)
    assert frac == pytest.approx(mu / (lam + mu), abs=0.02)
    assert np.mean(ups) == pytest.approx(1 / lam, rel=0.05)
    assert np.mean(downs) == pytest.approx(1 / mu, rel=0.05)


def test_state_at_and_segments_agree(topo):
    sched = ExponentialLinks(1.0, 1.5, 10).schedule(topo, seed=1, horizon=5.0)
    for t0, t1, live in sched.segments(5.0):
        np.testing.assert_array_equal(sched.state_at(0.5 * (t0 + t1)), live)
    segs = list(sched.segments(5.0))
    assert segs[0][0] == 0.0 and segs[-1][1] == 5.0
    assert all(a[1] == b[0] for a, b in zip(segs, segs[1:]))


def test_schedule_round_trip(tmp_path, topo):
    sched = ExponentialLinks(1.0, 1.5, 10).schedule(topo, seed=1, horizon=5.0)
    path = tmp_path / 'links.json'
    sched.save(path)
    back = LinkSchedule.load(path, topo)
    np.testing.assert_array_equal(back.times, sched.times)
    np.testing.assert_array_equal(back.arc, sched.arc)
    np.testing.assert_array_equal(back.up, sched.up)
    np.testing.assert_array_equal(back.initial_up, sched.initial_up)
    assert back.known_until == sched.known_until


def test_cyclic_schedule():
    sc = load_scenario('counterexample_3')
    proc = sc.links
    assert isinstance(proc, CyclicLinks)
    sched = proc.schedule(sc.topology, 0, 7.0)
    for t in np.arange(0.0, 7.0, 0.25):
        np.testing.assert_array_equal(sched.state_at(t), proc.graphs[int(t // 1.0) % 3])
    # Each network alone lacks a spanning tree; the union has one (Assumption 1).
    for g in proc.graphs:
        assert not has_spanning_tree(sc.topology, g)
    assert has_spanning_tree(sc.topology)


def test_bad_schedule_files(tmp_path, topo):
    bad = tmp_path / 'bad.json'
    bad.write_text('{"events": [[0.5, 1, 30, false]]}')
    with pytest.raises(ScenarioError, match=r'arc \(1, 30\) is not in the topology'):
        LinkSchedule.load(bad, topo)
    bad.write_text('not json')
    with pytest.raises(ScenarioError, match='not valid JSON'):
        LinkSchedule.load(bad, topo)
    with pytest.raises(ScenarioError, match='initially_broken'):
        ExponentialLinks(1.0, 1.5, initially_broken=999).initial_up(topo, 0)


def _history_reader(published, depth):
    """Return what a reader matching now gets from a transient-local writer keeping ``depth``."""
    table = LinkTable()
    for t, live in published[-depth:]:
        table.add(t, live)
    return table


@pytest.mark.parametrize('agents', [30, 150, 1000])
def test_link_feed_keeps_what_a_late_reader_needs_in_a_short_history(agents):
    # 150 agents: 226 changes in the first second, all published at start-up 1 s ahead; a
    # writer history of 200 lost the first 26, and followers that matched later used the
    # state of t = 0 until 0.178 s.
    sc = load_scenario('clustered_manipulators', [f'agents={agents}', 'horizon=3'])
    schedule = sc.link_schedule(1)
    h, depth = sc.simulation.control_period, 200
    feed = LinkFeed(schedule, lookahead=1.0, max_ahead=depth // 2, control_period=h)
    published = [(0.0, schedule.initial_up.copy())]
    published += [(c.t, c.live) for c in feed.due(0.0)]  # before the clock runs
    assert feed.ahead <= depth // 2
    for k in range(int(round(3.0 / h)) + 1):
        # A reader matching now (at start-up, or restarted) has the state of every tick
        # up to the next one.
        late = _history_reader(published, depth)
        for j in (k, k + 1):
            np.testing.assert_array_equal(late.state_at(j * h), schedule.state_at(j * h))
        if k % 100 == 0:
            published.append((k * h, schedule.state_at(k * h)))  # the republication
        published += [(c.t, c.live) for c in feed.due(k * h)]
        assert feed.ahead <= depth // 2
    assert feed.done
    # Every tick's state; the states between two ticks, never sampled, are not sent.
    everything = _history_reader(published, len(published))
    for k in range(int(round(3.0 / h)) + 1):
        np.testing.assert_array_equal(everything.state_at(k * h), schedule.state_at(k * h))
    assert len(published) <= 2 + 3 + int(round(3.0 / h)) + 1  # at most one state per tick


def test_link_feed_publishes_the_next_tick_beyond_its_bound_and_applies_events_once():
    arcs = np.array([[0, 1], [1, 2], [2, 3]])
    schedule = LinkSchedule(arcs=arcs, initial_up=np.ones(3, dtype=bool),
                            times=[0.001, 0.002, 0.002, 0.5, 0.6], arc=[0, 1, 2, 0, 1],
                            up=[False, False, False, True, True], known_until=1.0)
    feed = LinkFeed(schedule, lookahead=1.0, max_ahead=1, control_period=0.01)
    first = feed.due(0.0)
    # 0.001 and 0.002 belong to tick 1: one state, effective from the last of them (a
    # follower samples the links at ticks only), sent although only one may be ahead.
    assert [c.t for c in first] == [0.002]
    assert first[0].events == ((0, False), (1, False), (2, False))
    assert first[0].until == 0.5  # the next event: a follower knows the next state is due
    np.testing.assert_array_equal(first[0].live, [False, False, False])
    assert feed.ahead == 1 and feed.due(0.0) == []
    assert [(c.t, c.until) for c in feed.due(0.01)] == [(0.5, 0.6)]  # one more may go
    assert feed.due(0.2) == [] and not feed.done
    assert [(c.t, c.until) for c in feed.due(0.5)] == [(0.6, np.inf)] and feed.done
    # What the injector's republications say (events at the time itself excluded).
    assert [schedule.next_event_after(t) for t in (0.0, 0.001, 0.002, 0.3, 0.6)] == \
        [0.001, 0.002, 0.5, 0.5, np.inf]
    with pytest.raises(ValueError, match='max_ahead'):
        LinkFeed(schedule, 1.0, 0, 0.01)
