"""One summary for the simulator and the monitor: same keys, same values on the same run."""

from types import SimpleNamespace

from mas_sync_ros.core.metrics import DISTRIBUTED_KEYS, SIMULATOR_KEYS, summarize, TIME_KEYS
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
import numpy as np
import pytest

#: Keys whose values differ by construction between the two paths of the same run: the
#: label, the wall time, and the final adaptive gain state (the nodes do not publish it).
DIFFERENT_BY_DESIGN = {'mode', 'wall_time_s', 'final_gains'}


@pytest.fixture(scope='module')
def result():
    """Simulate 3 s of counterexample_3 (sampled), recorded every control period."""
    sc = load_scenario('counterexample_3', ['horizon=3', 'record_period=0.01'])
    return simulate(sc, seed=3)


def monitor_summary(res, mode='distributed-lockstep', missing=None):
    """Return what the monitor node's ``summary()`` makes of the simulator's records."""
    pytest.importorskip('rclpy')  # the monitor node imports rclpy; the summary needs no ROS
    from mas_sync_ros.core.recording import RecordAssembler, RecordingConfig
    from mas_sync_ros.nodes.monitor import Monitor
    from mas_sync_ros.nodes.writers import ForeignReports
    n_agents = res.scenario.n_agents
    h = res.scenario.simulation.control_period
    records = RecordAssembler(RecordingConfig(n_agents, 1, len(res.t) - 1))
    if missing is not None:
        records.missing[:] = missing
    records.agent_tick[:] = len(res.t) - 1
    fake = SimpleNamespace(
        scenario=res.scenario, seed=res.seed, h=h, wall0=0.0, _wall=lambda: 12.5,
        get_parameter=lambda name: SimpleNamespace(value=mode),
        rec_t=list(res.t), rec_err=list(res.error_norm),
        rec_ref=list(np.linalg.norm(res.x0, axis=1)), rec_gain=list(res.gain),
        rec_believed=list(res.believed), rec_true=list(res.true),
        records=records, rejected=0,
        watch=SimpleNamespace(report=dict, messages={}), foreign_reports=ForeignReports('', None),
        run_id='', run_key=None,
        get_fully_qualified_name=lambda: '/monitor', bag=object(), bag_closed=True,
        links_silent_records=0, every=1)
    fake.lateness = lambda: Monitor.lateness(fake)
    fake.foreign_writers = lambda: Monitor.foreign_writers(fake)
    return Monitor.summary(fake)


@pytest.mark.node
def test_simulator_and_monitor_summaries_have_the_same_keys_and_values(result):
    sim = summarize(result)
    mon = monitor_summary(result)
    assert set(sim) == set(mon)
    assert 'diverged' in mon and mon['diverged'] is False
    for key in set(sim) - set(TIME_KEYS) - DIFFERENT_BY_DESIGN - set(SIMULATOR_KEYS) \
            - set(DISTRIBUTED_KEYS):
        assert sim[key] == mon[key], key
    # Neutral values where one side cannot measure.
    assert all(mon[k] is None for k in SIMULATOR_KEYS)
    assert sim['gain_cap'] is not None and sim['link_events'] > 0
    assert sim['missing_records'] == [0, 0, 0] and sim['rejected_messages'] == 0
    assert sim['lateness'] is None and sim['bag_complete'] is None
    assert mon['lateness']['late_or_missing'] == 0 and mon['bag_complete'] is True
    assert sim['degraded'] is mon['degraded'] is False
    # Integrated over every step (simulator) vs sampled at every record (monitor).
    records = sim['records']
    np.testing.assert_allclose(sim['reachable_fraction'], mon['reachable_fraction'],
                               atol=2.0 / records)
    np.testing.assert_allclose(sim['believed_reachable_fraction'],
                               mon['believed_reachable_fraction'], atol=2.0 / records)
    assert mon['mean_unreachable_agents'] == pytest.approx(sim['mean_unreachable_agents'],
                                                           abs=3 * 2.0 / records)
    period = sim['record_period_s']
    np.testing.assert_allclose(sim['false_reachable_time_s'], mon['false_reachable_time_s'],
                               atol=2 * period)
    assert mon['final_gains'] == [None] * 3 and None not in sim['final_gains']
    assert None not in mon['final_applied_gains']


@pytest.mark.node
def test_missing_records_degrade_the_monitor_summary_not_the_simulator(result):
    mon = monitor_summary(result, missing=np.array([0, 4, 0]))
    assert mon['degraded'] and mon['degraded_reasons'][0].startswith('missing_records: 4')
    assert not summarize(result)['degraded']


@pytest.mark.node
def test_the_monitor_records_no_message_stamped_before_1970():
    # A forged /links message stamped -5 s made the MCAP writer raise at its next chunk
    # (times are unsigned) and the monitor die, which ended the run (test_foreign.py).
    pytest.importorskip('rclpy')
    from mas_sync_ros.nodes.monitor import Monitor
    from sensor_msgs.msg import JointState
    written = []
    fake = SimpleNamespace(bag=SimpleNamespace(write=lambda *args: written.append(args)))
    msg = JointState()
    msg.header.stamp.sec = -5
    Monitor._record(fake, '/links', msg)
    assert written == []
    msg.header.stamp.sec = 5
    Monitor._record(fake, '/links', msg)
    assert len(written) == 1 and written[0][-1] == 5_000_000_000
