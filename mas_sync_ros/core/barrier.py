"""
The shared clock's decisions, without ROS: when to publish which tick.

A node only moves messages: it hands :class:`TickBarrier` the nodes that reported ready
(:meth:`~TickBarrier.on_ready`), the leader's samples and the follower processes' tick
completions, decoded to ticks and agent ids (:meth:`~TickBarrier.on_leader`,
:meth:`~TickBarrier.on_done`), and its wall-clock timer's wake-ups
(:meth:`~TickBarrier.on_timer`), each with the wall time ``now`` [s] as a number, and it
publishes and logs what each call returns (:class:`BarrierStep`).

Lockstep: tick ``k + 1`` goes out once every participant (0: the leader, 1..N: the agents)
has reported tick ``k``, or ``tick_timeout`` wall seconds after tick ``k`` went out; the
participants still awaited then are skipped (not waited for) until they report a tick at or
after the clock's, so a stopped process that resumes with old samples of the ticks it missed
is not taken as current.  Realtime: the tick is the wall time since t = 0 times the
real-time factor, whatever the participants do.

A completion's frame (one follower process: ``'3'``, or a group: ``'1,2'``) owns the agents
it reports: the first frame to report an agent owns it for the run, and a completion of
another frame that reports it is refused whole (a stray process, a second run).

Start-up: tick 0 goes out once every node the run must hear from has reported ready (or
``start_timeout`` after the clock's start, without them), ``settle_time`` later, and no
earlier than ``start_window`` after the clock's start; the node checks the graph for another
run's writers in between (:attr:`BarrierStep.check_start`) and then starts
(:meth:`~TickBarrier.start`) or stops (:meth:`~TickBarrier.stop`) the barrier.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, FrozenSet, List, Optional, Set, Tuple

from .stepping import INFO, Note, WARNING

#: Participant id of the leader (the agents are 1..N).
LEADER = 0


def _run_nodes_first(name: str) -> Tuple[int, str]:
    """
    Sort key: the run's own nodes (``/monitor``, ``/leader``) before the agents'.

    A run waits for all of them, but a missing monitor is not one agent among thirty: the
    agents' nodes are in their namespaces (``/agent_XX/follower``).
    """
    return name.count('/'), name


@dataclass(frozen=True)
class BarrierConfig:
    """
    What a clock waits for.

    Parameters
    ----------
    n_agents : int
        Agents of the run (participants 1..N; 0 is the leader).
    last_tick : int
        The horizon's tick: the last one published.
    control_period : float
        Sim seconds per tick, [s].
    must_be_ready : frozenset of str
        The nodes that must report ready before tick 0 (their fully qualified names).
    lockstep : bool
        Lockstep (wait for the participants) or realtime (follow the wall clock).
    real_time_factor : float
        Realtime: sim seconds per wall second.
    max_lead_ticks : int
        How far beyond the clock's next tick a participant may report, [ticks]; a report
        further ahead is ignored (the leader's lead bounds every participant's).
    start_timeout : float
        Wall time from the clock's start after which tick 0 goes out without the nodes not
        ready yet, [s].
    settle_time : float
        Wall time from every node being ready to tick 0, [s].
    start_window : float
        Wall time from the clock's start before tick 0 at the earliest, [s].
    ready_topic : str
        Where the nodes report ready (for the log lines only).

    """

    n_agents: int
    last_tick: int
    control_period: float
    must_be_ready: FrozenSet[str]
    lockstep: bool = True
    real_time_factor: float = 1.0
    max_lead_ticks: int = 1
    start_timeout: float = 300.0
    settle_time: float = 1.0
    start_window: float = 0.0
    ready_topic: str = '/ready'


@dataclass
class BarrierStep:
    """What one event led to: ticks to publish, what to log, what to check."""

    #: Ticks to publish on the clock topic now, in order.
    published: List[int] = field(default_factory=list)
    #: Log lines (``throttled``: a repeating one).
    notes: List[Note] = field(default_factory=list)
    #: Start-up is over: the node checks for foreign writers, then calls
    #: :meth:`TickBarrier.start` or :meth:`TickBarrier.stop`.
    check_start: bool = False
    #: A completion refused because another frame owns one of its agents:
    #: ``(frame, agent, owner)``.
    conflict: Optional[Tuple[str, int, str]] = None


class TickBarrier:
    """
    The clock's barrier and start-up: which tick to publish when.

    Parameters
    ----------
    config : BarrierConfig
        What to wait for.
    now : float
        Wall time of the clock's start, [s] (monotonic).

    """

    def __init__(self, config: BarrierConfig, now: float) -> None:
        self.config = config
        #: The newest tick published (-1: not started).
        self.tick = -1
        #: No more ticks: the last one is out, or the run was refused.
        self.done = False
        self.started_wall = float(now)
        #: Wall time every node was ready (or ``start_timeout`` passed), [s].
        self.discovered_wall: Optional[float] = None
        #: Wall time of tick 0 and of the newest tick, [s].
        self.origin_wall: Optional[float] = None
        self.tick_wall = 0.0
        #: Newest tick each participant reported.
        self.last_seen: Dict[int, int] = {}
        #: Participants given up on at a timeout, until they report a current tick.
        self.skipped: Set[int] = set()
        #: Participants whose report of the current tick has not come.
        self.awaited: Set[int] = set()
        #: The frame that reports each agent (the first to claim it).
        self.owner: Dict[int, str] = {}
        #: Completions refused for an agent another frame owns.
        self.foreign_claims = 0
        #: Reports ignored for being too far ahead.
        self.future_samples = 0
        self.ready_nodes: Set[str] = set()
        #: Nodes the run must hear that have been seen in the ROS graph, and since when each
        #: has been absent from it (wall time, [s]) while the start waits.
        self.in_graph: Set[str] = set()
        self.absent_since: Dict[str, float] = {}

    # --- events ---------------------------------------------------------------------------

    def on_ready(self, node: str) -> None:
        """Note a node that reported its endpoints matched (others than the run's: ignored)."""
        if node in self.config.must_be_ready:
            self.ready_nodes.add(node)

    def on_leader(self, tick: int, now: float) -> BarrierStep:
        """Note the leader's sample of ``tick``."""
        step = BarrierStep()
        self._note(LEADER, tick, now, step)
        return step

    def on_done(self, frame: str, agents: Tuple[int, ...], tick: int,
                now: float) -> BarrierStep:
        """Note the completion of ``tick`` by the process ``frame`` reporting ``agents``."""
        step = BarrierStep()
        for a in agents:
            owner = self.owner.setdefault(a, frame)
            if owner != frame:
                self.foreign_claims += 1
                step.conflict = (frame, a, owner)
                return step
        for a in agents:
            self._note(a, tick, now, step)
        return step

    def on_timer(self, now: float, tick_timeout: float) -> BarrierStep:
        """
        Start-up, lockstep timeouts and realtime ticking at wall time ``now`` [s].

        ``tick_timeout``: wall seconds a tick waits for a silent participant, [s].
        """
        step = BarrierStep()
        if self.done:
            return step
        if self.tick < 0:
            self._start_up(now, step)
        elif self.config.lockstep:
            self._try_advance(now, tick_timeout, step)
        else:
            due = int((now - self.origin_wall) * self.config.real_time_factor
                      / self.config.control_period)
            if due > self.tick:
                self._publish(min(due, self.config.last_tick), now, step)
        return step

    def start(self, now: float) -> BarrierStep:
        """Publish tick 0 at wall time ``now`` [s]: t = 0 of a realtime clock."""
        step = BarrierStep()
        self.origin_wall = float(now)
        self._publish(0, now, step)
        return step

    def stop(self) -> None:
        """Publish no more ticks (the run was refused)."""
        self.done = True

    def on_graph(self, present: Set[str], now: float, confirm_s: float) -> List[str]:
        """
        Return the nodes of the run that have left the graph before tick 0 (none after it).

        ``present``: the nodes in the ROS graph now (fully qualified names).  A node the run
        must hear that was in the graph counts as gone once it has been absent for
        ``confirm_s`` wall seconds [s] (a process that ended: its exit took it out of the
        graph; one killed leaves when its lease ends), the run's own nodes first.
        """
        if self.tick >= 0 or self.done:
            return []
        wanted = self.config.must_be_ready
        self.in_graph |= present & wanted
        for name in self.in_graph:
            if name in present:
                self.absent_since.pop(name, None)
            else:
                self.absent_since.setdefault(name, float(now))
        gone = [n for n, t in self.absent_since.items() if now - t >= confirm_s]
        return sorted(gone, key=_run_nodes_first)

    # --- queries --------------------------------------------------------------------------

    def not_ready(self) -> List[str]:
        """Return what the start waits for: the nodes not ready yet, as one line (or none)."""
        missing = self.config.must_be_ready - self.ready_nodes
        if not missing:
            return []
        named = sorted(missing, key=_run_nodes_first)[:3]
        return [f'{self.config.ready_topic} ({len(missing)} nodes not matched yet, e.g. '
                f'{named})']

    # --- internals ------------------------------------------------------------------------

    def _start_up(self, now: float, step: BarrierStep) -> None:
        cfg = self.config
        missing = self.not_ready()
        if missing and now - self.started_wall < cfg.start_timeout:
            step.notes.append(Note(INFO, f'start-up: waiting for {len(missing)}: '
                                         f'{missing[:4]}', throttled=True))
            return
        if self.discovered_wall is None:
            self.discovered_wall = now
            if missing:
                step.notes.append(Note(WARNING, f'starting after '
                                                f'{now - self.started_wall:.2f} s without '
                                                f'{missing}'))
            else:
                step.notes.append(Note(INFO, f'all nodes discovered after '
                                             f'{now - self.started_wall:.2f} s'))
        if now - self.discovered_wall < cfg.settle_time or \
                now - self.started_wall < cfg.start_window:
            return
        step.check_start = True

    def _note(self, src: int, tick: int, now: float, step: BarrierStep) -> None:
        """Participant ``src`` has reported ``tick``; advance if all are in."""
        if tick > self.tick + 1 + self.config.max_lead_ticks:
            # A tick from the future would make the clock stop waiting for this
            # participant for good.
            self.future_samples += 1
            step.notes.append(Note(WARNING, f'participant {src}: ignored a sample of tick '
                                            f'{tick} at clock tick {self.tick} '
                                            f'({self.future_samples} so far)', throttled=True))
            return
        self.last_seen[src] = max(self.last_seen.get(src, -1), tick)
        if tick >= self.tick:
            self.awaited.discard(src)
        # A skipped participant is back once it is current, not when an old sample of the
        # ticks it missed turns up (a process resumed after a stop publishes those first).
        if src in self.skipped and tick >= self.tick:
            self.skipped.discard(src)
            step.notes.append(Note(INFO, f'participant {src} is back at tick {tick}'))
        if self.config.lockstep and not self.awaited:
            # No timeout can matter: nothing is awaited.
            self._try_advance(now, 0.0, step)

    def _try_advance(self, now: float, tick_timeout: float, step: BarrierStep) -> None:
        if self.tick < 0 or self.done:
            return
        if self.awaited:
            if now - self.tick_wall <= tick_timeout:
                return
            waiting = sorted(self.awaited)
            self.skipped.update(waiting)
            step.notes.append(Note(WARNING, f'tick {self.tick}: no sample from {waiting}; '
                                            'going on without them until they publish again'))
        self._publish(self.tick + 1, now, step)

    def _publish(self, tick: int, now: float, step: BarrierStep) -> None:
        self.tick = tick
        self.tick_wall = float(now)
        self.awaited = {s for s in range(self.config.n_agents + 1)
                        if self.last_seen.get(s, -1) < tick and s not in self.skipped}
        step.published.append(tick)
        if tick == self.config.last_tick:
            self.done = True
