"""
The scenario's plants of ``M`` agents behind ros2_control's interface, without ROS.

What the ``plant`` node runs (one agent, or several in one process): each agent starts at the
scenario's initial state for the seed and is integrated over one control period at a time with
its latest command held, by :func:`~mas_sync_ros.core.integrate.plant_hold`, the code a
follower's own plant and the simulator's sampled mode use.  Agent 0 is the leader's plant:
``x0' = A x0 + f(x0)`` from the leader's initial state, with no input (a command is empty).
In lockstep the node steps an agent once per command it receives (the state after ``k``
commands is the state of tick ``k``); in real time it steps every agent on its own timer.
"""

from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

from .graph import LEADER as LEADER_ID
from .integrate import plant_hold
from .joints import JointMap
from .scenario import Scenario


class PlantSim:
    """
    Plants of agents ``agent_ids`` of a scenario, at their initial states for ``seed``.

    Attributes
    ----------
    x : ndarray, shape (M, n)
        The states now.
    u : ndarray, shape (M, m)
        The commands held (zeros until one comes).
    steps : ndarray of int, shape (M,)
        Periods integrated so far per agent: the tick of its state.

    """

    def __init__(self, scenario: Scenario, agent_ids: Sequence[int], seed: int) -> None:
        plant = scenario.plant
        self.agent_ids = tuple(int(a) for a in agent_ids)
        #: Whether this is the leader's plant (agent 0): no input, the leader's initial state.
        self.leader = self.agent_ids == (LEADER_ID,)
        if self.leader:
            self.x = np.array([scenario.initial.leader], dtype=float)
            self.joints = JointMap.for_leader(plant)
            self._b_t = np.zeros((0, plant.n))
        else:
            bad = [a for a in self.agent_ids if not 1 <= a <= scenario.n_agents]
            if bad:
                raise ValueError(f'agent_id {bad[0]} is outside 1..{scenario.n_agents} (0: '
                                 "the leader's plant, alone in its process)")
            xs = scenario.initial.follower_states(scenario.n_agents, seed)
            self.x = np.array(xs[[a - 1 for a in self.agent_ids]], dtype=float)
            self.joints = JointMap.for_plant(plant)
            self._b_t = plant.B.T
        self.u = np.zeros((len(self.agent_ids), self.joints.m))
        self.steps = np.zeros(len(self.agent_ids), dtype=np.int64)
        self.period = scenario.simulation.control_period
        self.substeps = scenario.simulation.substeps
        self._a_t = plant.A.T
        self._f = plant.nonlinearity
        #: Commands refused per agent (wrong length, non-finite), by reason.
        self.refused = [{} for _ in self.agent_ids]
        self.commands = np.zeros(len(self.agent_ids), dtype=np.int64)

    def command(self, index: int, data: Sequence[float]) -> Optional[str]:
        """Hold agent ``index``'s new command; return None, or why it was refused."""
        try:
            u = self.joints.read_command(data)
        except ValueError as err:
            reason = getattr(err, 'reason', 'malformed')
            self.refused[index][reason] = self.refused[index].get(reason, 0) + 1
            return reason
        self.u[index] = u
        self.commands[index] += 1
        return None

    def step(self, rows: Optional[Sequence[int]] = None) -> None:
        """Integrate rows ``rows`` (default: all) over one period with their commands held."""
        rows = np.arange(len(self.agent_ids)) if rows is None else np.asarray(rows, dtype=int)
        if rows.size == 0:
            return
        v = self.u[rows] @ self._b_t
        with np.errstate(over='ignore', invalid='ignore'):
            x_next = plant_hold(self._a_t, self._f, self.x[rows], v, self.period,
                                self.substeps)
        self.x[rows] = x_next
        self.steps[rows] += 1
