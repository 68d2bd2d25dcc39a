"""
Node parameters in-process: the fault injector's link states, and the scenario nodes load.

What a follower that matches after the injector's start gets, and that the spawner's check
of a run loads the scenario exactly as the nodes do.
"""

from pathlib import Path
import time

import pytest

rclpy = pytest.importorskip('rclpy')  # noqa: I100 - skip the module where ROS is missing

from mas_sync_ros.core.scenario import load_scenario  # noqa: E402, I100
from mas_sync_ros.core.stepping import LinkTable  # noqa: E402
from mas_sync_ros.nodes.fault_injector import FaultInjector  # noqa: E402
from mas_sync_ros.nodes.parameters import declare_run_parameters  # noqa: E402
from mas_sync_ros.ros.headers import to_time  # noqa: E402
from mas_sync_ros.ros.messages import msg_to_links  # noqa: E402
from mas_sync_ros.ros.topics import (CLOCK_QOS, LINKS_QOS, TOPIC_CLOCK,  # noqa: E402
                                     TOPIC_LINKS)
from mas_sync_ros.spawner import plan  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

pytestmark = pytest.mark.node

#: Wall seconds without a new link state after which a reader has all there is so far.
QUIET_S = 0.15
#: Ticks between the clock messages of the test (the injector follows steps up to 2 s).
CLOCK_STEP_TICKS = 10


def _spin_until_quiet(executor, got, quiet_s=QUIET_S, timeout_s=20.0):
    """Spin until ``got`` has not grown for ``quiet_s`` (at most ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    count, since = len(got), time.monotonic()
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
        if len(got) != count:
            count, since = len(got), time.monotonic()
        elif time.monotonic() - since > quiet_s:
            return


def _table(got, arcs):
    table = LinkTable()
    for msg in got:
        t, live = msg_to_links(msg, arcs)
        table.add(t, live)
    return table


@pytest.mark.parametrize('agents', [30, 150])
def test_a_late_reader_gets_every_link_state_of_the_ticks_to_come(context, agents):
    # 150 agents change their links 226 times in the first second: the injector published
    # them all at start-up ahead of the clock, its writer kept the newest 200, and a follower
    # group that matched later ran 0.004-0.178 s on the state of t = 0 (0.889 off).
    horizon = 2.0
    sc = load_scenario('clustered_manipulators', [f'agents={agents}', f'horizon={horizon}'])
    schedule = sc.link_schedule(1)
    h = sc.simulation.control_period
    injector = FaultInjector(context=context, parameter_overrides=[
        Parameter('scenario', value='clustered_manipulators'), Parameter('seed', value=1),
        Parameter('agents', value=agents), Parameter('horizon', value=horizon)])
    reader = rclpy.create_node('late_reader', context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        clock = reader.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
        got = []
        # Matches after the injector has published what it publishes before the clock runs.
        reader.create_subscription(JointState, TOPIC_LINKS, got.append, LINKS_QOS)
        executor.add_node(injector)
        executor.add_node(reader)
        _spin_until_quiet(executor, got, quiet_s=1.0)
        assert got, 'the reader got no link state'
        last = int(round(horizon / h))
        for k in range(0, last + 1, CLOCK_STEP_TICKS):
            msg = Clock()
            msg.clock = to_time(k * h)
            clock.publish(msg)
            _spin_until_quiet(executor, got)
            table = _table(got, schedule.arcs)
            # Once the injector has the clock's tick k, the readers hold the state of every
            # tick up to the next one the clock may go to.
            for j in range(k + 2):
                np.testing.assert_array_equal(table.state_at(j * h), schedule.state_at(j * h),
                                              err_msg=f'tick {j}, clock at tick {k}')
        # And a reader that kept every state knows the state of every tick (the states
        # between two ticks, never sampled, are not sent: at most one state per tick).
        table = _table(got, schedule.arcs)
        for k in range(last + 1):
            np.testing.assert_array_equal(table.state_at(k * h), schedule.state_at(k * h),
                                          err_msg=f'tick {k}')
        assert len(got) <= 2 * (last + 1)
    finally:
        executor.shutdown()
        reader.destroy_node()
        injector.destroy_node()


@pytest.mark.parametrize('scenario, given', [
    ('clustered_manipulators', {'agents': 150, 'horizon': 2.0}),
    ('paper_motors_4', {'protocol': 'hybrid', 'max_delay_ticks': 1, 'mode': 'realtime',
                        'real_time_factor': 0.5}),
    ('counterexample_3', {'horizon': 0.0, 'max_delay_ticks': -1, 'protocol': '', 'seed': 4}),
])
def test_the_spawner_loads_the_scenario_as_the_nodes_do(context, scenario, given):
    # The spawner checks a lockstep run against the simulation of plan.node_scenario; the
    # node gets the parameters the spawner renders for it, typed as ROS reads them.
    config = plan.RunConfig(Path('/p'), scenario, 3, Path('/o'), 7, **given)
    overrides = []
    for name, value in config.common_parameters():
        typed = {'agents': int, 'max_delay_ticks': int, 'seed': int, 'horizon': float,
                 'real_time_factor': float}.get(name, str)(value)
        overrides.append(Parameter(name, value=typed))
    node = rclpy.create_node('loads', context=context, parameter_overrides=overrides)
    try:
        by_node = declare_run_parameters(node, 'clock')
    finally:
        node.destroy_node()
    by_spawner = plan.node_scenario(config)
    assert by_spawner.raw == by_node.raw
    assert by_spawner.simulation == by_node.simulation
    assert by_spawner.control == by_node.control
    assert by_spawner.n_agents == by_node.n_agents
