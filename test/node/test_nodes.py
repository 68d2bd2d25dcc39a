"""In-process node tests with a private rclpy context and parameter overrides."""

import json
import os
import time

import pytest

rclpy = pytest.importorskip('rclpy')  # noqa: I100 - skip the module where ROS is missing

from mas_sync_ros.core.agent import Sample  # noqa: E402, I100
from mas_sync_ros.core.errors import ScenarioError  # noqa: E402
from mas_sync_ros.core.params import FOLLOWER, node_parameters  # noqa: E402
from mas_sync_ros.core.scenario import load_scenario, MAX_AGENTS  # noqa: E402
from mas_sync_ros.nodes.follower import Follower  # noqa: E402
from mas_sync_ros.ros.cdr import CDR_LE, encode_tick_done  # noqa: E402
from mas_sync_ros.ros.codec import LinkStateCodec, SampleCodec  # noqa: E402
from mas_sync_ros.ros.headers import LEADER_FRAME, run_frame, to_time  # noqa: E402
from mas_sync_ros.ros.messages import (links_to_msg, msg_to_sample,  # noqa: E402
                                       output_labels, sample_to_msg)
from mas_sync_ros.ros.topics import (agent_measurement_topic, agent_namespace,  # noqa: E402
                                     CLOCK_QOS, DIAGNOSTICS_QOS, LINKS_QOS,
                                     NODE_CONFIG_READER_QOS, READY_READER_QOS, STATE_QOS,
                                     TICK_DONE_READER_QOS, TOPIC_CLOCK, TOPIC_DIAGNOSTICS,
                                     TOPIC_LEADER_STATE, TOPIC_LINKS, TOPIC_NODE_CONFIG,
                                     TOPIC_READY, TOPIC_TICK_DONE)
import numpy as np  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header, String  # noqa: E402

pytestmark = pytest.mark.node


def make_follower(ctx, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return Follower(context=ctx, namespace=agent_namespace(params['agent_id']),
                    parameter_overrides=overrides)


def test_parameters_are_declared_described_and_read_only(context):
    node = make_follower(context, agent_id=2, scenario='counterexample_3')
    try:
        for name in ('agent_id', 'scenario', 'seed', 'control_period', 'protocol', 'gain',
                     'run_dir', 'sample_timeout'):
            desc = node.describe_parameter(name)
            assert desc.description, name
        assert node.describe_parameter('agent_id').read_only
        assert node.describe_parameter('agent_id').integer_range[0].from_value == 1
        assert not node.describe_parameter('sample_timeout').read_only
        result = node.set_parameters([Parameter('agent_id', value=3)])[0]
        assert not result.successful
        assert node.get_fully_qualified_name() == '/agent_02/follower'
        # Every parameter is declared as the table of run parameters says (core/params.py).
        for p in node_parameters(FOLLOWER):
            desc = node.describe_parameter(p.name)
            assert (desc.description, desc.read_only) == (p.text, not p.writable), p.name
            span = p.declared_range()
            ranges = desc.integer_range if p.kind is int else desc.floating_point_range
            assert [(r.from_value, r.to_value) for r in ranges] == (
                [] if span is None else [span]), p.name
        assert node.describe_parameter('agents').integer_range[0].to_value == MAX_AGENTS
        assert set(node.get_parameters_by_prefix('')) == {
            p.name for p in node_parameters(FOLLOWER)} | {'use_sim_time',
                                                          'start_type_description_service'}
    finally:
        node.destroy_node()


def test_bad_agent_id_and_scenario_are_clear_errors(context):
    with pytest.raises(ScenarioError, match='agent_id: 7 is outside 1..3'):
        make_follower(context, agent_id=7, scenario='counterexample_3')
    with pytest.raises(ScenarioError, match='neither a file nor a packaged scenario'):
        make_follower(context, agent_id=1, scenario='nope')


def test_one_tick_in_process_matches_the_core(context):
    """Drive agent 1 of counterexample_3 by hand: links, leader sample, clock, neighbour."""
    sc = load_scenario('counterexample_3')
    node = make_follower(context, agent_id=1, scenario='counterexample_3', seed=1)
    driver = rclpy.create_node('driver', context=context)
    got, recorded, done = [], [], []
    driver.create_subscription(JointState, '/agent_01/state', got.append, STATE_QOS)
    driver.create_subscription(JointState, '/agent_01/record', recorded.append, STATE_QOS)
    driver.create_subscription(Header, TOPIC_TICK_DONE, done.append,
                               TICK_DONE_READER_QOS)
    clock = driver.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
    links = driver.create_publisher(JointState, TOPIC_LINKS, LINKS_QOS)
    leader = driver.create_publisher(JointState, TOPIC_LEADER_STATE, STATE_QOS)
    nbr = driver.create_publisher(JointState, '/agent_02/state', STATE_QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(driver)
    try:
        sched = sc.link_schedule(1, 1.0)
        links.publish(links_to_msg(sched, sched.state_at(0.0), 0.0))
        leader.publish(sample_to_msg(LEADER_FRAME, Sample(0, sc.initial.leader, 0.0, -1),
                                     0.0, sc.plant.state_labels))
        x2 = sc.initial.follower_states(3, 1)[1]
        nbr.publish(sample_to_msg('agent_2', Sample(0, x2), 0.0, sc.plant.state_labels))
        bad = sample_to_msg('agent_2', Sample(0, x2), 0.0, sc.plant.state_labels)
        bad.position = bad.position[:2]
        nbr.publish(bad)
        # Bytes that are no JointState: counted under the decoder's reason, not its text.
        nbr.publish(CDR_LE + bytes(12))
        for _ in range(50):
            ex.spin_once(timeout_sec=0.05)
            if node.stepper.links.state_at(0.0) is not None and \
                    node.core.has_leader_sample(0):
                break
        msg = Clock()
        msg.clock = to_time(0.0)
        clock.publish(msg)
        for _ in range(100):
            ex.spin_once(timeout_sec=0.05)
            if got and recorded and done and node.core.tick == 1:
                break
        assert got, 'no sample published'
        # Tick 0 is a recorded tick: the same sample goes to the monitor's topic, and the
        # tick's completion (this process's agents, the tick's time) to the clock's.
        assert len(recorded) == 1
        np.testing.assert_array_equal(recorded[0].position, got[0].position)
        assert [(m.frame_id, m.stamp.sec, m.stamp.nanosec) for m in done] == [('1', 0, 0)]
        frame, sample, _, _ = msg_to_sample(got[0], 4)
        assert frame == 'agent_1' and sample.tick == 0 and sample.hops == 0
        np.testing.assert_allclose(sample.x, sc.initial.follower_states(3, 1)[0])
        assert node.core.tick == 1  # it used agent 2's tick-0 sample and integrated
        for _ in range(100):  # the refused ones may come after the tick's samples
            if sum(node.core.rejected[0].values()) >= 2:
                break
            ex.spin_once(timeout_sec=0.05)
        assert node.core.rejected[0] == {'wrong_length': 1, 'malformed': 1}
    finally:
        ex.shutdown()
        driver.destroy_node()
        node.destroy_node()


def _topics(node, kind):
    names = (node.get_subscriber_names_and_types_by_node if kind == 'sub' else
             node.get_publisher_names_and_types_by_node)
    return {name for name, _ in names(node.get_name(), node.get_namespace())}


def test_observer_wiring_y0_goes_only_to_the_measuring_agents(context):
    from mas_sync_ros.nodes.leader import Leader
    sc = load_scenario('observer_manipulators_30')
    leader = Leader(context=context, parameter_overrides=[
        Parameter('scenario', value='observer_manipulators_30')])
    pinned = make_follower(context, agent_id=1, scenario='observer_manipulators_30')
    other = make_follower(context, agent_id=3, scenario='observer_manipulators_30')
    try:
        measured = {agent_measurement_topic(int(i)) for i in sc.topology.pins}
        assert measured == {'/agent_01/measurement', '/agent_02/measurement',
                            '/agent_16/measurement', '/agent_23/measurement'}
        # The graph API needs a moment to list a node's own endpoints.
        for _ in range(40):
            if measured <= _topics(leader, 'pub') and _topics(pinned, 'sub'):
                break
            rclpy.spin_once(leader, timeout_sec=0.05)
        pubs = _topics(leader, 'pub')
        assert measured <= pubs and TOPIC_LEADER_STATE in pubs
        assert not {t for t in pubs if t.endswith('/measurement')} - measured
        # The measuring agent hears its own y0, never the true state; the other hears neither.
        assert '/agent_01/measurement' in _topics(pinned, 'sub')
        assert TOPIC_LEADER_STATE not in _topics(pinned, 'sub')
        subs3 = _topics(other, 'sub')
        assert not {t for t in subs3 if t.endswith('/measurement')}
        assert TOPIC_LEADER_STATE not in subs3
        # y0 = C x0 is one value (the link angle) named after the state it measures.
        assert leader.core.output().shape == (1,)
        assert output_labels(sc.observer_c, sc.plant.state_labels) == ('q1_rad',)
    finally:
        for node in (other, pinned, leader):
            node.destroy_node()


def test_stop_signal_ends_the_spin_loop_without_an_exception(context):
    import signal
    import threading
    from mas_sync_ros.nodes.lifecycle import spin_nodes, StopRequest
    node = make_follower(context, agent_id=2, scenario='counterexample_3')
    stop = StopRequest()
    try:
        # SIGINT a moment after spinning starts: the loop returns, nothing is raised.
        threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
        spin_nodes([node], stop)
        assert stop.requested and stop.signum == signal.SIGINT
    finally:
        stop.restore()
        node.destroy_node()
    assert signal.getsignal(signal.SIGINT) != stop._on_signal  # handler restored


def test_a_follower_reports_ready_only_when_its_endpoints_have_matched(context):
    node = make_follower(context, agent_id=1, scenario='counterexample_3')
    driver = rclpy.create_node('driver', context=context)
    got = []
    driver.create_subscription(String, TOPIC_READY, got.append, READY_READER_QOS)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(driver)

    def spin_for(seconds):
        end = node.get_clock().now().nanoseconds + seconds * 1e9
        while node.get_clock().now().nanoseconds < end:
            ex.spin_once(timeout_sec=0.05)

    try:
        spin_for(0.5)
        # Nothing to match yet: it waits and says for what.
        assert not node.ready.ready and not got
        assert any(m.startswith('/clock 0/1') for m in node.ready.missing())
        # Every input gets a writer; its samples are heard by agent 3, those of recorded
        # ticks by the monitor, its tick completions by the clock.  Without the clock's
        # reader it is still not ready.
        driver.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
        driver.create_publisher(JointState, TOPIC_LINKS, LINKS_QOS)
        driver.create_publisher(JointState, TOPIC_LEADER_STATE, STATE_QOS)
        driver.create_publisher(JointState, '/agent_02/state', STATE_QOS)
        driver.create_subscription(JointState, '/agent_01/state', lambda m: None,
                                   STATE_QOS)
        driver.create_subscription(JointState, '/agent_01/record', lambda m: None,
                                   STATE_QOS)
        spin_for(1.0)
        assert not node.ready.ready
        # ... nor before the clock hears its configuration (nodes/configcheck.py).
        assert node.ready.missing() == [f'{TOPIC_TICK_DONE} 0/1',
                                        f'{TOPIC_NODE_CONFIG} 0/1']
        driver.create_subscription(Header, TOPIC_TICK_DONE, lambda m: None,
                                   TICK_DONE_READER_QOS)
        driver.create_subscription(String, TOPIC_NODE_CONFIG, lambda m: None,
                                   NODE_CONFIG_READER_QOS)
        spin_for(1.0)
        assert node.ready.ready and node.ready.missing() == []
        assert [m.data for m in got] == ['/agent_01/follower']
    finally:
        ex.shutdown()
        driver.destroy_node()
        node.destroy_node()


def test_clock_advances_on_tick_completions_and_refuses_a_second_claim(context):
    from mas_sync_ros.nodes.clock import ClockNode
    sc = load_scenario('counterexample_3')
    h_ns = round(sc.simulation.control_period * 1e9)
    clock = ClockNode(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3')])
    leader = SampleCodec(sc.plant.state_labels).sender(LEADER_FRAME).encode(
        Sample(1, sc.initial.leader, 0.0, -1), 0.01)
    try:
        clock._apply(clock.barrier.start(clock._wall()))
        clock.on_leader(leader)  # the leader is one tick ahead in lockstep
        clock.on_done(encode_tick_done('1,2', 0))
        assert clock.barrier.tick == 0 and clock.barrier.awaited == {3}
        clock.on_done(encode_tick_done('3', 0))
        # All three agents (two processes) and the leader are in.
        assert clock.barrier.tick == 1
        # Another writer reporting agent 2 (a stray process, a second run) is refused and
        # counted; agent 2's own process still counts.
        clock.on_done(encode_tick_done('2', h_ns))
        assert clock.barrier.foreign_claims == 1 and 2 in clock.barrier.awaited
        for bad in (encode_tick_done('1,9', h_ns), encode_tick_done('1,2', h_ns + 3),
                    b'\x00\x01\x00\x00\x01'):
            clock.on_done(bad)
        # The leader's tick 1 is in.
        assert clock.rejected == 4 and clock.barrier.awaited == {1, 2, 3}
        clock.on_done(encode_tick_done('1,2', h_ns))
        assert clock.barrier.awaited == {3}
    finally:
        clock.destroy_node()


def test_the_monitor_ends_as_soon_as_the_final_record_is_complete(context, tmp_path):
    # The spawner waits for the monitor's own end before stopping the rest; a monitor that
    # only ended END_GRACE_S after the leader's final sample was stopped first under load,
    # its last record cut off (100 processes "stopped early").
    from mas_sync_ros.nodes.monitor import Monitor
    sc = load_scenario('counterexample_3', ['horizon=0.1'])
    node = Monitor(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=0.1),
        Parameter('run_dir', value=str(tmp_path / 'mon')), Parameter('record_bag', value=False)])
    try:
        h, n = sc.simulation.control_period, sc.plant.n
        samples = SampleCodec(sc.plant.state_labels)
        leader = samples.sender(LEADER_FRAME)
        agents = {i: samples.sender(f'agent_{i}')
                  for i in range(1, sc.n_agents + 1)}
        last = int(round(0.1 / h))
        for k in range(0, last + 1, node.every):
            node.on_leader(leader.encode(Sample(k, np.zeros(n), k * h, -1), k * h))
            for i, enc in agents.items():
                assert not node.finished.done()
                node.on_agent(i, enc.encode(Sample(k, np.ones(n), k * h, 0), k * h))
        assert node.finished.done()
    finally:
        node.destroy_node()


def test_callback_profile_counts_calls_and_cpu_from_the_first_clock_tick():
    from mas_sync_ros.nodes.profiling import CallbackProfile
    prof = CallbackProfile(start_on='on_clock')
    links = prof.wrap('on_links', lambda x: x + 1)
    clock = prof.wrap('on_clock', lambda: sum(range(20000)))
    assert links(1) == 2 and prof.report()['process_cpu_s'] is None  # not started yet
    for _ in range(3):
        clock()
    rep = prof.report()
    assert rep['calls']['on_clock']['count'] == 3 and rep['calls']['on_links']['count'] == 1
    assert 0.0 < rep['calls']['on_clock']['cpu_s'] <= rep['process_cpu_s']


def test_a_profiled_follower_writes_its_profile_with_its_statistics(context, tmp_path):
    node = make_follower(context, agent_id=2, scenario='counterexample_3',
                         run_dir=str(tmp_path), profile_callbacks=True)
    try:
        node.on_clock(Clock())  # tick 0; no link state yet, so nothing is stepped
        node.on_exit()
    finally:
        node.destroy_node()
    stats = json.loads((tmp_path / 'agents' / 'agent_02.json').read_text())
    assert stats['profile']['calls']['on_clock']['count'] == 1
    assert stats['profile']['agents'] == 1 and stats['profile']['process_cpu_s'] >= 0.0


def test_a_follower_started_in_the_global_namespace_takes_its_agents(context):
    """REP 135: ``-p agent_id:=3`` alone runs as /agent_03; ``-r __ns:=`` still wins."""
    params = [Parameter('agent_id', value=3), Parameter('scenario', value='counterexample_3')]
    node = Follower(context=context, parameter_overrides=params)
    try:
        assert node.get_fully_qualified_name() == '/agent_03/follower'
        assert node.pub.topic_name == '/agent_03/state'
    finally:
        node.destroy_node()
    node = Follower(context=context, parameter_overrides=params,
                    cli_args=['--ros-args', '-r', '__ns:=/robots/arm_3'])
    try:
        assert node.get_fully_qualified_name() == '/robots/arm_3/follower'
    finally:
        node.destroy_node()


def _spin_until(nodes, done, timeout_s):
    ex = SingleThreadedExecutor(context=nodes[0].context)
    for n in nodes:
        ex.add_node(n)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not done():
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()


def test_a_follower_with_another_horizon_than_its_clock_refuses_and_so_does_the_clock(context):
    from mas_sync_ros.nodes.clock import ClockNode
    clock = ClockNode(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=5.0)])
    follower = make_follower(context, agent_id=1, scenario='counterexample_3')
    try:
        _spin_until([clock, follower],
                    lambda: clock.exit_code and follower.finished.done(), 15.0)
        assert follower.finished.done() and follower.exit_code == 2
        # The clock refused without starting; it stays up until the run's other nodes (not
        # started here) have been heard, so that they end too.
        assert clock.exit_code == 2 and clock.barrier.tick == -1 and clock.config.refused
        assert clock.config.others == {
            '/agent_01/follower': 'horizon: clock 5.0, /agent_01/follower 30.0'}
    finally:
        follower.destroy_node()
        clock.destroy_node()


def test_a_follower_with_its_clocks_configuration_runs_on(context):
    from mas_sync_ros.nodes.clock import ClockNode
    clock = ClockNode(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=30.0)])
    follower = make_follower(context, agent_id=1, scenario='counterexample_3')
    try:
        _spin_until([clock, follower],
                    lambda: follower.config_check.clock_instance is not None, 10.0)
        assert follower.config_check.clock_instance == clock.config.mine.instance
        _spin_until([clock, follower], lambda: False, 4.0)  # past the grace period
        assert not follower.finished.done() and not clock.finished.done()
        assert clock.config.others == {}
    finally:
        follower.destroy_node()
        clock.destroy_node()


def test_the_monitor_publishes_diagnostics_with_its_summary_figures(context, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from mas_sync_ros.nodes.monitor import Monitor
    sc = load_scenario('counterexample_3', ['horizon=2'])
    node = Monitor(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=2.0),
        Parameter('run_dir', value=str(tmp_path / 'mon')), Parameter('record_bag', value=False),
        Parameter('diagnostics_period', value=0.0)])
    listener = rclpy.create_node('listener', context=context)
    heard = []
    listener.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, heard.append,
                                 DIAGNOSTICS_QOS)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener)
    try:
        h, n = sc.simulation.control_period, sc.plant.n
        samples = SampleCodec(sc.plant.state_labels)
        leader = samples.sender(LEADER_FRAME)
        agents = {i: samples.sender(f'agent_{i}') for i in (1, 2)}
        # Agents 1 and 2 report 26 records, agent 3 none: the first six are written without
        # it (the leader is GAP_TICKS records further), the rest wait for it.
        for k in range(0, 26 * node.every, node.every):
            node.on_leader(leader.encode(Sample(k, np.zeros(n), k * h, -1), k * h))
            for i, enc in agents.items():
                node.on_agent(i, enc.encode(Sample(k, np.full(n, 0.5 * i), k * h, 0), k * h,
                                            gain=1.25))
        summary = node.summary()
        assert summary['records'] == 6 and summary['missing_records'] == [0, 0, 6]
        deadline = time.monotonic() + 10
        while not heard and time.monotonic() < deadline:
            node.on_diagnostics()
            executor.spin_once(timeout_sec=0.2)
        assert heard, 'no DiagnosticArray on /diagnostics'
        msg = heard[-1]
        now = node.get_clock().now().nanoseconds
        assert abs(msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec - now) < 10 ** 10
        run, *per_agent = msg.status
        values = {kv.key: kv.value for kv in run.values}
        assert run.name == 'mas_sync_ros: run' and run.hardware_id == 'counterexample_3 seed 1'
        assert run.level == DiagnosticStatus.ERROR and 'missing_records: 6' in run.message
        assert float(values['sim_time_s']) == summary['simulated_s'] == 0.25
        assert values['missing_records'] == '6' and values['rejected_messages'] == '0'
        assert [s.name for s in per_agent] == [f'mas_sync_ros: agent_0{i}' for i in (1, 2, 3)]
        assert [s.level for s in per_agent] == [DiagnosticStatus.OK, DiagnosticStatus.OK,
                                                DiagnosticStatus.ERROR]
        a2 = {kv.key: kv.value for kv in per_agent[1].values}
        assert float(a2['error_norm']) == pytest.approx(np.linalg.norm(np.full(n, 1.0)))
        assert float(a2['gain']) == summary['final_applied_gains'][1] == 1.25
    finally:
        executor.shutdown()
        listener.destroy_node()
        node.destroy_node()


def test_an_unknown_executor_is_a_configuration_error_of_its_own(monkeypatch):
    from mas_sync_ros.core.errors import ConfigurationError, EnvironmentVariableError
    from mas_sync_ros.nodes import lifecycle
    monkeypatch.setenv(lifecycle.EXECUTOR_ENV, 'multi')
    with pytest.raises(EnvironmentVariableError, match="MAS_SYNC_EXECUTOR: 'multi'") as info:
        lifecycle.executor_kind()
    assert not isinstance(info.value, ScenarioError)
    # Refused as every configuration error is: one line, no 'invalid parameter' prefix.
    assert isinstance(info.value, lifecycle.CONFIG_ERRORS)
    assert isinstance(info.value, ConfigurationError)
    assert lifecycle.config_error_message(info.value).startswith('MAS_SYNC_EXECUTOR:')


@pytest.mark.parametrize('left', ['bag', 'trace.csv', 'summary.json'])
def test_a_monitor_refuses_a_run_dir_that_holds_a_run_and_leaves_it_as_it_was(
        context, tmp_path, left):
    from mas_sync_ros.core.errors import ConfigurationError, RunDirectoryError
    from mas_sync_ros.nodes import lifecycle
    from mas_sync_ros.nodes.monitor import BAG_DIR, Monitor
    run_dir = tmp_path / 'mon'
    run_dir.mkdir()
    if left == BAG_DIR:
        (run_dir / BAG_DIR).mkdir()
        (run_dir / BAG_DIR / 'bag_0.mcap').write_bytes(b'the first run')
    else:
        (run_dir / left).write_bytes(b't,agent\n0.0,0\n')
    before = {p: p.read_bytes() for p in run_dir.rglob('*') if p.is_file()}
    with pytest.raises(RunDirectoryError, match=f'run_dir: .* holds a run already .*{left}') \
            as info:
        Monitor(context=context, parameter_overrides=[
            Parameter('scenario', value='counterexample_3'),
            Parameter('run_dir', value=str(run_dir))])
    assert isinstance(info.value, ConfigurationError)
    assert not isinstance(info.value, ScenarioError)
    assert isinstance(info.value, lifecycle.CONFIG_ERRORS)  # one FATAL line, exit status 2
    # Nothing opened, cut or added (the trace was opened before the bag was checked).
    assert {p: p.read_bytes() for p in run_dir.rglob('*') if p.is_file()} == before


def test_an_injector_and_a_follower_refuse_their_files_of_another_run(context, tmp_path):
    from mas_sync_ros.core.errors import RunDirectoryError
    from mas_sync_ros.nodes.fault_injector import FaultInjector
    (tmp_path / 'agents').mkdir()
    (tmp_path / 'agents' / 'agent_02.json').write_text('{"first": 1}')
    (tmp_path / 'links.json').write_text('{"first": 1}')
    with pytest.raises(RunDirectoryError, match=r'holds a run already \(links.json\)'):
        FaultInjector(context=context, parameter_overrides=[
            Parameter('scenario', value='counterexample_3'),
            Parameter('run_dir', value=str(tmp_path))])
    with pytest.raises(RunDirectoryError, match=r'\(agents/agent_02.json\)'):
        make_follower(context, agent_id=2, scenario='counterexample_3', run_dir=str(tmp_path))
    make_follower(context, agent_id=1, scenario='counterexample_3',
                  run_dir=str(tmp_path)).destroy_node()  # its own file is not there
    # A follower process restarted by the spawner writes into its run (its predecessor's
    # statistics are replaced at its exit).
    node = make_follower(context, agent_id=2, scenario='counterexample_3',
                         run_dir=str(tmp_path), restarted=True)
    try:
        node.on_exit()  # it never followed a tick: it leaves no statistics
        assert json.loads((tmp_path / 'agents' / 'agent_02.json').read_text()) == {'first': 1}
        assert node.clock_guard.accept(0)
        node.on_exit()
        assert json.loads((tmp_path / 'agents' / 'agent_02.json').read_text())['agent_id'] == 2
    finally:
        node.destroy_node()
    assert (tmp_path / 'links.json').read_text() == '{"first": 1}'


def test_a_node_that_cannot_start_tells_the_clock_which_refuses_the_run(context):
    from mas_sync_ros.nodes.clock import ClockNode
    from mas_sync_ros.nodes.configcheck import announce_start_refusal
    clock = ClockNode(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3')])
    monitor = rclpy.create_node('monitor', context=context)
    try:
        why = 'run_dir: runs/by_hand holds a run already (trace.csv)'
        assert announce_start_refusal(monitor, why)  # the clock's reader acknowledged it
        _spin_until([clock], lambda: clock.exit_code, 10.0)
        assert clock.exit_code == 1 and clock.barrier.tick == -1
        assert clock.config.refused.startswith(f'refusing to start: /monitor could not start '
                                               f'({why})')
        assert clock.config.failed == {'/monitor': why}
    finally:
        monitor.destroy_node()
        clock.destroy_node()


def test_the_monitor_works_off_its_backlog_before_it_ends(context, tmp_path):
    # 1000 agents on 2 cores: the monitor had 0.15 of 2 s recorded when the leader's final
    # sample came, ended END_GRACE_S later whatever it still held ("stopped early").  Now
    # the grace runs from its last progress.
    from mas_sync_ros.nodes.monitor import Monitor
    sc = load_scenario('counterexample_3', ['horizon=0.2'])
    node = Monitor(context=context, parameter_overrides=[
        Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=0.2),
        Parameter('run_dir', value=str(tmp_path / 'mon')), Parameter('record_bag', value=False),
        Parameter('diagnostics_period', value=0.0)])
    node.run_end.grace_s = 0.3
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        h, n = sc.simulation.control_period, sc.plant.n
        samples = SampleCodec(sc.plant.state_labels)
        leader = samples.sender(LEADER_FRAME)
        agents = {i: samples.sender(f'agent_{i}')
                  for i in range(1, sc.n_agents + 1)}
        ticks = list(range(0, int(round(0.2 / h)) + 1, node.every))
        for k in ticks:  # every leader sample first: the final one starts the grace
            node.on_leader(leader.encode(Sample(k, np.zeros(n), k * h, -1), k * h))
        for k in ticks:  # then the agents' records, slowly: 0.2 s apart, 1 s in all
            for i, enc in agents.items():
                node.on_agent(i, enc.encode(Sample(k, np.ones(n), k * h, 0), k * h))
            until = time.monotonic() + 0.2
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.02)
            if k < ticks[-1]:
                assert not node.finished.done(), f'ended at tick {k} while still recording'
        assert node.finished.done() and node.summary()['records'] == len(ticks)
    finally:
        executor.shutdown()
        node.destroy_node()


def test_the_monitor_takes_any_layout_of_a_sample_and_raw_link_states(context, tmp_path):
    # Its own senders' layout is read at fixed offsets, any other (rclpy's serialization
    # of the same message, a foreign frame) by the general parser, with the same results.
    from mas_sync_ros.nodes.monitor import Monitor
    from rclpy.serialization import serialize_message
    sc = load_scenario('counterexample_3', ['horizon=0.1'])
    run = 'r0123456789abcdef'
    rows = {}
    for variant in ('fixed', 'general'):
        node = Monitor(context=context, parameter_overrides=[
            Parameter('scenario', value='counterexample_3'), Parameter('horizon', value=0.1),
            Parameter('run_id', value=run), Parameter('record_bag', value=False),
            Parameter('run_dir', value=str(tmp_path / variant)),
            Parameter('diagnostics_period', value=0.0)])
        try:
            h, n = sc.simulation.control_period, sc.plant.n
            codec = LinkStateCodec(sc.topology.arcs, run)
            node.on_links(codec.encode(np.ones(sc.topology.n_arcs, dtype=bool), 0.0))
            node.on_links(LinkStateCodec(sc.topology.arcs, 'rother').encode(
                np.ones(sc.topology.n_arcs, dtype=bool), 0.0))  # another run's: refused
            assert node.rejected == 1 and len(node.links) == 1
            samples = SampleCodec(sc.plant.state_labels)
            leader = samples.sender(run_frame(LEADER_FRAME, run))
            for k in range(0, int(round(0.1 / h)) + 1, node.every):
                node.on_leader(leader.encode(Sample(k, np.zeros(n), k * h, -1), k * h))
                # Not this agent's frame, and a NaN state: refused either way.
                node.on_agent(1, samples.sender(run_frame('agent_2', run))
                              .encode(Sample(k, np.ones(n), k * h, 0), k * h))
                node.on_agent(2, samples.sender(run_frame('agent_2', run))
                              .encode(Sample(k, np.full(n, np.nan), k * h, 0), k * h))
                for i in range(1, sc.n_agents + 1):
                    sample = Sample(k, np.full(n, 0.25 * i + k), k * h - h, 1)
                    frame = run_frame(f'agent_{i}', run)
                    if variant == 'fixed':
                        raw = samples.sender(frame).encode(sample, k * h, 1.5, 2)
                    else:
                        raw = serialize_message(sample_to_msg(
                            frame, sample, k * h, sc.plant.state_labels, 1.5, 2))
                    node.on_agent(i, raw)
            summary = node.summary()
            assert summary['missing_records'] == [0, 0, 0]
            assert node.rejected == 1 + 2 * summary['records']
            node.on_exit()
            rows[variant] = (tmp_path / variant / 'trace.csv').read_text()
        finally:
            node.destroy_node()
    assert rows['fixed'] == rows['general'] and rows['fixed'].count('\n') > 10


def _peers_for(driver, needs):
    """Give each endpoint of ``needs`` the peers it waits for, as endpoints of ``driver``."""
    for endpoint, need in needs:
        for _ in range(need):
            if hasattr(endpoint, 'get_subscription_count'):  # a publisher: give it readers
                driver.create_subscription(endpoint.msg_type, endpoint.topic_name,
                                           lambda m: None, endpoint.qos_profile)
            else:
                driver.create_publisher(endpoint.msg_type, endpoint.topic_name,
                                        endpoint.qos_profile)


@pytest.mark.parametrize('executor', ['events', 'single'])
def test_a_waiting_follower_sleeps_and_is_ready_at_the_match_that_completes_it(
        context, monkeypatch, executor):
    from mas_sync_ros.nodes import configcheck, lifecycle, readiness
    # Count the readiness and configuration checks whatever calls them (timer or event).
    checks = []
    for cls in (readiness.ReadyReporter, configcheck.ConfigCheck):
        original = cls.check

        def counted(self, _original=original, _name=cls.__name__):
            checks.append(_name)
            return _original(self)
        monkeypatch.setattr(cls, 'check', counted)
    node = make_follower(context, agent_id=1, scenario='counterexample_3')
    reporters = [node.ready]
    driver = rclpy.create_node('driver', context=context)
    got = []
    driver.create_subscription(String, TOPIC_READY, got.append, READY_READER_QOS)
    ex = lifecycle.make_executor(context) if executor == 'events' else \
        SingleThreadedExecutor(context=context)
    ex.add_node(node)
    ex.add_node(driver)

    def spin_until(seconds, done=lambda: False):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not done():
            ex.spin_once(timeout_sec=0.05)

    try:
        spin_until(3.0)
        # Nothing has matched: the node waits without polling (it checked 42 times in these
        # 3 s when it polled at 0.1 s and its configuration at 0.25 s).
        assert not any(r.ready for r in reporters) and not got
        assert len(checks) <= 2, checks
        _peers_for(driver, [n for r in reporters for n in r.needs])
        peers_at = time.monotonic()
        spin_until(5.0, lambda: len(got) == len(reporters))
        # Ready at the matched events, well before the 5 s re-check.
        assert all(r.ready for r in reporters)
        assert time.monotonic() - peers_at < 2.0
        assert sorted(m.data for m in got) == sorted(
            r.node.get_fully_qualified_name() for r in reporters)
    finally:
        ex.shutdown()
        driver.destroy_node()
        node.destroy_node()
