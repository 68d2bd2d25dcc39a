"""The writer watch: a topic of the run written by a node that is not the run's."""

from __future__ import annotations

import json
import time
from typing import Dict, List, Optional, Sequence, Tuple

from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from .configcheck import SEEN_BAD_MAC
from ..core.runkey import MacChannel, open_json, RunKey, sign_json
from ..ros.messages import BAD_MAC, RUN_ID
from ..ros.topics import FOREIGN_QOS, TOPIC_FOREIGN_WRITERS


#: Wall seconds between two checks of the writers on a node's topics.
WRITER_WATCH_PERIOD_S = 2.0
#: Longest one periodic check may look at the graph, [s] (it goes on with the next topics at
#: the next period).  ``count_publishers`` scans the whole ROS graph, so a check of
#: thousands of topics at once would hold the executor (docs/performance.md).
WRITER_WATCH_BUDGET_S = 0.02
#: How a writer seen only in the data is named in a report (``unattributed: <kind>``).
UNATTRIBUTED = 'unattributed'
#: Kinds of data evidence of a foreign writer (:meth:`WriterWatch.saw`).
SEEN_WITHOUT_RUN_ID = 'messages without the run id'
SEEN_CONFLICT = 'two different messages for one tick or time'
#: Longest report on /foreign_writers parsed, [characters].
MAX_FOREIGN_REPORT_CHARS = 65536
#: Why a report on /foreign_writers is not taken though its writer may be of the run.
REPORT_MALFORMED = 'malformed report'


def seen_kind(reason: str) -> str:
    """Return the kind of data evidence of a decoder's refusal ``reason`` (WriterWatch.saw)."""
    return {RUN_ID: SEEN_WITHOUT_RUN_ID, BAD_MAC: SEEN_BAD_MAC}.get(reason, reason)


class WriterWatch:
    """
    Watch, for the whole run, that no topic of the run has a writer that is not the run's.

    Two tells.  The graph: ``expected`` maps each topic the node reads or writes to the
    number of publishers the run puts on it (1 for every sample, link and clock topic); a
    second run on the same ``ROS_DOMAIN_ID``, a stale process of an earlier run or a stray
    tool shows up as an extra publisher, looked for every :data:`WRITER_WATCH_PERIOD_S`
    (node names are logged; rclpy's EventsExecutor hands no message info, no publisher GID,
    to a callback, so a sample cannot be attributed to its writer one by one).  The data:
    the node calls :meth:`saw` for a message without the run's id or a second, different
    message for one key (:mod:`~mas_sync_ros.core.tells`), which only another writer sends.

    What it sees is logged (an error line per new topic and kind), kept for the node's
    statistics (:meth:`report`, :attr:`messages`) and published on ``/foreign_writers``
    whenever it changes, so the monitor's summary has the union over every node of the run,
    those on other hosts included; the clock refuses to start beside a foreign writer.  A
    node killed and restarted counts twice until its old participant's lease expires
    (about 20 s).
    """

    def __init__(self, node: Node, expected: Dict[str, int], run_id: str = '',
                 run_key: Optional[RunKey] = None) -> None:
        self.node = node
        self.expected = dict(expected)
        self.run_id = run_id
        # With a run key the reports carry its MAC (the monitor takes no other).
        self._channel = (None if run_key is None
                         else run_key.channel(TOPIC_FOREIGN_WRITERS, run_id))
        #: Topic -> the writers the graph showed on it (when more than the run's).
        self.foreign: Dict[str, List[str]] = {}
        self._next = 0
        #: Topic -> kind of data evidence -> messages.
        self.messages: Dict[str, Dict[str, int]] = {}
        self._published: Optional[str] = None
        self._changed = False
        self._pub = node.create_publisher(String, TOPIC_FOREIGN_WRITERS, FOREIGN_QOS)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(WRITER_WATCH_PERIOD_S, self.check_some, clock=steady)

    def writers(self, topic: str) -> List[str]:
        """Fully qualified names of the nodes publishing on ``topic``."""
        names = []
        for info in self.node.get_publishers_info_by_topic(topic):
            ns = info.node_namespace.rstrip('/')
            names.append(f'{ns}/{info.node_name}')
        return sorted(names)

    def saw(self, topic: str, kind: str) -> None:
        """Count a message on ``topic`` that only a foreign writer sends (``kind``: why)."""
        kinds = self.messages.setdefault(topic, {})
        first = kind not in kinds
        kinds[kind] = kinds.get(kind, 0) + 1
        if first:
            self._changed = True
            self.node.get_logger().error(
                f'{topic}: {kind}: a writer that is not of this run is writing on it')
            # At once, not at the next check: the run may end before it, and the monitor
            # writes its summary with the reports it has.  Once per new kind, so a flood
            # costs one message; the counts follow on the check's period.
            self.publish()

    def report(self) -> Dict[str, List[str]]:
        """Topic -> foreign writers: names from the graph, ``unattributed: <kind>`` else."""
        topics = sorted(set(self.foreign) | set(self.messages))
        return {t: sorted(set(self.foreign.get(t, [])) | {
            f'{UNATTRIBUTED}: {k}' for k in self.messages.get(t, {})}) for t in topics}

    def final_check(self) -> None:
        """Look once more at the end of the node, so what it reports is as of its end."""
        try:
            self.check()
        except Exception as exc:  # noqa: B902 - the graph may be gone; the record is not
            self.node.get_logger().warning(f'final check of the writers failed: {exc}')

    def check_some(self) -> None:
        """
        Look at the topics in turn for at most :data:`WRITER_WATCH_BUDGET_S` (at least one).

        The periodic check: with a few dozen topics it covers them all every period, as
        :meth:`check` does; with thousands it takes several periods for one round.
        """
        topics = list(self.expected)
        started = time.monotonic()
        for _ in range(len(topics)):
            self._next %= len(topics)
            self._check_topic(topics[self._next])
            self._next += 1
            if time.monotonic() - started > WRITER_WATCH_BUDGET_S:
                break
        self.publish()

    def check(self, topics: Optional[Sequence[str]] = None) -> Dict[str, List[str]]:
        """Look at every topic (or ``topics``) now; log and remember extra writers; publish."""
        for topic in self.expected if topics is None else topics:
            self._check_topic(topic)
        self.publish()
        return self.foreign

    def _check_topic(self, topic: str) -> None:
        want = self.expected[topic]
        if self.node.count_publishers(topic) <= want:
            return
        names = self.writers(topic)
        if len(names) <= want or self.foreign.get(topic) == names:
            return
        self.foreign[topic] = names
        self._changed = True
        self.node.get_logger().error(
            f'{topic} has {len(names)} publishers, the run has {want}: {names}; another '
            'run on this ROS_DOMAIN_ID or a stray node is writing on it')

    def publish(self) -> None:
        """Publish the report on ``/foreign_writers`` if it changed since the last one."""
        if not (self._changed or self.messages) or not self.node.context.ok():
            return
        text = json.dumps({'node': self.node.get_fully_qualified_name(), 'run_id': self.run_id,
                           'foreign': self.report(), 'messages': self.messages},
                          sort_keys=True)
        if text != self._published:
            self._pub.publish(String(data=text if self._channel is None
                                     else sign_json(self._channel, text)))
            self._published = text
        self._changed = False


class ForeignReports:
    """
    Every node's report on ``/foreign_writers`` (:meth:`WriterWatch.publish`), as kept.

    The monitor's summary has their union with its own watch's (:meth:`union`).  With a
    run key a report must carry its MAC on ``channel``.
    """

    def __init__(self, run_id: str, channel: Optional[MacChannel]) -> None:
        self.run_id, self.channel = run_id, channel
        #: Node -> (topic -> writers, topic -> kind -> messages).
        self.reports: Dict[str, Tuple[Dict[str, List[str]], Dict[str, Dict[str, int]]]] = {}

    def take(self, text: str) -> Optional[str]:
        """
        Keep one report; return None, or why it was refused.

        :data:`REPORT_MALFORMED`, or the kind of evidence that its writer is not of the
        run (:data:`SEEN_BAD_MAC`, :data:`SEEN_WITHOUT_RUN_ID`).
        """
        if self.channel is not None:
            text = open_json(self.channel, text)
            if text is None:
                return SEEN_BAD_MAC  # not of a node holding the run's key
        try:
            if len(text) > MAX_FOREIGN_REPORT_CHARS:
                raise ValueError('too long')
            data = json.loads(text)
            node, foreign, messages = data['node'], data['foreign'], data['messages']
            if not (isinstance(node, str) and isinstance(foreign, dict)
                    and isinstance(messages, dict)):
                raise ValueError('malformed')
            writers = {str(t): sorted(str(w) for w in names) for t, names in foreign.items()}
            counts = {str(t): {str(k): int(n) for k, n in kinds.items()}
                      for t, kinds in messages.items()}
        except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
            return REPORT_MALFORMED
        if data.get('run_id') != self.run_id:
            return SEEN_WITHOUT_RUN_ID  # not a node of this run, or a forged report
        self.reports[node] = (writers, counts)
        return None

    def union(self, name: str, watch: WriterWatch) -> Dict[str, dict]:
        """Return every node's foreign writers and message counts, node ``name``'s too."""
        reports = {**self.reports, name: (watch.report(), watch.messages)}
        writers: Dict[str, set] = {}
        counts: Dict[str, Dict[str, int]] = {}
        for foreign, messages in reports.values():
            for topic, names in foreign.items():
                writers.setdefault(topic, set()).update(names)
            for topic, kinds in messages.items():
                mine = counts.setdefault(topic, {})
                for kind, n in kinds.items():
                    mine[kind] = max(mine.get(kind, 0), n)
        return {'foreign_writers': {t: sorted(w) for t, w in sorted(writers.items())},
                'foreign_messages': counts}
