"""
Records of a distributed run assembled from the samples that arrive, without ROS.

The monitor node hears the leader's and every agent's samples of the recorded ticks, in any
order and from many writers; :class:`RecordAssembler` turns them into the run's records, in
tick order, each once: a record is complete when the leader's sample and every agent's are
in, and is given up waiting for (written with the agents that did report) once the leader is
:attr:`RecordingConfig.gap_records` records further.  It counts each agent's missing records
and keeps the late-tick counts the agents send with their samples, the figures of
``summary.json``'s ``missing_records`` and ``lateness``.  The node only decodes, checks and
writes (``core/tracefile.py``'s :class:`~mas_sync_ros.core.tracefile.TraceRecord` of each
:class:`Assembled`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import numpy as np

#: A record is written without the agents still missing once the leader is this many
#: records further (they are then counted missing).
GAP_RECORDS = 20


@dataclass(frozen=True)
class RecordingConfig:
    """
    Which ticks a run records.

    Parameters
    ----------
    n_agents : int
        Agents 1..N.
    every : int
        Ticks between two records (``record_period / control_period``).
    last_record : int
        Tick of the run's final record.
    gap_records : int
        Records the leader may be ahead before a record is written incomplete.

    """

    n_agents: int
    every: int
    last_record: int
    gap_records: int = GAP_RECORDS

    def __post_init__(self) -> None:
        if self.n_agents < 1 or self.every < 1 or self.last_record < 0 or self.gap_records < 1:
            raise ValueError(f'invalid recording configuration: {self}')


#: What an agent reported at a record: state ``(n,)``, applied gain, believed reachable.
Report = Tuple[np.ndarray, float, bool]


@dataclass(frozen=True)
class Assembled:
    """One record ready to write: its tick, the leader's state, and who reported what."""

    tick: int
    x0: np.ndarray
    reports: Dict[int, Report]
    #: Whether every agent reported.
    complete: bool


class RecordAssembler:
    """
    Collect the samples of recorded ticks into records, in tick order (see the module).

    Parameters
    ----------
    config : RecordingConfig
        The recorded ticks.

    """

    def __init__(self, config: RecordingConfig) -> None:
        self.config = config
        #: The next record to write (the ones before it are written).
        self.next_tick = 0
        self._leader: Dict[int, np.ndarray] = {}
        self._agents: Dict[int, Dict[int, Report]] = {}
        #: Per agent (index i = agent i + 1): records written without it.
        self.missing = np.zeros(config.n_agents, dtype=np.int64)
        #: Per agent: the newest tick heard, and the agent's own count of late ticks before it.
        self.agent_tick = np.zeros(config.n_agents, dtype=np.int64)
        self.agent_late = np.zeros(config.n_agents, dtype=np.int64)
        #: Whether the final record was written with every agent in it.
        self.final_complete = False

    def wants(self, tick: int) -> bool:
        """Whether a sample of ``tick`` can still go into a record."""
        return tick % self.config.every == 0 and tick >= self.next_tick

    def add_leader(self, tick: int, x0: np.ndarray) -> List[Assembled]:
        """Take the leader's sample of ``tick``; return the records now ready, in order."""
        if self.wants(tick):
            self._leader[tick] = x0
        return self._ready()

    def add_agent(self, agent_id: int, tick: int, report: Report,
                  late_ticks: int) -> List[Assembled]:
        """
        Take agent ``agent_id``'s sample of ``tick`` (``late_ticks``: its count before it).

        Returns the records now ready, in order.  Only a tick still wanted counts (a
        second report of one tick replaces the first); the late count is kept from the
        agent's newest such sample (the sender's own count through ``tick - 1``).
        """
        if not self.wants(tick):
            return []
        i = agent_id - 1
        if tick > self.agent_tick[i]:
            self.agent_tick[i] = tick
            self.agent_late[i] = min(late_ticks, tick)
        self._agents.setdefault(tick, {})[agent_id] = report
        return self._ready()

    def _ready(self) -> List[Assembled]:
        out: List[Assembled] = []
        cfg = self.config
        newest = max(self._leader) if self._leader else -1
        while self.next_tick in self._leader:
            k = self.next_tick
            got = self._agents.get(k, {})
            if len(got) < cfg.n_agents and newest < k + cfg.gap_records * cfg.every:
                break
            out.append(self._emit(k, self._leader.pop(k), self._agents.pop(k, {})))
            self.next_tick = k + cfg.every
            if k >= cfg.last_record and len(got) == cfg.n_agents:
                self.final_complete = True
        return out

    def _emit(self, tick: int, x0: np.ndarray, reports: Dict[int, Report]) -> Assembled:
        present = np.zeros(self.config.n_agents, dtype=bool)
        present[[a - 1 for a in reports]] = True
        self.missing += ~present
        return Assembled(tick, x0, reports, bool(present.all()))

    def drain(self) -> List[Assembled]:
        """At the end: every record the leader's samples allow, with whoever reported."""
        out = [self._emit(k, self._leader[k], self._agents.get(k, {}))
               for k in sorted(self._leader) if k >= self.next_tick]
        if out:
            self.next_tick = out[-1].tick + self.config.every
        self._leader.clear()
        self._agents.clear()
        return out

    def lateness(self) -> Dict[str, object]:
        """
        How late the run was: agent-ticks at which a live input was late or absent.

        From the counts the agents send with their samples (skipped ticks included), over
        the ticks each agent got through: ``agent_ticks``, ``late_or_missing``, ``fraction``
        (None before any tick), ``late_ticks`` per agent.
        """
        ticks = int(self.agent_tick.sum())
        late = int(self.agent_late.sum())
        return {'agent_ticks': ticks, 'late_or_missing': late,
                'fraction': late / ticks if ticks else None,
                'late_ticks': [int(v) for v in self.agent_late]}

    def late_fraction(self) -> Optional[float]:
        """Late or missing agent-ticks over all so far (None before any tick)."""
        ticks = int(self.agent_tick.sum())
        return int(self.agent_late.sum()) / ticks if ticks else None
