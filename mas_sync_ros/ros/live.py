"""
The live view: a run served over the Foxglove WebSocket protocol while it goes.

The monitor hands :class:`LiveView` what it already has per record (:meth:`LiveView.record`)
and at each status (:meth:`LiveView.diagnostics`); the view logs it on JSON channels of a
``foxglove-sdk`` WebSocket server (:func:`open_live_view`, on 127.0.0.1 by default), stamped
with the record's sim time (the log time is the sim time in nanoseconds, as in the bag):

=========================  =====================================================================
channel                    content
=========================  =====================================================================
``/monitor/agents``        as in the bag (``sensor_msgs/JointState`` fields): ``name`` the
                           agents, ``position`` error norms, ``velocity`` applied gains,
                           ``effort`` believed reachability (1/0); ``null`` without a sample
``/monitor/unreachable``   as in the bag: ``data``, agents the leader cannot reach
``/leader/state``          ``name`` the plant's state labels, ``position`` the leader's state
                           (the bag's message has the same first entries)
``/monitor/links``         ``name`` the arcs ``src->dst``, ``position`` 1 (up) / 0 (down): the
                           link state at the record's time
``/monitor/run``           ``sim_time_s``, ``max_error``, ``unreachable``,
                           ``real_time_factor``, ``late_percent``, ``missing_records``
``/monitor/network``       ``foxglove.SceneUpdate``: the network (:mod:`..core.netview`)
``/diagnostics``           the monitor's ``/diagnostics`` statuses (``DiagnosticArray`` fields)
=========================  =====================================================================

It never blocks the monitor: :meth:`LiveView.record` only serializes and hands the bytes to
the SDK, whose server sends them from its own threads; a channel nobody subscribes to costs
nothing, the scene is sent at most every :data:`SCENE_PERIOD_S` of wall time, and a client
that does not read loses its oldest messages once :data:`BACKLOG` are queued for it (the
SDK's per-client queue), without the monitor waiting for it.  Nothing here imports rclpy.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from ..core.diagnostics import RateWindow
from ..core.netview import NetworkView, SCENE_FRAME, SCENE_SCHEMA, SceneEncoder
from ..core.params import LOOPBACK_ADDRESS
from ..core.stamps import split_time

#: Default port of ``--live`` (Foxglove's default connection string ws://localhost:8765).
DEFAULT_PORT = 8765
#: Default address: loopback only.
DEFAULT_ADDRESS = LOOPBACK_ADDRESS
#: The Foxglove layout of the live view and the bag (installed in share/mas_sync_ros/config/).
LAYOUT_FILE = 'foxglove_layout.json'
#: Shortest wall time between two scenes [s]: a faster-than-real-time run is not drawn at
#: its full record rate, the values are.
SCENE_PERIOD_S = 0.1
#: Messages queued per client before its oldest are dropped (the SDK's backlog).
BACKLOG = 256
#: Wall time given to the SDK to send what is queued before the server stops, when a client
#: is subscribed [s].
CLOSE_GRACE_S = 0.5
#: Name the server announces (serverInfo).
SERVER_NAME = 'mas_sync_ros monitor'
#: The channels, in advertising order.
TOPIC_AGENTS = '/monitor/agents'
TOPIC_UNREACHABLE = '/monitor/unreachable'
TOPIC_LEADER = '/leader/state'
TOPIC_LINKS = '/monitor/links'
TOPIC_RUN = '/monitor/run'
TOPIC_NETWORK = '/monitor/network'
TOPIC_DIAGNOSTICS = '/diagnostics'
#: Schema names (JSON schema titles): the ROS types whose fields the messages carry.
JOINT_STATE_SCHEMA = {'title': 'sensor_msgs/msg/JointState', 'type': 'object'}
SCHEMAS = {
    TOPIC_AGENTS: JOINT_STATE_SCHEMA,
    TOPIC_UNREACHABLE: {'title': 'std_msgs/msg/UInt32', 'type': 'object'},
    TOPIC_LEADER: JOINT_STATE_SCHEMA,
    TOPIC_LINKS: JOINT_STATE_SCHEMA,
    TOPIC_RUN: {'title': 'mas_sync_ros/RunStatus', 'type': 'object'},
    TOPIC_NETWORK: SCENE_SCHEMA,
    TOPIC_DIAGNOSTICS: {'title': 'diagnostic_msgs/msg/DiagnosticArray', 'type': 'object'},
}


def _number(v: float) -> Optional[float]:
    """Return ``v`` as a JSON number, or None (null) for NaN and infinities."""
    v = float(v)
    return v if math.isfinite(v) else None


def _header(t: float, frame_id: str) -> dict:
    sec, nanosec = split_time(t)
    return {'stamp': {'sec': sec, 'nanosec': nanosec}, 'frame_id': frame_id}


class LiveView:
    """
    Serves one run's records on a Foxglove WebSocket server (see the module docstring).

    Parameters
    ----------
    server_factory : callable
        ``(context) -> server`` (``foxglove.start_server`` bound to an address and port).
    foxglove : module
        The ``foxglove`` package.
    n_agents : int
    arcs : ndarray of int, shape (E, 2)
        The topology's arcs, in its order.
    state_labels : sequence of str
        The plant's state labels.
    link_names : sequence of str
        The arcs' names in a link-state message (``ros.messages.link_names``).
    clock : callable
        Wall time [s] (monotonic).

    """

    def __init__(self, server_factory: Callable[[Any], Any], foxglove: Any, n_agents: int,
                 arcs: np.ndarray, state_labels: Sequence[str], link_names: Sequence[str],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.context = foxglove.Context()
        self.channels = {topic: foxglove.Channel(topic, schema=schema, context=self.context)
                         for topic, schema in SCHEMAS.items()}
        self.server = server_factory(self.context)
        self.view = NetworkView(n_agents, arcs)
        self.scene = SceneEncoder(self.view)
        self.agent_names = [f'agent_{i}' for i in range(1, n_agents + 1)]
        self.labels = list(state_labels)
        self.link_names = list(link_names)
        self.clock = clock
        self.rate = RateWindow()
        self.last_scene = -math.inf
        self.records = 0

    @property
    def port(self) -> int:
        """Return the port the server listens on."""
        return int(self.server.port)

    def _log(self, topic: str, t: float, message: Dict[str, Any]) -> None:
        channel = self.channels[topic]
        if channel.has_sinks():
            channel.log(json.dumps(message, allow_nan=False).encode(),
                        log_time=int(round(t * 1e9)))

    def record(self, t: float, leader: np.ndarray, error_norm: np.ndarray, gain: np.ndarray,
               believed: np.ndarray, true: np.ndarray, links_up: Optional[np.ndarray],
               late_fraction: Optional[float], missing_records: int) -> None:
        """
        Send one record: what the monitor wrote to trace.csv at sim time ``t``.

        Parameters
        ----------
        t : float
            Sim time [s].
        leader : ndarray, shape (n,)
            The leader's state.
        error_norm, gain : ndarray, shape (N,)
            Per agent; NaN without a sample.
        believed, true : ndarray of bool, shape (N,)
            Announced and centralized reachability.
        links_up : ndarray of bool, shape (E,), or None
            The link state at ``t`` (None before the first one).
        late_fraction : float or None
            Agent-ticks with a late or absent input so far, as a fraction.
        missing_records : int
            Agent-records missing so far.

        """
        self.records += 1
        wall = self.clock()
        self.rate.add(wall, t)
        unreachable = int(len(true) - int(np.count_nonzero(true)))
        self._log(TOPIC_AGENTS, t, {
            'header': _header(t, 'monitor'), 'name': self.agent_names,
            'position': [_number(v) for v in error_norm],
            'velocity': [_number(v) for v in gain],
            'effort': [1.0 if b else 0.0 for b in believed]})
        self._log(TOPIC_UNREACHABLE, t, {'data': unreachable})
        self._log(TOPIC_LEADER, t, {'header': _header(t, 'leader'), 'name': self.labels,
                                    'position': [_number(v) for v in leader]})
        if links_up is not None:
            self._log(TOPIC_LINKS, t, {'header': _header(t, 'links'), 'name': self.link_names,
                                       'position': [1.0 if u else 0.0 for u in links_up]})
        finite = error_norm[np.isfinite(error_norm)]
        rtf = self.rate.rate()
        self._log(TOPIC_RUN, t, {
            'header': _header(t, 'monitor'), 'sim_time_s': float(t),
            'max_error': _number(finite.max()) if finite.size else None,
            'unreachable': unreachable,
            'real_time_factor': _number(rtf) if rtf is not None else None,
            'late_percent': (_number(100.0 * late_fraction) if late_fraction is not None
                             else None),
            'missing_records': int(missing_records)})
        network = self.channels[TOPIC_NETWORK]
        if network.has_sinks() and wall - self.last_scene >= SCENE_PERIOD_S:
            self.last_scene = wall
            frame = self.view.frame(t, error_norm, true, links_up)
            network.log(self.scene.encode(frame), log_time=int(round(t * 1e9)))
        # The run's sim time, for the app's clock.  It also drops a stuck client: time goes on
        # the SDK's control queue, and a client whose control queue fills is disconnected
        # (data messages only lose their oldest).
        self.server.broadcast_time(int(round(t * 1e9)))

    def diagnostics(self, t: float, statuses: List[Any]) -> None:
        """Log the monitor's statuses (``status.Diagnostic``) as a DiagnosticArray."""
        self._log(TOPIC_DIAGNOSTICS, t, {
            'header': _header(t, ''),
            'status': [{'level': int(s.level), 'name': s.name, 'message': s.message,
                        'hardware_id': s.hardware_id,
                        'values': [{'key': k, 'value': v} for k, v in s.values]}
                       for s in statuses]})

    def close(self) -> None:
        """Stop the server (its clients are disconnected), once what is queued has gone out."""
        # The SDK sends from its own task and has no flush: a stop right after the final
        # status dropped it (and the message before it) for a connected client.
        if any(channel.has_sinks() for channel in self.channels.values()):
            time.sleep(CLOSE_GRACE_S)
        self.server.stop()


def open_live_view(address: str, port: int, n_agents: int, arcs: np.ndarray,
                   state_labels: Sequence[str], link_names: Sequence[str],
                   warn: Callable[[str], None]) -> Optional[LiveView]:
    """
    Start the live view on ``address:port`` (port 0: any free port), or say why not.

    Returns None, after one line to ``warn``, when ``foxglove-sdk`` is not installed or the
    server cannot listen there (the run goes on without a live view).
    """
    try:
        import foxglove
    except ImportError:
        warn('live view off: foxglove-sdk is not installed (pip install foxglove-sdk)')
        return None

    def start(context: Any) -> Any:
        from foxglove.websocket import Capability
        return foxglove.start_server(name=SERVER_NAME, host=address, port=port,
                                     context=context, message_backlog_size=BACKLOG,
                                     capabilities=[Capability.Time])
    try:
        return LiveView(start, foxglove, n_agents, arcs, state_labels, link_names)
    except Exception as exc:  # the SDK raises its own error types (e.g. address in use)
        warn(f'live view off: cannot serve on {address}:{port}: {exc}')
        return None


def foxglove_layout(n_agents: int = 30) -> str:
    """
    Return the Foxglove layout of the live view (and of the bag, for its topics), as JSON.

    The network's scene (3D panel, seen from above), ``log10`` of every agent's error norm,
    the largest error (``log10``) and the unreachable count, the real-time factor and late
    %, and the diagnostics.  Needs ``foxglove-sdk`` (``foxglove.layouts``).
    """
    import foxglove.layouts as fl

    def plot(title: str, series: List[Any]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, show_legend=True))

    errors = [fl.PlotSeries(value=f'{TOPIC_AGENTS}.position[{i}].@log10', label=f'agent {i + 1}',
                            timestamp_method='headerStamp') for i in range(n_agents)]
    scene = fl.ThreeDeePanel(title='network', config=fl.ThreeDeeConfig(
        follow_tf=SCENE_FRAME, fixed_frame=SCENE_FRAME,
        camera_state=fl.ThreeDeeCameraState(perspective=False, phi=0.0, distance=30.0,
                                            target=(0.0, 0.0, 0.0)),
        topics={TOPIC_NETWORK: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    run = [fl.PlotSeries(value=f'{TOPIC_RUN}.max_error.@log10', label='log10 largest error',
                         timestamp_method='headerStamp'),
           fl.PlotSeries(value=f'{TOPIC_RUN}.unreachable', label='unreachable agents',
                         timestamp_method='headerStamp')]
    pace = [fl.PlotSeries(value=f'{TOPIC_RUN}.real_time_factor', label='real-time factor',
                          timestamp_method='headerStamp'),
            fl.PlotSeries(value=f'{TOPIC_RUN}.late_percent', label='late %',
                          timestamp_method='headerStamp')]
    right = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(proportion=2, content=plot('log10 error norm per agent', errors)),
        fl.SplitItem(content=plot('largest error, unreachable agents', run)),
        fl.SplitItem(content=plot('real-time factor, late %', pace)),
        fl.SplitItem(content=fl.DiagnosticsSummaryPanel(
            title='diagnostics',
            config=fl.DiagnosticsSummaryConfig(topic_to_render=TOPIC_DIAGNOSTICS)))])
    layout = fl.Layout(content=fl.SplitContainer(direction='row', items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)]))
    return json.dumps(json.loads(layout.to_json()), indent=1) + '\n'
