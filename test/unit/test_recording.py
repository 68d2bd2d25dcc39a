"""The monitor's record assembly (core/recording.py), without ROS."""

from mas_sync_ros.core.recording import GAP_RECORDS, RecordAssembler, RecordingConfig
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _report(i, k):
    return (np.full(2, i + 0.001 * k), 1.0 + i, True)


def test_records_come_out_in_tick_order_whatever_the_arrival_order():
    rng = np.random.default_rng(4)
    rec = RecordAssembler(RecordingConfig(n_agents=5, every=5, last_record=50))
    events = [('leader', k, None) for k in range(0, 51, 5)]
    events += [('agent', k, i) for k in range(0, 51, 5) for i in range(1, 6)]
    events += [('agent', 3, 1), ('leader', 7, None)]  # not recorded ticks: ignored
    out = []
    for j in rng.permutation(len(events)):
        kind, k, i = events[j]
        if kind == 'leader':
            out += rec.add_leader(k, np.full(2, float(k)))
        else:
            out += rec.add_agent(i, k, _report(i, k), late_ticks=0)
    assert [a.tick for a in out] == list(range(0, 51, 5))
    assert all(a.complete and sorted(a.reports) == [1, 2, 3, 4, 5] for a in out)
    np.testing.assert_array_equal(out[3].x0, [15.0, 15.0])
    np.testing.assert_array_equal(out[3].reports[2][0], _report(2, 15)[0])
    assert rec.final_complete and rec.missing.sum() == 0 and rec.drain() == []


def test_a_record_waits_for_a_missing_agent_until_the_leader_is_far_ahead():
    rec = RecordAssembler(RecordingConfig(n_agents=2, every=1, last_record=100))
    assert rec.add_agent(1, 0, _report(1, 0), 0) == []
    assert rec.add_leader(0, np.zeros(2)) == []  # agent 2 missing: waits
    for k in range(1, GAP_RECORDS):
        assert rec.add_leader(k, np.zeros(2)) == []
    out = rec.add_leader(GAP_RECORDS, np.zeros(2))  # the leader GAP_RECORDS records ahead
    assert [a.tick for a in out] == [0] and not out[0].complete
    assert list(rec.missing) == [0, 1] and rec.next_tick == 1
    # A late sample of a written record is too late: not wanted, nothing changes.
    assert not rec.wants(0) and rec.add_agent(2, 0, _report(2, 0), 0) == []
    assert list(rec.missing) == [0, 1]


def test_drain_writes_what_the_leader_allows_with_whoever_reported():
    rec = RecordAssembler(RecordingConfig(n_agents=3, every=2, last_record=4))
    for k in (0, 2, 4):
        rec.add_leader(k, np.zeros(2))
    rec.add_agent(1, 0, _report(1, 0), 0)
    rec.add_agent(1, 4, _report(1, 4), 0)
    out = rec.drain()
    assert [(a.tick, sorted(a.reports)) for a in out] == [(0, [1]), (2, []), (4, [1])]
    assert list(rec.missing) == [1, 3, 3] and not rec.final_complete
    assert not rec.wants(4) and rec.drain() == []


def test_lateness_is_each_agents_own_count_at_its_newest_sample():
    rec = RecordAssembler(RecordingConfig(n_agents=2, every=5, last_record=100))
    assert rec.lateness()['fraction'] is None and rec.late_fraction() is None
    rec.add_agent(1, 10, _report(1, 10), late_ticks=2)
    rec.add_agent(1, 5, _report(1, 5), late_ticks=1)  # older: the newest count stays
    rec.add_agent(2, 10, _report(2, 10), late_ticks=99)  # more than its ticks: capped
    late = rec.lateness()
    assert late == {'agent_ticks': 20, 'late_or_missing': 12, 'fraction': 0.6,
                    'late_ticks': [2, 10]}
    assert rec.late_fraction() == 0.6


def test_a_second_report_of_one_tick_replaces_the_first():
    rec = RecordAssembler(RecordingConfig(n_agents=1, every=1, last_record=0))
    rec.add_agent(1, 0, (np.zeros(2), 1.0, True), 0)
    rec.add_agent(1, 0, (np.ones(2), 2.0, False), 0)
    (a,) = rec.add_leader(0, np.zeros(2))
    assert a.reports[1][1] == 2.0 and a.complete and rec.final_complete


@pytest.mark.parametrize('bad', [{'n_agents': 0}, {'every': 0}, {'last_record': -1},
                                 {'gap_records': 0}])
def test_an_impossible_configuration_is_refused(bad):
    with pytest.raises(ValueError, match='invalid recording configuration'):
        RecordingConfig(**{'n_agents': 2, 'every': 1, 'last_record': 3, **bad})
