"""What a group of followers is made of (GroupSpec) and what one of its ticks did."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from .agent import CATCH_UP_TICKS, HISTORY_TICKS, TickResult
from .design import sampled_design
from .gains import GainDesign, ObserverDesign
from .graph import LEADER as LEADER_ID
from .plants import Plant
from .reachability import ReachabilityConfig
from .scenario import Scenario


@dataclass(frozen=True, eq=False)
class GroupSpec:
    """
    Everything ``M`` hosted followers need, derived once from the scenario.

    The arcs into the hosted agents are listed agent by agent (in ``agent_ids`` order), each
    agent's in the topology's order (``Topology.in_arcs``), so a per-agent sum over them runs
    in the order of a one-agent group.
    """

    agent_ids: Tuple[int, ...]
    plant: Plant
    design: Union[GainDesign, ObserverDesign]
    gain_law: str
    protocol: str
    kappa: float
    gamma0: float
    #: Per-agent gain cap, shape (M,), or None.
    gain_cap: Optional[np.ndarray]
    #: Control period ``h``, [s].
    control_period: float
    substeps: int
    #: Oldest accepted announcement stamp, [s].
    max_age: float
    #: Topology index, receiving agent id and source id (0: the leader) of each arc, (E,).
    arc_index: np.ndarray
    arc_dst: np.ndarray
    arc_src: np.ndarray
    #: Arcs of the whole topology (the length of a link state).
    n_arcs: int
    history_ticks: int = HISTORY_TICKS
    #: Oldest usable sample, [ticks] behind the current one.
    max_delay_ticks: int = 0

    @property
    def size(self) -> int:
        """Return the number of hosted agents ``M``."""
        return len(self.agent_ids)

    @property
    def skip_lag_ticks(self) -> int:
        """Largest lag behind the clock that is replayed rather than skipped, [ticks]."""
        return self.max_delay_ticks + CATCH_UP_TICKS

    @property
    def is_observer(self) -> bool:
        """Whether the agents are local observers (their states are estimates of ``x0``)."""
        return isinstance(self.design, ObserverDesign)

    @property
    def leader_dim(self) -> int:
        """Length of a leader sample: ``n`` (state ``x0``) or ``p`` (output ``y0 = C x0``)."""
        return self.design.output_dim(self.plant.n)

    @property
    def pinned_ids(self) -> Tuple[int, ...]:
        """Hosted agents with a leader arc (sorted)."""
        return tuple(sorted({int(d) for d, s in zip(self.arc_dst, self.arc_src)
                             if s == LEADER_ID}))

    @property
    def outside_sources(self) -> Tuple[int, ...]:
        """Agents outside the group heard by a hosted agent (sorted)."""
        hosted = set(self.agent_ids)
        return tuple(sorted({int(s) for s in self.arc_src
                             if s != LEADER_ID and int(s) not in hosted}))

    def receivers_of(self, src: int) -> Tuple[int, ...]:
        """Hosted agents that hear ``src`` (0: the leader), sorted."""
        return tuple(sorted({int(d) for d, s in zip(self.arc_dst, self.arc_src) if s == src}))

    def sources_of(self, agent_id: int) -> Tuple[int, ...]:
        """In-neighbours of a hosted agent (0: the leader), sorted."""
        return tuple(sorted({int(s) for d, s in zip(self.arc_dst, self.arc_src) if d == agent_id}))

    @staticmethod
    def from_scenario(scenario: Scenario, agent_ids: Sequence[int]) -> 'GroupSpec':
        """
        Build the spec of agents ``agent_ids`` of a scenario in sampled mode.

        Raises
        ------
        ValueError
            If ``agent_ids`` is empty, repeats an id, or holds one outside ``1..N``.

        """
        ids = tuple(int(i) for i in agent_ids)
        n = scenario.n_agents
        if not ids:
            raise ValueError('a group needs at least one agent')
        if len(set(ids)) != len(ids):
            raise ValueError(f'agent ids repeat: {ids}')
        bad = [i for i in ids if not 1 <= i <= n]
        if bad:
            raise ValueError(f'agent_id {bad[0]} is outside 1..{n}')
        sim, ctl, topo = scenario.simulation, scenario.control, scenario.topology
        design, cap, _ = sampled_design(scenario)
        arcs = np.concatenate([topo.in_arcs(i) for i in ids]).astype(np.int64)
        return GroupSpec(
            agent_ids=ids, plant=scenario.plant, design=design, gain_law=ctl.gain,
            protocol=ctl.protocol, kappa=ctl.kappa, gamma0=ctl.gamma0,
            gain_cap=None if cap is None else np.array([float(cap[i - 1]) for i in ids]),
            control_period=sim.control_period, substeps=sim.substeps,
            max_age=ReachabilityConfig.for_hops(scenario.max_hops(), sim.control_period).max_age,
            arc_index=arcs, arc_dst=topo.dst[arcs].astype(np.int64),
            arc_src=topo.src[arcs].astype(np.int64), n_arcs=int(topo.n_arcs),
            max_delay_ticks=int(sim.max_delay_ticks))


@dataclass(frozen=True, eq=False)
class GroupTickResult:
    """What :meth:`GroupCore.control` did at a tick, per hosted agent (arrays of length M)."""

    tick: int
    u: np.ndarray
    gain: np.ndarray
    reachable: np.ndarray
    pinned: np.ndarray
    #: Whether a live input (neighbour or leader) was not current: used late, or absent.
    late: np.ndarray
    #: Receiving agent (local index) of each arc, and which arcs the coupling used and which
    #: were up but had no usable sample, (E,).
    arc_dst: np.ndarray
    arc_used: np.ndarray
    arc_missing: np.ndarray

    # The counts are for logs and tests: computed when asked, not on every tick.
    @cached_property
    def neighbours_used(self) -> np.ndarray:
        """In-neighbours whose sample the coupling used, per agent."""
        return np.bincount(self.arc_dst[self.arc_used], minlength=len(self.gain))

    @cached_property
    def neighbours_missing(self) -> np.ndarray:
        """In-neighbours heard over a live arc that had no usable sample, per agent."""
        return np.bincount(self.arc_dst[self.arc_missing], minlength=len(self.gain))

    def agent(self, index: int) -> TickResult:
        """Return hosted agent ``index``'s result (0..M-1) as one agent's."""
        return TickResult(tick=self.tick, u=self.u[index], gain=float(self.gain[index]),
                          reachable=bool(self.reachable[index]),
                          neighbours_used=int(self.neighbours_used[index]),
                          neighbours_missing=int(self.neighbours_missing[index]),
                          pinned=bool(self.pinned[index]), late=bool(self.late[index]))
