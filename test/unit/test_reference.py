"""A lockstep run against the sampled simulation of its links: the check and its verdict."""

from dataclasses import replace
import json
from pathlib import Path

from mas_sync_ros.core import codes
from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.metrics import degradation, write_run
from mas_sync_ros.core.reference import compare_to_reference, reference_check
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.spawner import plan, verdict
import numpy as np
import pytest

pytestmark = pytest.mark.unit

SETS = ['agents=30', 'horizon=1', 'mode=sampled']


@pytest.fixture(scope='module')
def scenario():
    return load_scenario('clustered_manipulators', SETS)


@pytest.fixture(scope='module')
def result(scenario):
    return simulate(scenario, seed=1)


def _late_links(schedule: LinkSchedule, until: float) -> LinkSchedule:
    """Return the schedule as a follower saw it that got no state effective before ``until``."""
    times = np.where(schedule.times < until, until, schedule.times)
    return replace(schedule, times=times)


def test_a_run_that_is_its_simulation_is_equal(tmp_path, scenario, result):
    write_run(result, tmp_path)
    check = reference_check(tmp_path, scenario, seed=1)
    assert check['equal'] and check['records'] == 21 and check['agent_records'] == 30 * 21
    assert check['max_difference'] < 1e-12 and check['believed_mismatches'] == 0
    assert degradation({'reference_check': check}) == (False, [])


def test_records_computed_with_late_link_states_differ_and_degrade_the_run(
        tmp_path, scenario, result):
    # What a follower group did that missed the link states before 0.178 s (issue 22).
    late = simulate(scenario, seed=1, schedule=_late_links(result.schedule, 0.178))
    write_run(late, tmp_path)
    result.schedule.save(tmp_path / 'links.json')  # the links the run was meant to have
    check = reference_check(tmp_path, scenario, seed=1)
    assert not check['equal'] and check['max_difference'] > 1e-3
    assert check['differing_agents'] > 0 and 1 <= check['agent'] <= 30
    assert 0.0 < check['t_s'] <= 1.0
    degraded, reasons = degradation({'reference_check': check})
    assert degraded and reasons[0].startswith('reference_check: the records differ from the '
                                              'sampled simulation of the same links')
    assert f'agent {check["agent"]} at {check["t_s"]:g} s' in reasons[0]


def test_one_state_off_by_more_than_the_tolerance_is_found(result):
    trace = {'t': result.t.copy(), 'x': np.concatenate(
        [result.x0[:, None], result.x0[:, None] + result.e], axis=1),
        'e': np.concatenate([np.zeros_like(result.x0)[:, None], result.e], axis=1),
        'reachable': np.concatenate([np.ones((len(result.t), 1)), result.believed], axis=1)}
    assert compare_to_reference(trace, result)['equal']
    trace['e'][7, 12, 2] += 1e-6  # agent 12 at 0.35 s
    check = compare_to_reference(trace, result)
    assert not check['equal'] and check['agent'] == 12 and check['t_s'] == pytest.approx(0.35)
    assert check['differing_agents'] == 1
    assert check['max_difference'] == pytest.approx(
        1e-6 / max(1.0, np.linalg.norm(result.x0[7])), rel=1e-6)
    trace['e'][7, 12, 2] -= 1e-6
    trace['reachable'][3, 5] = 1.0 - trace['reachable'][3, 5]  # a believed reachability
    check = compare_to_reference(trace, result)
    assert not check['equal'] and check['believed_mismatches'] == 1
    trace['reachable'][3, 5] = 1.0 - trace['reachable'][3, 5]
    trace['e'][2:5, 3] = np.nan  # missing records are left out (they degrade on their own)
    check = compare_to_reference(trace, result)
    assert check['equal'] and check['agent_records'] == 30 * 21 - 3


def test_a_check_that_cannot_be_made_is_a_reason(tmp_path, scenario, result):
    write_run(result, tmp_path)
    (tmp_path / 'links.json').unlink()
    check = reference_check(tmp_path, scenario, seed=1)
    assert not check['equal'] and 'cannot read the run' in check['error']
    reason = degradation({'reference_check': check})[1][0]
    assert reason.startswith('reference_check: not made (cannot read')
    with pytest.raises(ValueError, match='sampled'):
        reference_check(tmp_path, load_scenario('clustered_manipulators', ['mode=continuous']), 1)


def test_the_spawner_checks_a_run_into_its_summary_and_verdict(tmp_path, result, capsys):
    sc = plan.node_scenario(plan.RunConfig(Path('/p'), 'clustered_manipulators', 30, tmp_path,
                                           7, agents=30, horizon=1.0))
    write_run(result, tmp_path)
    assert verdict.check_reference(tmp_path, sc, 1)['equal']
    assert 'equal to the sampled simulation of its links' in capsys.readouterr().out
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['reference_check']['equal']
    assert verdict.run_verdict(tmp_path) == (codes.EXIT_OK, [])
    # Another seed: other initial states than the run had.
    assert not verdict.check_reference(tmp_path, sc, 2)['equal']
    assert 'reference_check: the records differ' in capsys.readouterr().err
    code, reasons = verdict.run_verdict(tmp_path)
    assert code == codes.EXIT_DEGRADED and reasons[0].startswith('reference_check:')
    assert verdict.check_reference(tmp_path / 'nothing', sc, 1) is None


def test_the_spawner_loads_the_scenario_as_the_nodes_do():
    sc = plan.node_scenario(plan.RunConfig(
        Path('/p'), 'clustered_manipulators', 150, Path('/o'), 7, agents=150, horizon=2.0,
        max_delay_ticks=-1, protocol='', seed=3))
    assert sc.n_agents == 150 and sc.simulation.horizon == 2.0
    assert sc.simulation.mode == 'sampled' and sc.control.gain == 'adaptive'
    assert sc.control.protocol == 'ntm' and sc.simulation.control_period == 0.01
    sc = plan.node_scenario(plan.RunConfig(Path('/p'), 'paper_motors_4', 4, Path('/o'), 7,
                                           max_delay_ticks=2, protocol='hybrid',
                                           mode='realtime'))
    assert sc.simulation.max_delay_ticks == 2 and sc.control.protocol == 'hybrid'
    realtime = plan.node_scenario(plan.RunConfig(Path('/p'), 'paper_motors_4', 4, Path('/o'),
                                                 7, mode='realtime'))
    assert realtime.simulation.max_delay_ticks == 1
