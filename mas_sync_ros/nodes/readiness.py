"""A node's readiness: ``/ready`` once its endpoints have matched their peers."""

from __future__ import annotations

from typing import Callable, List, Optional, Sequence, Tuple

from rclpy.clock import Clock as RosClock, ClockType
from rclpy.event_handler import EventHandler, QoSPublisherEventType, QoSSubscriptionEventType
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import String

from ..core.runkey import RunKey, sign_text
from ..ros.headers import run_frame
from ..ros.topics import READY_QOS, TOPIC_READY


#: Wall seconds between a waiting node's checks of its endpoints' matches, besides the check
#: at each matched event.  The events do the work; the check is a fallback, rare so that a
#: waiting node sleeps (docs/performance.md, "Why the constants are what they are").
READY_RECHECK_PERIOD_S = 5.0
#: Wall seconds between a waiting node's log lines about what has not matched.
READY_LOG_PERIOD_S = 5.0


def _matched_event_type(endpoint) -> object:
    if isinstance(endpoint, Publisher):
        return QoSPublisherEventType.RCL_PUBLISHER_MATCHED
    return QoSSubscriptionEventType.RCL_SUBSCRIPTION_MATCHED


class MatchEvents:
    """
    Call ``callback`` when any of ``node``'s ``endpoints`` matches or loses a peer.

    DDS matched events, taken by ``node``'s executor.  One handler per endpoint: the
    middleware keeps one callback per event type of an endpoint, so a second handler on the
    same endpoint would silence the first.  Each handler joins its endpoint's own handlers,
    which rclpy destroys with the endpoint.
    """

    def __init__(self, node: Node, endpoints: Sequence[object],
                 callback: Callable[[], None]) -> None:
        self._callback = callback
        seen = set()
        for endpoint in endpoints:
            if id(endpoint) in seen:
                continue
            seen.add(id(endpoint))
            handler = EventHandler(callback_group=node.default_callback_group,
                                   callback=self._on_event,
                                   event_type=_matched_event_type(endpoint),
                                   parent_impl=endpoint.handle)
            node.add_waitable(handler)
            endpoint.event_handlers.append(handler)

    def _on_event(self, _info: object) -> None:
        self._callback()


class ReadyReporter:
    """
    Publish the node's name on ``/ready`` once each endpoint has matched enough peers.

    ``needs`` pairs a subscription with the publishers it must have matched, or a publisher
    with the subscriptions.  The counts are the node's own DDS matches
    (``get_publisher_count`` / ``get_subscription_count``), which a graph query from another
    node cannot tell: a run whose clock started when every endpoint was merely *discovered*
    lost an agent's first 1.7 s at the monitor.  The clock starts when every node is ready.

    The counts are checked at each matched event of the endpoints (:class:`MatchEvents`) and
    every :data:`READY_RECHECK_PERIOD_S`, so a waiting node sleeps.  With ``watch=False``
    (the per-agent nodes of a group, which no executor spins) the owner calls :meth:`check`
    (``follower_group.GROUP_READY_CHECK_PERIOD_S``).
    """

    def __init__(self, node: Node, needs: Sequence[Tuple[object, int]],
                 run_id: str = '', watch: bool = True, run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.needs = list(needs)
        self.ready = False
        #: Checks made so far (at events, at the period, by the owner).
        self.checks = 0
        text = run_frame(node.get_fully_qualified_name(), run_id)
        if run_key is not None:
            text = sign_text(run_key.channel(TOPIC_READY, run_id), text)
        self._msg = String(data=text)
        self._pub = node.create_publisher(String, TOPIC_READY, READY_QOS)
        self._timer = None
        if watch:
            MatchEvents(node, [e for e, _need in self.needs], self.check)
            steady = RosClock(clock_type=ClockType.STEADY_TIME)
            # Matches made before the handlers existed are events too: the middleware keeps
            # them until an executor takes them.
            self._timer = node.create_timer(READY_RECHECK_PERIOD_S, self.check, clock=steady)

    @staticmethod
    def matched(endpoint) -> int:
        """Peers an endpoint has matched."""
        if hasattr(endpoint, 'get_publisher_count'):
            return endpoint.get_publisher_count()
        return endpoint.get_subscription_count()

    def missing(self) -> List[str]:
        """Topics of the endpoints that lack peers, with ``have/need``."""
        return [f'{e.topic_name} {self.matched(e)}/{need}' for e, need in self.needs
                if self.matched(e) < need]

    def check(self) -> None:
        """Publish once when everything has matched, then stop checking."""
        if self.ready:
            return
        self.checks += 1
        missing = self.missing()
        if missing:
            self.node.get_logger().info(f'waiting for matches: {missing}',
                                        throttle_duration_sec=READY_LOG_PERIOD_S)
            return
        self.ready = True
        self._pub.publish(self._msg)
        if self._timer is not None:
            self._timer.cancel()
