"""
The per-tick state machine of a follower (or of a group of followers), without ROS.

A node only moves messages: it hands :class:`GroupStepper` the shared clock's ticks
(:meth:`~GroupStepper.on_clock`), link states (:meth:`~GroupStepper.on_links`), samples of
outside in-neighbours and of the leader (:meth:`~GroupStepper.on_sample`,
:meth:`~GroupStepper.on_leader`) and its deadline timer's wake-ups
(:meth:`~GroupStepper.on_deadline`), and publishes what each call returns
(:class:`StepOutput`).  One agent is the case ``M = 1`` of a
:class:`~mas_sync_ros.core.group.GroupCore`.

Per tick ``k`` (at most the clock's tick and the horizon's):

1. wait for the link state in effect at ``t_k`` (or ``sample_timeout``): each state says until
   when it holds, so a follower knows that the next one is due;
2. if a hosted agent's leader arc is up, wait for the leader's tick-``k`` sample (or the
   deadline); then announce and publish every hosted agent's sample of tick ``k``;
3. wait for the tick-``k`` samples of every live outside in-neighbour that is not known to be
   silent (or the deadline); a neighbour that missed a lockstep deadline is silent, not
   waited for again until it publishes;
4. control: ``u_k``, one period of integration, tick ``k + 1``.

The deadline is ``sample_timeout`` wall seconds from the start of a wait, or, with
``max_lag_ticks > 0`` (a realtime clock), the clock being that many ticks ahead.  In lockstep
(``max_lag_ticks`` 0) the wait for a tick's samples does not time out while the clock is
still at that tick: the clock is then waiting for their senders itself, and a sample merely
slow on a starved machine is not given up (``sample_timeout`` runs once the clock has moved
past the tick).  A group more
than :attr:`~mas_sync_ros.core.groupspec.GroupSpec.skip_lag_ticks` behind the clock skips ahead
open loop (:meth:`~mas_sync_ros.core.group.GroupCore.skip_to`).  With the lockstep clock this
is the sampled contract of :mod:`mas_sync_ros.core.simulate`.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
import time
from typing import Callable, List, Optional, Sequence

import numpy as np

from .agent import Sample
from .group import GroupCore
from .groupspec import GroupTickResult
from .plantlink import PlantLinks
from .reachability import TIME_TOLERANCE_S

#: Severities of a :class:`Note`.
INFO = 'info'
WARNING = 'warning'


#: Largest step of the shared clock a node follows at once, [s].  A realtime clock that was
#: descheduled steps several ticks; a stray or forged ``/clock`` message far ahead must not
#: make the leader publish, and the followers run, every tick up to there at once.  A larger
#: step is followed once a second tick confirms it (a node cut off from the clock for longer
#: rejoins at the clock's tick).
MAX_CLOCK_STEP_S = 2.0


class ClockGuard:
    """
    Which ticks of ``/clock`` a node follows.

    Never one outside the run (``0..last_tick``); ticks at most :data:`MAX_CLOCK_STEP_S`
    beyond the newest followed one at once; a larger step only when the next tick confirms it
    (lies at or after it, within the same step limit).  The first tick may be any tick of the
    run: a node that joins a run under way sees the current one.

    Parameters
    ----------
    control_period : float
        Period of a tick, [s].
    last_tick : int
        The horizon's tick.

    """

    def __init__(self, control_period: float, last_tick: int) -> None:
        self.max_step = int(round(MAX_CLOCK_STEP_S / control_period))
        self.last_tick = int(last_tick)
        self.tick = -1
        self._candidate: Optional[int] = None
        #: Ticks refused so far (outside the run, or an unconfirmed step).
        self.refused = 0

    def accept(self, tick: int) -> bool:
        """Whether to follow the clock to ``tick`` (False also for an old tick)."""
        if not 0 <= tick <= self.last_tick:
            self.refused += 1
            return False
        if self.tick < 0 or self.tick <= tick <= self.tick + self.max_step:
            self.tick = max(self.tick, tick)
            self._candidate = None
            return True
        if tick < self.tick:
            return False  # an old tick: nothing to do
        cand = self._candidate
        if cand is not None and cand <= tick <= cand + self.max_step:
            self.tick, self._candidate = tick, None
            return True
        self._candidate = tick
        self.refused += 1
        return False


class LinkTable:
    """
    Link states by effective time, as received from the fault injector.

    A state may say until when it holds (the schedule's next event,
    :attr:`~mas_sync_ros.core.links.LinkChange.until`): from then on the state held is not
    the one in effect, and :meth:`holds_at` tells so; one that does not say holds until a
    later one comes.
    """

    def __init__(self) -> None:
        self._times: List[float] = []
        self._states: List[np.ndarray] = []
        self._until: List[Optional[float]] = []

    def __len__(self) -> int:
        return len(self._times)

    def add(self, effective_time: float, live: np.ndarray,
            until: Optional[float] = None) -> None:
        """Insert or replace the state effective from ``effective_time`` [s], to ``until``."""
        i = bisect.bisect_left(self._times, effective_time - TIME_TOLERANCE_S)
        if i < len(self._times) and abs(self._times[i] - effective_time) <= TIME_TOLERANCE_S:
            self._states[i] = live
            self._until[i] = until
            return
        self._times.insert(i, effective_time)
        self._states.insert(i, live)
        self._until.insert(i, until)

    def state_at(self, t: float) -> Optional[np.ndarray]:
        """State in effect at ``t`` [s] (None before the first known state)."""
        i = bisect.bisect_right(self._times, t + TIME_TOLERANCE_S)
        return None if i == 0 else self._states[i - 1]

    def holds_at(self, t: float) -> bool:
        """Whether the state :meth:`state_at` returns is known to be the one in effect at ``t``."""
        i = bisect.bisect_right(self._times, t + TIME_TOLERANCE_S)
        if i == 0:
            return False
        until = self._until[i - 1]
        # An event at a tick's time is in effect at that tick.
        return until is None or t + TIME_TOLERANCE_S < until

    def due_at(self, t: float) -> Optional[float]:
        """Return when the state after the one in effect at ``t`` [s] was due, or None."""
        i = bisect.bisect_right(self._times, t + TIME_TOLERANCE_S)
        return None if i == 0 else self._until[i - 1]

    def prune(self, before: float) -> None:
        """Forget states superseded before ``before`` [s] (keeps the one in effect then)."""
        i = bisect.bisect_right(self._times, before + TIME_TOLERANCE_S) - 1
        if i > 0:
            del self._times[:i]
            del self._states[:i]
            del self._until[:i]


@dataclass(frozen=True)
class StepperConfig:
    """
    How a stepper waits.

    Parameters
    ----------
    last_tick : int
        The horizon's tick: its samples are published, nothing is integrated beyond it.
    sample_timeout_s : float
        Wall time to wait for a tick's inputs before going on without them, [s]; in
        lockstep counted from the clock's moving past the tick (see ``_timed_out``).
    max_lag_ticks : int
        Go on without waiting once the clock is this many ticks ahead; 0 waits (lockstep).
    leader_lead_ticks : int
        How far ahead of the clock the leader may publish, [ticks] (accepted beyond the next).

    """

    last_tick: int
    sample_timeout_s: float = 1.0
    max_lag_ticks: int = 0
    leader_lead_ticks: int = 1


@dataclass(frozen=True)
class Published:
    """A hosted agent's sample to publish, with what its message carries besides."""

    agent_id: int
    sample: Sample
    #: The gain applied at the previous tick (NaN before the first control step).
    gain: float
    #: Ticks so far with a late or absent live input, skipped ticks included.
    late_ticks: int


@dataclass(frozen=True)
class Note:
    """Something the node should log (``throttled``: a repeating warning)."""

    level: str
    text: str
    throttled: bool = False


@dataclass
class StepOutput:
    """What one event led to."""

    published: List[Published] = field(default_factory=list)
    controlled: List[GroupTickResult] = field(default_factory=list)
    notes: List[Note] = field(default_factory=list)
    #: Whether inputs are still awaited (the node runs its deadline timer only then).
    waiting: bool = False
    #: Why the offered input was rejected (None: accepted, or not an input event).
    rejected: Optional[str] = None
    #: External plants: each tick's commands, one ``data`` list per hosted agent (without a
    #: ``command`` callback, see :class:`GroupStepper`).
    commands: List[List[list]] = field(default_factory=list)


class GroupStepper:
    """
    Drive a :class:`~mas_sync_ros.core.group.GroupCore` from clock, link, sample and timer events.

    Parameters
    ----------
    core : GroupCore
        The hosted agents.
    config : StepperConfig
        How to wait; :attr:`config` may be replaced while running (a changed timeout).
    wall_time : callable, optional
        Monotonic wall seconds, read only when a deadline matters (default
        ``time.monotonic``); every event may also pass ``now`` itself.
    send : callable, optional
        Takes a tick's samples the moment they are announced, before the same event goes on
        to integrate the tick (a node sends them, and its tick completion, at once: the
        others and the lockstep clock need not wait for this agent's control step).  Without
        it (the default) they are returned in :attr:`StepOutput.published`.
    plants : PlantLinks, optional
        The hosted agents' external plants (``plant:=external``; the core is then made
        ``external``): before a tick is announced, its states are taken from them (waited
        for in lockstep), and each tick's ``u`` goes to them as commands.
    command : callable, optional
        Takes a tick's commands (one ``data`` list per hosted agent) the moment they are
        computed; without it they are returned in :attr:`StepOutput.commands`.

    """

    def __init__(self, core: GroupCore, config: StepperConfig,
                 wall_time: Callable[[], float] = time.monotonic,
                 send: Optional[Callable[[List[Published]], None]] = None,
                 plants: Optional[PlantLinks] = None,
                 command: Optional[Callable[[List[list]], None]] = None) -> None:
        self.core = core
        self._send = send
        self.plants = plants
        self._command = command
        self._plant_tick = -1
        self.config = config
        self.links = LinkTable()
        self.clock_tick = -1
        self.announced = False
        self.waiting = False
        self.waiting_since: Optional[float] = None
        self.last_gain = np.full(core.spec.size, np.nan)
        #: Outside agents that missed a deadline: not waited for again until they publish.
        self.silent = set()
        #: Link states that came after a tick at or after their effective time had used an
        #: older, different state (see :meth:`on_links`); the newest tick that used one.
        self.late_link_states = 0
        #: Times a tick was computed without the link state due at it (it had not come in
        #: time); the stepper then goes on with the states it holds until another one comes.
        self.overdue_link_ticks = 0
        self._links_overdue = False
        self._used_tick = -1
        self._used_until = -np.inf
        self._wall = wall_time
        self._h = core.spec.control_period

    # --- events ---------------------------------------------------------------------------

    def on_clock(self, tick: int, now: Optional[float] = None) -> StepOutput:
        """Take the shared clock's tick; a first tick beyond 0 joins a run under way."""
        out = StepOutput()
        if self.clock_tick < 0 and tick > 0:
            out.notes.append(Note(WARNING, f'joining a run under way at tick {tick} '
                                           f'(t = {tick * self._h:.2f} s) with the initial state'))
            self.core.join_at(tick)
        if tick > self.clock_tick:
            self.clock_tick = int(tick)
            self._steps(out, now)
        out.waiting = self.waiting
        return out

    def on_links(self, effective_time: float, live: np.ndarray, now: Optional[float] = None,
                 until: Optional[float] = None) -> StepOutput:
        """Take a full link state effective from ``effective_time`` [s], to ``until`` [s]."""
        out = StepOutput()
        if not len(self.links):
            out.notes.append(Note(INFO, f'first link state received (effective '
                                        f'{effective_time:.3f} s)'))
        live = np.array(live, dtype=bool)
        live.flags.writeable = False  # the core may then recognise it by identity
        if effective_time <= self._used_until + TIME_TOLERANCE_S:
            # A tick at or after its effective time was computed already, with the state
            # held then: if that one differs, the tick used a stale state.  Nothing tells a
            # follower that a state is still on its way (it uses the newest it holds), so
            # this is counted where it can be seen (1000 agents as 10 x 100 differed from
            # the simulation with no input late and no record missing).
            held = self.links.state_at(effective_time)
            # None with states held: before the oldest kept (pruned once a tick had moved
            # past it); only a republication of a state gone by comes that late, since one
            # writer's states arrive in the order sent.  None with none held: no state yet.
            if (held is None and not len(self.links)) or (
                    held is not None and not np.array_equal(held, live)):
                self.late_link_states += 1
                out.notes.append(Note(WARNING, f'a link state effective {effective_time:.3f} s '
                                               f'came after tick {self._used_tick} was computed '
                                               f'({self.late_link_states} so far)',
                                      throttled=True))
        self.links.add(effective_time, live, until)
        self._links_overdue = False
        self._steps(out, now)
        return out

    def on_sample(self, src: int, sample: Sample, now: Optional[float] = None) -> StepOutput:
        """Offer an outside in-neighbour's sample (validated and counted by the core)."""
        out = StepOutput(waiting=self.waiting)
        out.rejected = self.core.offer_sample(src, sample, self.clock_tick + 1)
        if out.rejected:
            return out
        if src in self.silent:
            self.silent.discard(src)
            out.notes.append(Note(INFO, f'agent {src} is back at tick {sample.tick}'))
        self._steps(out, now)
        return out

    def on_leader(self, tick: int, x0: np.ndarray, agents: Optional[Sequence[int]] = None,
                  now: Optional[float] = None) -> StepOutput:
        """Offer a leader sample to the pinned hosted agents among ``agents`` (default all)."""
        out = StepOutput(waiting=self.waiting)
        out.rejected = self.core.offer_leader(
            tick, x0, agents, self.clock_tick + 1 + self.config.leader_lead_ticks)
        if out.rejected:
            return out
        self._steps(out, now)
        return out

    def on_plant_state(self, index: int, names: Sequence[str], position: Sequence[float],
                       velocity: Sequence[float], stamp_s: float,
                       now: Optional[float] = None) -> StepOutput:
        """Offer hosted row ``index``'s joint state from its plant (decoded and counted)."""
        out = StepOutput(waiting=self.waiting)
        now = self._wall() if now is None else now
        out.rejected = self.plants.offer(index, names, position, velocity, stamp_s,
                                         self.clock_tick, now)
        if out.rejected:
            return out
        self._steps(out, now)
        return out

    def on_deadline(self, now: Optional[float] = None) -> StepOutput:
        """Wake-up of the deadline timer: go on where a wait has timed out."""
        out = StepOutput()
        self._steps(out, now)
        return out

    # --- the tick -------------------------------------------------------------------------

    def _timed_out(self, now: Optional[float], tick: Optional[int] = None) -> bool:
        """
        Whether to go on without the inputs awaited (of ``tick``, if they are a tick's).

        Lockstep (``max_lag_ticks`` 0): the wait for the leader's and the neighbours' samples
        of a tick before the last does not time out while the clock is still at that tick.
        The clock itself then waits for some participant to publish that tick, and every
        follower process publishes its samples before it reports the tick done: until the
        clock moves on, going on without a sample gains no time (the clock waits for its
        sender anyway) and only loses the run its equality with the simulation.  A sample
        merely slow because the machine is starved (1000 agents on 2 cores: senders 1 s and
        more late) is waited for, however slow.  Once the clock is past the tick, every
        participant it did not give up on (its ``tick_timeout``) has published, so a
        sample still missing is in flight or will not come: ``sample_timeout`` runs from
        then.  The clock does not go beyond the last tick: its inputs have the plain timeout.
        """
        lag = self.config.max_lag_ticks
        if lag > 0 and self.clock_tick - self.core.tick >= lag:
            return True  # realtime: the clock has moved on; use the newest samples there are
        if lag == 0 and tick is not None and tick < self.config.last_tick and \
                self.clock_tick <= tick:
            return False  # lockstep: the clock still waits for this tick's senders
        now = self._wall() if now is None else now
        if self.waiting_since is None:
            self.waiting_since = now
        return now - self.waiting_since > self.config.sample_timeout_s

    def _used(self, k: int) -> None:
        """Note that tick ``k`` used the link state held for it."""
        if k > self._used_tick:
            self._used_tick, self._used_until = k, k * self._h

    def _catch_up(self, out: StepOutput) -> None:
        """Skip to the clock's tick when the group is too far behind it to be of use."""
        core = self.core
        target = min(self.clock_tick, self.config.last_tick)
        if target - core.tick <= core.spec.skip_lag_ticks:
            return
        start = core.tick
        skipped = core.skip_to(target)
        self.announced = False
        self.waiting_since = None
        out.notes.append(Note(WARNING, f'{skipped} ticks behind the clock at tick {start}: '
                                       f'skipped to tick {target} with no input '
                                       f'({core.skipped_ticks} ticks skipped so far)',
                              throttled=True))

    def _plant_states(self, out: StepOutput, k: int, now: Optional[float]) -> bool:
        """
        Put the external plants' states of tick ``k`` into the core; False: still awaited.

        A plant silent for its timeout is not waited for: its agent's state stands, its
        commands are zeros (one warning per silent interval).
        """
        plants = self.plants
        now = self._wall() if now is None else now
        waiting, fell = plants.pending(k, now)
        for i in fell:
            a = plants.agent_ids[i]
            topic = plants.config.topics[i] if i < len(plants.config.topics) else ''
            out.notes.append(Note(WARNING, f'agent {a}: its plant has sent no joint state for '
                                           f'{plants.config.timeout_s:g} s ({topic}): zero '
                                           'command (safe hold) until it speaks again'))
        if waiting:
            return False
        if self._plant_tick == k:
            return True  # taken already (the tick then waited for something else)
        self._plant_tick = k
        rows, states, back = plants.take(k, self.clock_tick)
        for i in back:
            out.notes.append(Note(INFO, f'agent {plants.agent_ids[i]}: its plant speaks again '
                                        f'(tick {k})'))
        self.core.set_plant_states(rows, states)
        return True

    def _commands(self, out: StepOutput, u: np.ndarray) -> None:
        """Hand a tick's commands to the node (zeros for agents whose plant is silent)."""
        data = self.plants.commands(u)
        if self._command is None:
            out.commands.append(data)
        else:
            self._command(data)

    def _steps(self, out: StepOutput, now: Optional[float]) -> None:
        """Advance as far as the inputs allow; set :attr:`waiting`."""
        self.waiting = out.waiting = self._advance(out, now)

    def _advance(self, out: StepOutput, now: Optional[float]) -> bool:
        core = self.core
        last = self.config.last_tick
        self._catch_up(out)
        while core.tick <= min(self.clock_tick, last):
            k = core.tick
            live = self.links.state_at(k * self._h)
            if live is None:
                if not self._timed_out(now):
                    return True  # the link state of this tick has not arrived yet
                live = np.zeros(core.spec.n_arcs, dtype=bool)  # none known: all down
            elif not self._links_overdue and not self.links.holds_at(k * self._h):
                # The state held ends before this tick, and the next is on its way (an
                # injector starved on a loaded machine fell more than its lookahead behind a
                # lockstep run, whose followers then computed ticks with the state before and
                # differed from the simulation by 2.1).  Waited for ``sample_timeout``, also
                # in lockstep: the clock does not wait for the injector, and a dead one must
                # cost one wait, not every follower's records once the clock gives them up.
                if not self._timed_out(now):
                    return True
                self._links_overdue = True
                self.overdue_link_ticks += 1
                out.notes.append(Note(WARNING, f'tick {k}: the link state due at '
                                               f'{self.links.due_at(k * self._h):.3f} s has not '
                                               'come; going on with the one held until one '
                                               f'comes ({self.overdue_link_ticks} so far)',
                                      throttled=True))
            if not self.announced:
                if self.plants is not None and not self._plant_states(out, k, now):
                    return True
                if core.missing_leader(k, live) and not self._timed_out(now, k):
                    return True
                # The announcement derives from the live in-neighbours' tick k - 1 ones.  A
                # neighbour whose arc was down at k - 1 was not waited for then, and its
                # sample may still be on the way (a 30-agent lockstep run announced one tick
                # late at 2.4 s and drifted 7e-3 from the simulation).
                if k > 0 and not self._timed_out(now, k - 1) and any(
                        s not in self.silent for s in core.missing_sources(k - 1, live)):
                    return True
                samples = core.announce(live)
                self._used(k)
                late = core.late_ticks + core.skipped_ticks
                published = [Published(a, s, float(self.last_gain[i]), int(late[i]))
                             for i, (a, s) in enumerate(zip(core.spec.agent_ids, samples))]
                if self._send is None:
                    out.published.extend(published)
                else:
                    self._send(published)
                self.announced = True
                self.waiting_since = None
            if k == last:
                return False  # the final samples are published; nothing more to integrate
            fresh = [s for s in core.missing_sources(k, live) if s not in self.silent]
            if fresh and not self._timed_out(now, k):
                return True
            if fresh and self.config.max_lag_ticks == 0:
                self.silent.update(fresh)
                out.notes.append(Note(WARNING, f'tick {k}: no sample from {fresh}; going on '
                                               'without them until they publish again'))
            out.controlled.append(core.control(live))
            if self.plants is not None:
                self._commands(out, out.controlled[-1].u)
            self._used(k)
            self.last_gain = out.controlled[-1].gain
            self.announced = False
            self.waiting_since = None
            self.links.prune(core.tick * self._h)
        return False
