"""
Link-fault injector: runs the scenario's link process and publishes the link state.

The changes up to each tick are published as one full link state with the last change's
time as the header stamp and the next change's time as ``effort[0]`` (the state holds until
then: a follower knows when the next one is due; followers sample the links at ticks only),
``lookahead`` seconds
ahead of the shared clock, so that in a lockstep run every
follower knows the state of tick ``k`` before it needs it; the injector is never on the data
path, and if it dies the followers keep the last states they received.  At most
:data:`MAX_STATES_AHEAD` states are out beyond the clock (:class:`~mas_sync_ros.core.links.
LinkFeed`), so the topic's history holds every state a follower that matches late needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import List

from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .common import check_configuration, ClockReader
from .lifecycle import run_node, RunEnd, RunNode
from .parameters import declare_run_parameters
from .readiness import ReadyReporter
from .writers import seen_kind, WriterWatch
from ..core.links import LinkChange, LinkFeed, LinkSchedule
from ..core.params import INJECTOR
from ..core.rundir import forget_unstarted, INJECTOR_FILES, refuse_existing
from ..core.stepping import ClockGuard
from ..core.tracefile import LINKS_FILE
from ..ros.codec import LinkStateCodec
from ..ros.headers import from_time, to_time
from ..ros.messages import DecodeError
from ..ros.topics import LINKS_DEPTH, LINKS_QOS, TOPIC_CLOCK, TOPIC_LINKS

#: Period of the full-state republication, [s of sim time].
REPUBLISH_PERIOD_S = 1.0
#: Most link states out beyond the clock's time (those of its next tick excepted): half the
#: topic's history, the rest for the states in effect and the republications.
MAX_STATES_AHEAD = LINKS_DEPTH // 2


class FaultInjector(RunNode):
    """Publishes the link state of the scenario's link process on the shared clock."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fault_injector', **kwargs)
        scenario = declare_run_parameters(self, INJECTOR)
        seed = self.get_parameter('seed').value
        horizon = scenario.simulation.horizon
        path = self.get_parameter('schedule_file').value
        run_dir = self.get_parameter('run_dir').value
        if run_dir:  # another run's links.json stays as it is (core/rundir.py)
            refuse_existing(run_dir, INJECTOR_FILES)
        if path:
            self.schedule = LinkSchedule.load(path, scenario.topology)
        else:
            self.schedule = scenario.link_schedule(seed, horizon)
        self.run_dir = run_dir
        if run_dir:
            Path(run_dir).mkdir(parents=True, exist_ok=True)
            self.schedule.save(Path(run_dir) / LINKS_FILE)
        self.lookahead = self.get_parameter('lookahead').value
        self.h = scenario.simulation.control_period
        self.last_tick = int(round(horizon / self.h))
        self.clock_guard = ClockGuard(self.h, self.last_tick)
        self.run_end = RunEnd(self)
        self.finished = self.run_end.finished
        self.next_republish = 0.0
        self.feed = LinkFeed(self.schedule, self.lookahead, MAX_STATES_AHEAD, self.h)
        # Link states go out as CDR bytes laid out once (ros/codec.py LinkStateCodec).
        self.run_id = self.get_parameter('run_id').value
        key = self.run_key
        self.codec = LinkStateCodec(self.schedule.arcs, self.run_id,
                                    None if key is None else key.channel(TOPIC_LINKS, self.run_id))
        self.pub = self.create_publisher(JointState, TOPIC_LINKS, LINKS_QOS)
        self.clock_reader = ClockReader(self, self.h, self.run_id, key, self.on_clock)
        clock_sub = self.clock_reader.subscription
        # Every follower and the monitor hear the link state.
        self.ready = ReadyReporter(self, [(clock_sub, 1), (self.pub, scenario.n_agents + 1)],
                                   self.run_id, run_key=key)
        # It reads the clock only: another writer there would drive the link process.
        self.watch = WriterWatch(self, {TOPIC_CLOCK: 1, self.clock_reader.topic: 1,
                                        TOPIC_LINKS: 1}, self.run_id, key)
        self.config_check = check_configuration(self, scenario)
        # The state at t = 0 (events at 0 applied): one state per effective time, the same
        # as the changes and republications of that time, so that two different ones for
        # one time can only come from another writer (core/tells.py).
        self._publish_state(0.0)
        self._publish(self.feed.due(0.0))
        self.get_logger().info(
            f'{len(self.schedule.times)} link events up to {horizon:g} s '
            f'({scenario.topology.n_arcs} arcs, seed {seed})')

    def _publish_state(self, t: float) -> None:
        """Publish the full state in effect at ``t`` [s], effective from ``t``."""
        self.pub.publish(self.codec.encode(self.schedule.state_at(t), t,
                                           self.schedule.next_event_after(t)))

    def _publish(self, changes: List[LinkChange]) -> None:
        arcs = self.schedule.arcs
        for change in changes:
            self.pub.publish(self.codec.encode(change.live, change.t, change.until))
            self.get_logger().info(f't = {change.t:.3f} s: ' + ', '.join(
                f'{arcs[a][0]}->{arcs[a][1]} {"up" if up else "down"}'
                for a, up in change.events))

    def on_clock(self, msg: Clock) -> None:
        """Publish the changes up to the clock plus the lookahead (LinkFeed); republish."""
        try:
            tick = self.clock_reader.tick(msg)
        except DecodeError as err:
            self.watch.saw(self.clock_reader.topic, seen_kind(err.reason))
            return
        now = from_time(to_time(tick * self.h))  # the tick's time, without the run's tag
        if not self.clock_guard.accept(tick):
            return  # outside the run, or a step no second tick confirmed
        self._publish(self.feed.due(now))
        if tick >= self.last_tick:
            self.run_end.begin('the run reached its horizon')
        if now >= self.next_republish:
            self._publish_state(now)
            self.next_republish = now + REPUBLISH_PERIOD_S

    def on_exit(self) -> None:
        """Remove ``links.json`` if the run never started (no tick of the clock came)."""
        if self.run_dir and self.clock_guard.tick < 0:
            forget_unstarted(self.run_dir, [LINKS_FILE])  # the same run_dir takes a new try


def main(args=None) -> None:
    """Run the injector (``ros2 run mas_sync_ros fault_injector``)."""
    run_node(FaultInjector, 'fault_injector', args)


if __name__ == '__main__':
    main()
