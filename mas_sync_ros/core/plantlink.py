"""
A follower's external plants as it sees them: newest states, ages, silence, commands; no ROS.

With ``plant:=external`` a follower integrates nothing: each hosted agent's state comes from
its plant as a joint state (:class:`~mas_sync_ros.core.joints.JointMap` decodes it) and its
input goes back as a command.  :class:`PlantLinks` holds, per hosted agent, the newest state
received and when, and the counts a run reports: states received, late, refused by reason,
silent intervals, commands sent (and clipped).  The stepper
(:class:`~mas_sync_ros.core.stepping.GroupStepper`) asks it at each tick for the states to
use and hands it each tick's ``u``.

Timing:

* **lockstep** (the clock waits): the state of tick ``k`` is the one stamped ``t_k`` (the
  ``plant`` node steps once per command and stamps its state so); the tick waits for it.
* **realtime**: the newest state, whenever it came; its age is the number of clock ticks
  since it came, and one older than ``late_ticks`` is counted late.

In both, a plant from which no state has come for ``timeout_s`` wall seconds is *silent*: its
agent gets a zero command (the safe hold) and its newest state stands, one warning says so,
and the interval is counted (a run with one is degraded).  The first state that comes ends
the interval and the agent goes on with it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .joints import JointMap, JointStateRefused
from .params import DEFAULT_LATE_TICKS, DEFAULT_PLANT_TIMEOUT_S


@dataclass(frozen=True)
class PlantLinkConfig:
    """
    How a follower treats its external plants.

    Parameters
    ----------
    joints : JointMap
        The plant's joints and input (and the command's saturation).
    lockstep : bool
        Whether the state of each tick is waited for (the lockstep clock), else the newest
        one is used.
    control_period : float
        ``h``, [s]: a lockstep state of tick ``k`` is stamped ``k h``.
    late_ticks : int
        Age beyond which a state used is counted late, [control periods].
    timeout_s : float
        Wall time without a state after which a plant is silent, [s].
    topics : tuple of str
        Each hosted agent's state topic, for the log lines.

    """

    joints: JointMap
    lockstep: bool
    control_period: float
    late_ticks: int = DEFAULT_LATE_TICKS
    timeout_s: float = DEFAULT_PLANT_TIMEOUT_S
    topics: Tuple[str, ...] = ()


class PlantLinks:
    """
    The external plants of ``M`` hosted agents (rows in the group's order).

    Parameters
    ----------
    agent_ids : sequence of int
        The hosted agents.
    config : PlantLinkConfig
        How to treat them; a plant that has not spoken yet is waited for from the first
        tick that needs its state.

    """

    def __init__(self, agent_ids: Sequence[int], config: PlantLinkConfig) -> None:
        m = len(agent_ids)
        self.agent_ids = tuple(int(a) for a in agent_ids)
        self.config = config
        self.x: List[Optional[np.ndarray]] = [None] * m
        #: Lockstep: the tick of the newest state's stamp; realtime: the clock tick it came at.
        self.state_tick = np.full(m, -1, dtype=np.int64)
        #: Wall time the newest state came (or the first wait for one), [s]; NaN: neither.
        self.heard_wall = np.full(m, np.nan)
        self.silent = np.zeros(m, dtype=bool)
        # When each silent row's newest state had come as it fell silent, [s, wall].
        self._silent_since = np.full(m, np.inf)
        self._wait_tick, self._wait_start = -1, 0.0
        self.received = np.zeros(m, dtype=np.int64)
        self.used = np.zeros(m, dtype=np.int64)
        self.late = np.zeros(m, dtype=np.int64)
        self.max_age_ticks = np.zeros(m, dtype=np.int64)
        self.refused: List[Counter] = [Counter() for _ in range(m)]
        self.silent_intervals = np.zeros(m, dtype=np.int64)
        #: Ticks at which the agent was held at zero because its plant was silent.
        self.held_ticks = np.zeros(m, dtype=np.int64)
        self.commands_sent = np.zeros(m, dtype=np.int64)
        self.commands_clipped = np.zeros(m, dtype=np.int64)

    # --- states in ------------------------------------------------------------------------

    def offer(self, index: int, names: Sequence[str], position: Sequence[float],
              velocity: Sequence[float], stamp_s: float, clock_tick: int,
              wall: float) -> Optional[str]:
        """
        Take a joint state of hosted agent ``index``; return None, or why it was refused.

        ``stamp_s`` is the message's header stamp [s] (lockstep: it names the tick),
        ``clock_tick`` the shared clock's tick now and ``wall`` the wall time [s].
        """
        try:
            x = self.config.joints.decode(names, position, velocity)
        except JointStateRefused as err:
            self.refused[index][err.reason] += 1
            return err.reason
        self.received[index] += 1
        if self.config.lockstep:
            tick = int(round(stamp_s / self.config.control_period))
            if self.x[index] is not None and tick <= self.state_tick[index]:
                # A republication (or an older state): no news, and no sign of life either
                # (a plant that republishes but does not step is silent all the same).
                return None
        else:
            tick = int(clock_tick)
        self.x[index] = x
        self.state_tick[index] = tick
        self.heard_wall[index] = wall
        return None

    def count_refused(self, index: int, reason: str) -> str:
        """Count a message of agent ``index``'s plant that could not be read at all."""
        self.refused[index][reason] += 1
        return reason

    # --- the tick -------------------------------------------------------------------------

    def _current(self, index: int, k: int) -> bool:
        if self.x[index] is None:
            return False
        return not self.config.lockstep or self.state_tick[index] == k

    def pending(self, k: int, wall: float) -> Tuple[List[int], List[int]]:
        """
        Return the rows still awaited for tick ``k``, and the rows that fell silent just now.

        A row is awaited when its state for the tick (lockstep: stamped ``t_k``; realtime:
        any) has not come and its plant has not been silent for ``timeout_s``; a row past
        that becomes silent here (once per interval).  A silent row that has spoken since
        is silent no more (see :meth:`take`).
        """
        waiting, fell = [], []
        if k != self._wait_tick:
            self._wait_tick, self._wait_start = k, wall
        # Lockstep: the timeout runs from the start of this tick's wait, not from the state
        # before (a tick whose neighbours took seconds on a loaded machine is no silence).
        since = self._wait_start if self.config.lockstep else -np.inf
        for i in range(len(self.x)):
            if self.silent[i]:
                continue
            if np.isnan(self.heard_wall[i]):
                self.heard_wall[i] = wall  # the first wait: the timeout runs from here
            if wall - max(self.heard_wall[i], since) > self.config.timeout_s:
                self.silent[i] = True
                self._silent_since[i] = self.heard_wall[i]
                self.silent_intervals[i] += 1
                fell.append(i)
            elif not self._current(i, k):
                waiting.append(i)
        return waiting, fell

    def take(self, k: int, clock_tick: int) -> Tuple[np.ndarray, np.ndarray, List[int]]:
        """
        Return the rows whose state tick ``k`` uses, those states, and the rows back from silence.

        Each row with a state: its newest (lockstep: a silent plant's newest whatever its
        stamp, which ends the silence only if it came after the silence began).  Ages and
        late states are counted here, in ticks of the shared clock (realtime).
        """
        rows, states, back = [], [], []
        for i, x in enumerate(self.x):
            if x is None:
                continue
            if self.silent[i]:
                if self._spoke_since_silent(i):
                    self.silent[i] = False
                    back.append(i)
                else:
                    continue
            rows.append(i)
            states.append(x)
            self.used[i] += 1
            if not self.config.lockstep:
                age = max(0, int(clock_tick) - int(self.state_tick[i]))
                self.max_age_ticks[i] = max(self.max_age_ticks[i], age)
                if age > self.config.late_ticks:
                    self.late[i] += 1
        n = self.config.joints.n
        return (np.array(rows, dtype=np.int64),
                np.array(states, dtype=float).reshape(len(rows), n), back)

    def _spoke_since_silent(self, index: int) -> bool:
        # heard_wall moves only when a state is accepted: a later one ends the silence.
        return self._silent_since[index] < self.heard_wall[index]

    # --- commands out ---------------------------------------------------------------------

    def commands(self, u: Optional[np.ndarray]) -> List[list]:
        """
        Return each row's command ``data`` for a tick's ``u (M, m)`` (None: no input at all).

        A silent row gets zeros (the safe hold); every value is finite and within the
        saturation.  Counted as sent.
        """
        joints = self.config.joints
        out = []
        for i in range(len(self.x)):
            row = None if (u is None or self.silent[i]) else u[i]
            if self.silent[i]:
                self.held_ticks[i] += 1
            data, clipped = joints.command(row)
            self.commands_clipped[i] += clipped
            self.commands_sent[i] += 1
            out.append(data)
        return out

    def statistics(self, index: int) -> Dict[str, object]:
        """Return row ``index``'s counts, as the statistics file's ``plant`` entry."""
        topics = self.config.topics
        return {'topic': topics[index] if index < len(topics) else '',
                'states_received': int(self.received[index]),
                'states_used': int(self.used[index]),
                'late': int(self.late[index]),
                'max_age_ticks': int(self.max_age_ticks[index]),
                'refused': dict(self.refused[index]),
                'silent_intervals': int(self.silent_intervals[index]),
                'held_ticks': int(self.held_ticks[index]),
                'commands_sent': int(self.commands_sent[index]),
                'commands_clipped': int(self.commands_clipped[index])}
