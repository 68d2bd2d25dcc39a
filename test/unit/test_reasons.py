"""Degradation reasons as typed values: a kind and its text (core/reasons.py)."""

import json

from mas_sync_ros.core import reasons
from mas_sync_ros.core.metrics import degradation
from mas_sync_ros.core.reasons import Reason, REASON_KINDS
import pytest

pytestmark = pytest.mark.unit

#: A summary that is degraded for every reason the summary can give.
EVERYTHING = {
    'missing_records': [0, 4, 1], 'mode': 'distributed-lockstep',
    'lateness': {'agent_ticks': 600, 'late_or_missing': 9},
    'foreign_writers': {'/a': ['/x']}, 'links_silent_s': 2.5, 'rejected_messages': 3,
    'horizon_s': 10.0, 'simulated_s': 4.0, 'records': 41, 'record_period_s': 0.1,
    'diverged': True, 'reference_check': {'equal': False, 'error': 'no links'},
    'plants': {'1': {'silent_intervals': 2, 'held_ticks': 5, 'refused': {'wrong_length': 3},
                     'states_used': 100, 'late': 4}},
}


def test_a_reason_is_its_text_and_knows_its_kind():
    r = Reason(reasons.MISSING_RECORDS, '4 agent-records missing (agent 2: 4)')
    assert r == 'missing_records: 4 agent-records missing (agent 2: 4)'
    assert r.kind == 'missing_records' and r.detail == '4 agent-records missing (agent 2: 4)'
    assert json.loads(json.dumps([r])) == [str(r)]


def test_a_kind_that_is_not_one_is_refused():
    with pytest.raises(ValueError, match='not a degradation reason kind'):
        Reason('missing', 'x')


def test_every_reason_of_a_summary_has_its_kind_and_reads_back_from_json():
    degraded, found = degradation(EVERYTHING)
    assert degraded
    assert [r.kind for r in found] == list(REASON_KINDS)  # one per kind, in this order
    for r in found:
        assert r.startswith(r.kind + ': ')
    back = [Reason.parse(t) for t in json.loads(json.dumps(found))]
    assert [(b.kind, b.detail) for b in back] == [(r.kind, r.detail) for r in found]


def test_a_text_without_a_kind_reads_back_as_none():
    assert Reason.parse('follower process agent_2 died at 3.0 s wall (status 1)') is None
    assert Reason.parse('missing_records') is None
