"""Every spawner run ends with one verdict line, and summary.json keeps the verdict."""

import json

from mas_sync_ros.core.codes import EXIT_DEGRADED, EXIT_FAILED, EXIT_INTERRUPTED, EXIT_OK
from mas_sync_ros.spawner.verdict import merge_into_summary, verdict_line, verdict_record
import pytest

pytestmark = pytest.mark.unit


def test_a_complete_lockstep_run_says_it_equals_the_simulation():
    verdict = verdict_record(EXIT_OK, [], {'equal': True, 'max_difference': 1.01e-14})
    assert verdict == {'status': 'complete', 'exit_status': 0, 'reasons': [],
                       'equal_to_simulation': True, 'largest_difference': 1.01e-14,
                       'difference_measure': 'relative error difference |e_a - e_b| / '
                       'max(1, |x0|)'}
    assert verdict_line(verdict) == (
        '[spawn] COMPLETE: reached the horizon, every agent-record in, equal to the sampled '
        'simulation of its links (largest relative error difference |e_a - e_b| / '
        'max(1, |x0|) 1.01e-14)')


def test_a_complete_realtime_run_says_how_late_it_was_and_that_it_was_not_compared():
    verdict = verdict_record(EXIT_OK, [], None)
    assert verdict['equal_to_simulation'] is None
    line = verdict_line(verdict, {'agent_ticks': 2000, 'late_or_missing': 3})
    assert line == ('[spawn] COMPLETE: reached the horizon, every agent-record in; 0.15% of '
                    'its agent-ticks had a late or missing input; a realtime run is not '
                    'compared with a simulation')
    assert verdict_line(verdict, None, judged=False).startswith(
        "[spawn] COMPLETE: this host's processes ended as planned")


@pytest.mark.parametrize('status, word', [(EXIT_DEGRADED, 'DEGRADED'), (EXIT_FAILED, 'FAILED'),
                                          (EXIT_INTERRUPTED, 'INTERRUPTED')])
def test_other_endings_name_their_reasons(status, word):
    verdict = verdict_record(status, ['monitor failed', 'x'], None)
    assert verdict['status'] == word.lower() and verdict['reasons'] == ['monitor failed', 'x']
    assert verdict_line(verdict) == f'[spawn] {word}: monitor failed; x'


def test_the_verdict_goes_into_summary_json(tmp_path):
    (tmp_path / 'summary.json').write_text(json.dumps({'scenario': 'counterexample_3'}))
    verdict = verdict_record(EXIT_DEGRADED, ['missing_records: 3'], None)
    written = merge_into_summary(tmp_path, ['missing_records: 3'], [], verdict)
    on_disk = json.loads((tmp_path / 'summary.json').read_text())
    assert on_disk == written and on_disk['verdict']['status'] == 'degraded'
    assert on_disk['degraded'] is True and on_disk['degraded_reasons'] == ['missing_records: 3']
