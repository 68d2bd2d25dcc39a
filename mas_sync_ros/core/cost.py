"""
What a run will cost, estimated before it starts, and the limits beyond which it is refused.

A scenario can be valid and still ask for a run that does not end on this machine: a failure
rate of 1e15, a cyclic dwell of 1e-12 s, a control period that gives 1e12 ticks.  The link
schedule, the ticks and the records are all known from the scenario before anything runs, so
:func:`estimate` counts them (and the memory they take), and :func:`check_cost` refuses a
run beyond :data:`DEFAULT_LIMITS` with one line that gives the estimate and the option that
raises the limits.  The figures are estimates: the exponential link process's events are its
expected number, the time is :data:`SECONDS_PER_TICK` per tick.  The continuous mode's
solver steps are not known in advance: the simulator counts them against the tick limit
(``simulate(max_steps=...)``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import List, Optional

import numpy as np

from .errors import ScenarioError
from .links import CyclicLinks, ExponentialLinks, ScriptedLinks
from .scenario import Scenario

#: Time of one sampled-simulation tick of up to about 30 agents, [s] (measured on the 2-core
#: development machine: 180-200 us for 3 and 30 agents, 430-690 us for 300-1000 agents).
SECONDS_PER_TICK = 2e-4
#: Time of one tick of a distributed lockstep run, [s] (a bare rclpy barrier of 30 agents ran
#: 125-209 ticks/s here; this package's nodes do more per tick).
LOCKSTEP_SECONDS_PER_TICK = 1e-2
#: Extra time per agent and tick, [s] (the same measurements).
SECONDS_PER_AGENT_TICK = 3e-7
#: Time to draw one link event or cyclic switch (a Python loop step), [s].
SECONDS_PER_LINK_EVENT = 2e-6
#: Bytes a link event takes while the schedule is drawn (Python lists of floats, ints and
#: bools, then the arrays), [bytes].
BYTES_PER_LINK_EVENT = 120
#: Bytes per recorded agent value (float64), times the copies the recorder, the summary and
#: the trace writer hold at once.
BYTES_PER_RECORD_VALUE = 8 * 3
#: Runs longer than this are announced with their estimate before they start, [s].
ANNOUNCE_AFTER_S = 5.0


@dataclass(frozen=True)
class CostLimits:
    """Most ticks, link events and memory [bytes] a run may need without being allowed more."""

    ticks: float = 1e7
    link_events: float = 1e7
    memory_bytes: float = 4.0 * 2**30

    def scaled(self, factor: float) -> 'CostLimits':
        """Return the limits times ``factor``."""
        return replace(self, ticks=self.ticks * factor, link_events=self.link_events * factor,
                       memory_bytes=self.memory_bytes * factor)


#: The limits of ``mas-sync simulate`` and the spawner unless raised with ``--allow-cost``.
DEFAULT_LIMITS = CostLimits()


@dataclass(frozen=True)
class RunCost:
    """
    The estimated size of a run.

    ``ticks``: control periods (0 in continuous mode, which takes as many solver steps as
    it needs); ``link_events``: link changes (and, for cyclic links, graph switches) up to
    the horizon; ``records``: recorded times; ``trace_rows``: rows of the trace (agents + 1
    per record); ``memory_bytes`` and ``seconds``: what they take.
    """

    ticks: float
    link_events: float
    records: float
    trace_rows: float
    memory_bytes: float
    seconds: float

    def text(self) -> str:
        """Return the estimate in one phrase."""
        return (f'{self.ticks:.3g} ticks, {self.link_events:.3g} link events, '
                f'{self.records:.3g} records ({self.trace_rows:.3g} trace rows), about '
                f'{self.memory_bytes / 2**30:.3g} GiB and {_duration(self.seconds)}')

    def excess(self, limits: CostLimits) -> float:
        """Return the factor by which the run exceeds the limits (<= 1: within them)."""
        return max(self.ticks / limits.ticks, self.link_events / limits.link_events,
                   self.memory_bytes / limits.memory_bytes)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f'{seconds:.2g} s'
    if seconds < 7200:
        return f'{seconds / 60:.3g} min'
    return f'{seconds / 3600:.3g} h'


def _link_events(scenario: Scenario, horizon: float) -> float:
    links = scenario.links
    n_arcs = scenario.topology.n_arcs
    if isinstance(links, ExponentialLinks):
        lam, mu = links.failure_rate, links.repair_rate
        # An alternating renewal process changes 2 / (1/lambda + 1/mu) times a second.
        return n_arcs * horizon * 2.0 / (1.0 / lam + 1.0 / mu) + links.initially_broken
    if isinstance(links, CyclicLinks):
        graphs = np.asarray(links.graphs, dtype=bool)
        changes = np.sum(graphs != np.roll(graphs, 1, axis=0)) / len(graphs)
        return horizon / links.dwell * max(1.0, float(changes))
    if isinstance(links, ScriptedLinks):
        return float(len(links.recorded.times))
    return 0.0


def estimate(scenario: Scenario, horizon: Optional[float] = None,
             seconds_per_tick: float = SECONDS_PER_TICK) -> RunCost:
    """
    Estimate the ticks, link events, records, memory and time of a run of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario.
    horizon : float, optional
        The run's length [s] (default: the scenario's).
    seconds_per_tick : float
        Time of a tick [s]: the simulator's, or a distributed run's.

    """
    sim = scenario.simulation
    horizon = sim.horizon if horizon is None else float(horizon)
    n_agents, n = scenario.n_agents, scenario.plant.n
    ticks = horizon / sim.control_period if sim.mode == 'sampled' else 0.0
    records = math.floor(horizon / sim.record_period + 1e-9) + 1
    events = _link_events(scenario, horizon)
    values = records * (n_agents + 1) * (2 * n + 5)
    memory = values * BYTES_PER_RECORD_VALUE + events * BYTES_PER_LINK_EVENT
    steps = ticks if ticks else records + events  # continuous: at least a step per each
    seconds = (steps * (seconds_per_tick + SECONDS_PER_AGENT_TICK * n_agents)
               + events * SECONDS_PER_LINK_EVENT)
    return RunCost(ticks=ticks, link_events=events, records=records,
                   trace_rows=records * (n_agents + 1), memory_bytes=memory, seconds=seconds)


def check_cost(scenario: Scenario, allow: float = 1.0, horizon: Optional[float] = None,
               flag: str = '--allow-cost',
               seconds_per_tick: float = SECONDS_PER_TICK) -> RunCost:
    """
    Return the run's :func:`estimate`; refuse it beyond :data:`DEFAULT_LIMITS` times ``allow``.

    Raises
    ------
    ScenarioError
        One line: what exceeds its limit, the estimate, and the ``flag`` value that allows it.

    """
    if not allow > 0:
        raise ScenarioError(f'{flag}: {allow:g}: give a factor > 0')
    cost = estimate(scenario, horizon, seconds_per_tick)
    limits = DEFAULT_LIMITS.scaled(allow)
    factor = cost.excess(limits)
    if factor > 1.0:
        over: List[str] = []
        if cost.ticks > limits.ticks:
            over.append(f'{cost.ticks:.3g} ticks (limit {limits.ticks:.3g})')
        if cost.link_events > limits.link_events:
            over.append(f'{cost.link_events:.3g} link events (limit {limits.link_events:.3g})')
        if cost.memory_bytes > limits.memory_bytes:
            over.append(f'about {cost.memory_bytes / 2**30:.3g} GiB '
                        f'(limit {limits.memory_bytes / 2**30:.3g} GiB)')
        raise ScenarioError(f'cost: the run needs {" and ".join(over)}: {cost.text()}; '
                            f'{flag} {math.ceil(factor * allow * 10) / 10:g} allows it')
    return cost
