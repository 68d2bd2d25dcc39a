"""
A stand-in for robots under ros2_control: what a follower with ``plant:=external`` drives.

Not the project's plant node: per agent it publishes ``/agent_XX/joint_states``
(``sensor_msgs/JointState``) and takes ``/agent_XX/effort_controller/commands``
(``std_msgs/Float64MultiArray``) with rclpy's *system default* QoS, as
``joint_state_broadcaster`` and ``JointGroupEffortController`` do; its joints come in the
reverse order with an extra joint (``gripper``) beside them; it starts from its own initial
states (the scenario's distribution, another seed), integrates with its own method (explicit
midpoint steps of 1 ms) on its own wall-clock timer (``--rate``), holds still until its first
command, and stamps with its own clock.  Faults on request: ``--silent A:T0:T1`` stops agent
A's joint states from T0 to T1 wall seconds after the first command (its commands are still
read); ``--malformed A:K`` makes every K-th joint state of agent A carry a NaN, and every
2K-th lack a joint.  Agent 0 in ``--agents`` (``0-4``) is the leader's robot: it publishes
``/leader/joint_states`` from the leader's initial state moved by ``LEADER_OFFSET``, integrates
``x0' = A x0 + f(x0)`` (no input) and holds still until the leader's first (empty) command.
Every command received is appended to ``OUT/commands.jsonl``
(``{"agent", "t", "data"}``, t in wall seconds after the first command), and the initial
states to ``OUT/initial.json``.

``python stand_in.py --scenario paper_motors_4 --agents 1-4 --out DIR [--rate HZ] ...``
"""

import argparse
import json
from pathlib import Path
import signal
import sys
import time

from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_system_default
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

#: The stand-in's own integration step, [s].
STEP_S = 0.001
#: Seed of its own initial states (the scenario's distribution).
OWN_SEED = 99
#: The leader's robot starts this far from the scenario's leader state (each state).
LEADER_OFFSET = 0.05


def _span(text):
    a, _, b = text.partition('-')
    return list(range(int(a), int(b or a) + 1))


class StandIn(Node):
    """The robots of ``agents``: a plant each, behind ros2_control's two topics."""

    def __init__(self, args):
        super().__init__('ros2_control_stand_in', start_parameter_services=False)
        sc = load_scenario(args.scenario)
        self.plant = sc.plant
        self.agents = _span(args.agents)
        states = sc.initial.follower_states(sc.n_agents, OWN_SEED)
        self.x = np.array([np.asarray(sc.initial.leader, dtype=float) + LEADER_OFFSET if a == 0
                           else states[a - 1] for a in self.agents])
        self.u = np.zeros((len(self.agents), self.plant.m))
        self.out = Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / 'initial.json').write_text(json.dumps(
            {str(a): self.x[i].tolist() for i, a in enumerate(self.agents)}))
        self.log = open(self.out / 'commands.jsonl', 'a')
        self.silent = {}
        for spec in args.silent or ():
            a, t0, t1 = spec.split(':')
            self.silent[int(a)] = (float(t0), float(t1))
        self.malformed = {}
        for spec in args.malformed or ():
            a, k = spec.split(':')
            self.malformed[int(a)] = int(k)
        self.first = None
        self.sent = [0] * len(self.agents)
        self.pubs, self.subs = [], []
        for i, a in enumerate(self.agents):
            ns = '/leader' if a == 0 else f'/agent_{a:02d}'
            self.pubs.append(self.create_publisher(JointState, f'{ns}/joint_states',
                                                   qos_profile_system_default))
            self.subs.append(self.create_subscription(
                Float64MultiArray, f'{ns}/effort_controller/commands',
                lambda msg, i=i: self.on_command(i, msg), qos_profile_system_default))
        self.last = time.monotonic()
        self.timer = self.create_timer(1.0 / args.rate, self.tick)

    def on_command(self, i, msg):
        now = time.monotonic()
        if self.first is None:
            self.first = now
            self.last = now
        if self.agents[i] != 0:  # the leader's robot has no input
            self.u[i] = np.array(msg.data, dtype=float)
        self.log.write(json.dumps({'agent': self.agents[i], 't': now - self.first,
                                   'data': list(msg.data)}) + '\n')
        self.log.flush()

    def _rhs(self, x):
        return x @ self.plant.A.T + self.plant.nonlinearity(x) + self.u @ self.plant.B.T

    def tick(self):
        now = time.monotonic()
        if self.first is not None:
            steps = int(round((now - self.last) / STEP_S))
            for _ in range(steps):  # explicit midpoint, the command held
                mid = self.x + 0.5 * STEP_S * self._rhs(self.x)
                self.x = self.x + STEP_S * self._rhs(mid)
            self.last += steps * STEP_S
        since = None if self.first is None else now - self.first
        for i, a in enumerate(self.agents):
            window = self.silent.get(a)
            if window and since is not None and window[0] <= since < window[1]:
                continue
            self.pubs[i].publish(self._message(i, a))

    def _message(self, i, a):
        joints = list(self.plant.joints)[::-1]
        names = [j.name for j in joints] + ['gripper']
        position = [float(self.x[i, j.position]) for j in joints] + [0.0]
        has_velocity = any(j.velocity is not None for j in joints)
        velocity = ([float(self.x[i, j.velocity]) if j.velocity is not None else 0.0
                     for j in joints] + [0.0]) if has_velocity else []
        self.sent[i] += 1
        every = self.malformed.get(a)
        if every and self.sent[i] % (2 * every) == 0:
            names, position = names[1:], position[1:]  # a joint missing
            velocity = velocity[1:]
        elif every and self.sent[i] % every == 0:
            position[0] = float('nan')
        msg = JointState(name=names, position=position, velocity=velocity)
        msg.header.stamp = self.get_clock().now().to_msg()
        return msg


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--scenario', required=True)
    p.add_argument('--agents', required=True)
    p.add_argument('--out', required=True)
    p.add_argument('--rate', type=float, default=200.0)
    p.add_argument('--silent', action='append')
    p.add_argument('--malformed', action='append')
    p.add_argument('--duration', type=float, default=300.0)
    args = p.parse_args()
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = StandIn(args)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + args.duration
    try:
        while not stop and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.log.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
