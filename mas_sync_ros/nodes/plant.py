"""
Plant node: the scenario's plant of one agent (or several) behind ros2_control's topics.

``ros2 run mas_sync_ros plant --ros-args --params-file P -p agent_id:=3`` runs agent 3's plant
in ``/agent_03`` (its namespace from ``agent_id``, as a follower's): it publishes the state as
``sensor_msgs/JointState`` on ``joint_states`` (the plant's joints by name, position and
velocity, :mod:`~mas_sync_ros.core.joints`) and takes ``u`` as ``std_msgs/Float64MultiArray``
on ``effort_controller/commands``, both with ros2_control's QoS, which is what a follower with
``plant:=external`` reads and writes.  ``-p agent_id:=0`` is the leader's plant, in ``/leader``:
``x0' = A x0 + f(x0)`` from the leader's initial state, stepped by the leader's empty commands
(a leader with ``plant:=external`` takes its reference from it). ``-p first_agent:=1 -p
last_agent:=10`` hosts agents 1..10 in one process, each under its own namespace. The plant
starts at the scenario's initial state of the agent for the seed and is integrated by the
simulator's own code (:class:`~mas_sync_ros.core.plantsim.PlantSim`).

* **lockstep**: one period per command; the new state is stamped with its tick's time
  ``k h``.  Until the next command comes the state is sent again every
  :data:`REPUBLISH_PERIOD_S` (a volatile reader that matched late gets it).  The node ends
  once every hosted plant has reached the horizon.
* **realtime**: every ``h / real_time_factor`` wall seconds each plant that has been commanded
  is integrated one period with its latest command held, and every state is published
  (stamped with its own sim time); a plant not commanded yet rests at its initial state.
"""

from __future__ import annotations

from typing import Optional, Sequence

from rclpy.clock import Clock as RosClock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .lifecycle import run_node, RunEnd, RunNode
from .parameters import agent_namespace_of, declare_run_parameters
from ..core.errors import ConfigurationError
from ..core.graph import LEADER as LEADER_ID
from ..core.params import follower_max_lag_ticks, PLANT
from ..core.plantsim import PlantSim
from ..ros.headers import to_time
from ..ros.topics import agent_topic, LEADER_NAMESPACE, PLANT_QOS

#: Wall seconds between republications of an unchanged lockstep state.
REPUBLISH_PERIOD_S = 0.5
#: Minimum interval between two warnings about refused commands, [s].
REFUSE_LOG_PERIOD_S = 5.0


class PlantNode(RunNode):
    """The plants of agents ``agent_id`` (or ``first_agent..last_agent``) of a scenario."""

    def __init__(self, global_args: Optional[Sequence[str]] = None, **kwargs) -> None:
        chosen = agent_namespace_of(kwargs, 'plant', global_args, grouped_by='first_agent',
                                    zero_is=LEADER_NAMESPACE)
        if chosen is not None:
            kwargs['namespace'] = chosen
        super().__init__('plant', **kwargs)
        # Every parameter from the run's table (core/params.py): the run-wide ones, agent_id
        # or first_agent..last_agent, the two topics, real_time_factor.
        scenario = declare_run_parameters(self, PLANT)
        ids = self._agent_ids(scenario.n_agents)
        self.sim = PlantSim(scenario, ids, self.get_parameter('seed').value)
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(scenario.simulation.horizon / self.h))
        self.lockstep = follower_max_lag_ticks(self.get_parameter('mode').value) == 0
        self.joints = self.sim.joints
        states = self.get_parameter('state_topic').value
        commands = self.get_parameter('command_topic').value
        several = len(ids) > 1 or self.get_parameter('first_agent').value > 0
        self.state_pubs, self.command_subs = [], []
        for i, a in enumerate(ids):
            self.state_pubs.append(self.create_publisher(
                JointState, self._topic(a, states, several), PLANT_QOS))
            self.command_subs.append(self.create_subscription(
                Float64MultiArray, self._topic(a, commands, several),
                lambda msg, i=i: self.on_command(i, msg), PLANT_QOS))
        self.started = [False] * len(ids)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.timer = self.create_timer(REPUBLISH_PERIOD_S, self._republish, clock=steady)
        else:
            period = self.h / self.get_parameter('real_time_factor').value
            self.timer = self.create_timer(period, self._step_all, clock=steady)
        for i in range(len(ids)):
            self._publish(i)
        self.get_logger().info(
            f'plant{"s" if several else ""} of agent{"s" if several else ""} '
            f'{ids[0] if not several else f"{ids[0]}..{ids[-1]}"} of {scenario.name} '
            f'({scenario.plant.name}, joints {list(self.joints.names)}, {self.sim.joints.m} '
            f'inputs), {"lockstep: one period per command" if self.lockstep else "realtime"}')

    def _agent_ids(self, n_agents: int) -> list:
        first = self.get_parameter('first_agent').value
        last = self.get_parameter('last_agent').value
        if first == 0:
            ids = [self.get_parameter('agent_id').value]
        elif last < first:
            raise ConfigurationError(f'last_agent: {last} is below first_agent {first}')
        else:
            ids = list(range(first, last + 1))
        if ids[-1] > n_agents:
            raise ConfigurationError(f'agent {ids[-1]} is outside 1..{n_agents} of the scenario')
        return ids

    def _topic(self, agent_id: int, name: str, several: bool) -> str:
        if not several:
            return name
        if name.startswith('/') or name.startswith('~'):
            raise ConfigurationError(f'state_topic / command_topic: {name!r} must be relative '
                                     'for several plants in one process')
        return agent_topic(agent_id, name)

    def _publish(self, index: int) -> None:
        names, position, velocity = self.joints.encode(self.sim.x[index])
        msg = JointState(name=list(names), position=position, velocity=velocity)
        msg.header.stamp = to_time(int(self.sim.steps[index]) * self.h)
        agent = self.sim.agent_ids[index]
        msg.header.frame_id = 'leader' if agent == LEADER_ID else f'agent_{agent}'
        self.state_pubs[index].publish(msg)

    def on_command(self, index: int, msg: Float64MultiArray) -> None:
        """Hold an agent's new command; in lockstep, integrate one period with it."""
        reason = self.sim.command(index, msg.data)
        if reason:
            self.get_logger().warning(
                f'refused a command for agent {self.sim.agent_ids[index]}: {reason}',
                throttle_duration_sec=REFUSE_LOG_PERIOD_S)
            return
        self.started[index] = True
        if not self.lockstep:
            return
        if self.sim.steps[index] >= self.last_tick:
            return  # the horizon's state is out; nothing is integrated beyond it
        self.sim.step([index])
        self._publish(index)
        if all(s >= self.last_tick for s in self.sim.steps):
            self.run_end.begin('every plant reached the horizon')

    def _republish(self) -> None:
        for i in range(len(self.state_pubs)):
            self._publish(i)

    def _step_all(self) -> None:
        rows = [i for i, s in enumerate(self.started) if s and self.sim.steps[i] < self.last_tick]
        self.sim.step(rows)
        for i in range(len(self.state_pubs)):
            self._publish(i)
        if all(s >= self.last_tick for s in self.sim.steps):
            self.timer.cancel()
            self.run_end.begin('every plant reached the horizon')


def main(args=None) -> None:
    """Run one agent's plant (``ros2 run mas_sync_ros plant --ros-args -p agent_id:=3``)."""
    run_node(lambda: PlantNode(global_args=args), 'plant', args)


if __name__ == '__main__':
    main()
