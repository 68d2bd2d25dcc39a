"""
The picture of the network at one instant, for the live scene and the report's animation.

One plain description (:class:`NetworkFrame`) of what is drawn: agents at fixed positions
(:func:`graph_layout`, computed once per topology), coloured by ``log10`` of their error
norm (:func:`error_colour`), unreachable agents ringed, and every arc drawn as a segment with
an arrow head, in the colour of its link state (:data:`ARC_UP`, :data:`ARC_DOWN`).
:func:`scene_update` turns a frame into a ``foxglove.SceneUpdate`` message (JSON encoding,
plain dicts); the report draws the same frame with matplotlib.  Nothing here imports rclpy,
foxglove or matplotlib.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .stamps import split_time

#: Distance between the layout's rings (scene units).
RING_SPACING = 2.0
#: Radius of an agent's disc, and of the ring marking an unreachable agent.
NODE_RADIUS = 0.3
RING_RADIUS = 0.45
#: Length of an arrow head's strokes and their angle to the shaft [rad].
HEAD_LENGTH = 0.22
HEAD_ANGLE = math.radians(25.0)
#: Sideways offset of an arc whose reverse arc exists, so both show.
PAIR_OFFSET = 0.12
#: log10 of the error norm at the two ends of the colour scale.
LOG_ERROR_MIN = -6.0
LOG_ERROR_MAX = 2.0
#: Colour scale anchors, low error to high (RGB in 0..1): green, yellow, red.
ERROR_SCALE = ((0.10, 0.60, 0.25), (0.95, 0.80, 0.15), (0.85, 0.12, 0.12))
#: An agent without a sample at this instant.
NO_SAMPLE = (0.6, 0.6, 0.6, 1.0)
#: The leader's disc.
LEADER_COLOUR = (0.15, 0.30, 0.75, 1.0)
#: Arcs whose link is up and down (RGBA).
ARC_UP = (0.20, 0.20, 0.25, 0.9)
ARC_DOWN = (0.90, 0.35, 0.35, 0.35)
#: Line widths of up and down arcs (scene units; the animation scales them to points).
ARC_UP_WIDTH = 0.05
ARC_DOWN_WIDTH = 0.02
#: The ring around an unreachable agent.
RING_COLOUR = (0.0, 0.0, 0.0, 1.0)
#: Points of the ring's polygon.
RING_POINTS = 24
#: Segments per arc in :attr:`NetworkFrame.segments`: the shaft and two head strokes.
SEGMENTS_PER_ARC = 3
#: Frame id and entity ids of the scene.
SCENE_FRAME = 'network'
Colour = Tuple[float, float, float, float]


def hop_layers(n_agents: int, arcs: np.ndarray) -> np.ndarray:
    """
    Hop distance from the leader (0) of every node over all arcs of the healthy graph.

    Returns
    -------
    ndarray of int, shape (N+1,)
        0 for the leader, 1 for the pins, ...; ``-1`` for an agent no path reaches.

    """
    hops = np.full(n_agents + 1, -1, dtype=np.int64)
    hops[0] = 0
    out: Dict[int, List[int]] = {}
    for src, dst in np.asarray(arcs, dtype=np.int64).reshape(-1, 2):
        out.setdefault(int(src), []).append(int(dst))
    frontier = [0]
    while frontier:
        nxt = []
        for node in frontier:
            for dst in out.get(node, ()):
                if hops[dst] < 0:
                    hops[dst] = hops[node] + 1
                    nxt.append(dst)
        frontier = sorted(nxt)
    return hops


def graph_layout(n_agents: int, arcs: np.ndarray) -> np.ndarray:
    """
    Place the leader and the agents at fixed positions: rings by hop distance.

    The leader sits at the centre, the pinned agents on the first ring, every agent on the
    ring of its hop distance over the healthy graph (agents no path reaches on a last ring);
    on a ring agents are evenly spaced, in the order of the mean angle of their in-neighbours
    on the rings inside (then by id), turned to sit near those neighbours.  Deterministic.

    Returns
    -------
    ndarray of float, shape (N+1, 2)
        ``(x, y)`` of node ``i`` (0 = leader) in scene units.

    """
    arcs = np.asarray(arcs, dtype=np.int64).reshape(-1, 2)
    hops = hop_layers(n_agents, arcs)
    ring = np.where(hops < 0, int(hops.max()) + 1, hops)
    pos = np.zeros((n_agents + 1, 2))
    angle = np.zeros(n_agents + 1)
    inn: Dict[int, List[int]] = {}
    for src, dst in arcs:
        inn.setdefault(int(dst), []).append(int(src))
    for c in range(1, int(ring.max()) + 1):
        members = [i for i in range(1, n_agents + 1) if ring[i] == c]
        if not members:
            continue
        wanted = {}
        for i in members:
            inside = [j for j in inn.get(i, ()) if 0 < ring[j] < c]
            wanted[i] = (math.atan2(sum(math.sin(angle[j]) for j in inside),
                                    sum(math.cos(angle[j]) for j in inside)) % (2 * math.pi)
                         if inside else 0.0)
        members.sort(key=lambda i: (wanted[i], i))
        k = len(members)
        even = [2 * math.pi * r / k for r in range(k)]
        turn = math.atan2(sum(math.sin(wanted[i] - e) for i, e in zip(members, even)),
                          sum(math.cos(wanted[i] - e) for i, e in zip(members, even)))
        for i, e in zip(members, even):
            angle[i] = (e + turn) % (2 * math.pi)
            pos[i] = (c * RING_SPACING * math.cos(angle[i]),
                      c * RING_SPACING * math.sin(angle[i]))
    return np.round(pos, 9)


def error_colour(error_norm: float) -> Colour:
    """RGBA of an agent with error norm ``error_norm`` (log10 scale; grey for NaN)."""
    if error_norm is None or not np.isfinite(error_norm):
        return NO_SAMPLE
    level = math.log10(error_norm) if error_norm > 0 else LOG_ERROR_MIN
    u = min(1.0, max(0.0, (level - LOG_ERROR_MIN) / (LOG_ERROR_MAX - LOG_ERROR_MIN)))
    pos = u * (len(ERROR_SCALE) - 1)
    k = min(int(pos), len(ERROR_SCALE) - 2)
    w = pos - k
    a, b = ERROR_SCALE[k], ERROR_SCALE[k + 1]
    return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]), 1.0)


def arc_segments(pos: np.ndarray, arcs: np.ndarray) -> np.ndarray:
    """
    Segments of every arc: shaft from disc edge to disc edge, then two arrow-head strokes.

    An arc whose reverse arc exists is shifted sideways (to its right), so both show.

    Returns
    -------
    ndarray of float, shape (E * SEGMENTS_PER_ARC, 2, 2)
        Segment ``SEGMENTS_PER_ARC * e + s`` of arc ``e``: ``[[x0, y0], [x1, y1]]``.

    """
    arcs = np.asarray(arcs, dtype=np.int64).reshape(-1, 2)
    pairs = {(int(s), int(d)) for s, d in arcs}
    out = np.zeros((len(arcs) * SEGMENTS_PER_ARC, 2, 2))
    for e, (src, dst) in enumerate(arcs):
        a, b = pos[src], pos[dst]
        d = b - a
        length = float(np.hypot(*d)) or 1.0
        u = d / length
        normal = np.array([u[1], -u[0]])
        shift = normal * PAIR_OFFSET if (int(dst), int(src)) in pairs else 0.0
        start = a + u * NODE_RADIUS + shift
        tip = b - u * NODE_RADIUS + shift
        out[SEGMENTS_PER_ARC * e] = (start, tip)
        for s, sign in ((1, 1.0), (2, -1.0)):
            c, sn = math.cos(HEAD_ANGLE), math.sin(sign * HEAD_ANGLE)
            back = -u
            rot = np.array([c * back[0] - sn * back[1], sn * back[0] + c * back[1]])
            out[SEGMENTS_PER_ARC * e + s] = (tip, tip + rot * HEAD_LENGTH)
    return out


@dataclass(frozen=True)
class NetworkView:
    """
    What stays fixed for a topology: positions and arc segments.

    Parameters
    ----------
    n_agents : int
    arcs : ndarray of int, shape (E, 2)
        ``(src, dst)`` in the topology's (and ``links.json``'s) order.

    """

    n_agents: int
    arcs: np.ndarray
    #: ``(x, y)`` of each node (:func:`graph_layout`) and the arcs' segments
    #: (:func:`arc_segments`), computed once.
    positions: np.ndarray = field(init=False, repr=False)
    segments: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arcs = np.asarray(self.arcs, dtype=np.int64).reshape(-1, 2)
        object.__setattr__(self, 'arcs', arcs)
        pos = graph_layout(self.n_agents, arcs)
        object.__setattr__(self, 'positions', pos)
        object.__setattr__(self, 'segments', arc_segments(pos, arcs))

    def frame(self, t: float, error_norm: Sequence[float], reachable: Sequence[bool],
              links_up: Optional[Sequence[bool]]) -> 'NetworkFrame':
        """
        Return the picture at sim time ``t``.

        Parameters
        ----------
        t : float
            Sim time [s].
        error_norm : sequence of float, length N
            Per agent; NaN for an agent without a sample.
        reachable : sequence of bool, length N
            Per agent, the centralized reachability (False: ringed).
        links_up : sequence of bool, length E, or None
            Link state of each arc (None: not known yet, drawn down).

        """
        err = np.asarray(error_norm, dtype=float).reshape(self.n_agents)
        up = (np.zeros(len(self.arcs), dtype=bool) if links_up is None
              else np.asarray(links_up, dtype=bool).reshape(len(self.arcs)))
        colours = [LEADER_COLOUR] + [error_colour(float(v)) for v in err]
        finite = err[np.isfinite(err)]
        return NetworkFrame(
            t=float(t), positions=self.positions, node_colours=tuple(colours),
            unreachable=tuple(not bool(v) for v in np.asarray(reachable).reshape(-1)),
            arcs=self.arcs, links_up=tuple(bool(v) for v in up), segments=self.segments,
            max_error=float(finite.max()) if finite.size else float('nan'))


@dataclass(frozen=True)
class NetworkFrame:
    """
    One picture of the network (see :meth:`NetworkView.frame`).

    ``positions`` and ``node_colours`` are indexed by node (0 = leader); ``unreachable`` by
    agent - 1; ``links_up`` by arc; ``segments`` by ``SEGMENTS_PER_ARC * arc + stroke``.
    """

    t: float
    positions: np.ndarray
    node_colours: Tuple[Colour, ...]
    unreachable: Tuple[bool, ...]
    arcs: np.ndarray
    links_up: Tuple[bool, ...]
    segments: np.ndarray
    max_error: float

    def arc_colour(self, arc: int) -> Colour:
        """RGBA of arc ``arc`` (:data:`ARC_UP` or :data:`ARC_DOWN`)."""
        return ARC_UP if self.links_up[arc] else ARC_DOWN

    def caption(self) -> str:
        """Return the corner text: sim time and the largest error."""
        return f't = {self.t:6.2f} s   largest error {self.max_error:.3g}'


def _colour(c: Colour) -> dict:
    return {'r': float(c[0]), 'g': float(c[1]), 'b': float(c[2]), 'a': float(c[3])}


def _point(x: float, y: float) -> dict:
    return {'x': float(x), 'y': float(y), 'z': 0.0}


def _pose(x: float = 0.0, y: float = 0.0) -> dict:
    return {'position': _point(x, y), 'orientation': {'x': 0.0, 'y': 0.0, 'z': 0.0, 'w': 1.0}}


def _stamp(t: float) -> dict:
    sec, nsec = split_time(t)
    return {'sec': sec, 'nsec': nsec}


def _lines(segments: np.ndarray, colour: Colour, width: float) -> dict:
    return {'type': 2, 'pose': _pose(), 'thickness': width, 'scale_invariant': False,
            'points': [_point(*p) for seg in segments for p in seg], 'color': _colour(colour),
            'colors': [], 'indices': []}


def scene_update(frame: NetworkFrame) -> dict:
    """
    Return the frame as a ``foxglove.SceneUpdate`` message (JSON encoding, plain dicts).

    One entity ``network`` in frame :data:`SCENE_FRAME`: a sphere per node in its colour,
    the node ids as text, one line list for the up arcs and one for the down arcs
    (``LINE_LIST``, type 2), a ring (``LINE_LOOP``, type 1) per unreachable agent, and the
    caption.  Replaces the previous entity of the same id.
    """
    stamp = _stamp(frame.t)
    n = len(frame.node_colours)
    spheres = [{'pose': _pose(*frame.positions[i]),
                'size': {'x': 2 * NODE_RADIUS, 'y': 2 * NODE_RADIUS, 'z': 2 * NODE_RADIUS},
                'color': _colour(frame.node_colours[i])} for i in range(n)]
    texts = [{'pose': _pose(frame.positions[i][0], frame.positions[i][1] + RING_RADIUS + 0.1),
              'billboard': True, 'font_size': 14.0, 'scale_invariant': True,
              'color': _colour((0.0, 0.0, 0.0, 1.0)), 'text': 'L' if i == 0 else str(i)}
             for i in range(n)]
    top = float(frame.positions[:, 1].max()) + 1.0
    texts.append({'pose': _pose(0.0, top), 'billboard': True, 'font_size': 16.0,
                  'scale_invariant': True, 'color': _colour((0.0, 0.0, 0.0, 1.0)),
                  'text': frame.caption()})
    up = np.array(frame.links_up, dtype=bool)
    per_arc = frame.segments.reshape(-1, SEGMENTS_PER_ARC, 2, 2)
    lines = [_lines(per_arc[up].reshape(-1, 2, 2), ARC_UP, ARC_UP_WIDTH),
             _lines(per_arc[~up].reshape(-1, 2, 2), ARC_DOWN, ARC_DOWN_WIDTH)]
    ring = [(RING_RADIUS * math.cos(2 * math.pi * k / RING_POINTS),
             RING_RADIUS * math.sin(2 * math.pi * k / RING_POINTS)) for k in range(RING_POINTS)]
    for i, flag in enumerate(frame.unreachable, start=1):
        if flag:
            x, y = frame.positions[i]
            lines.append({'type': 1, 'pose': _pose(x, y), 'thickness': 0.05,
                          'scale_invariant': False, 'points': [_point(*p) for p in ring],
                          'color': _colour(RING_COLOUR), 'colors': [], 'indices': []})
    entity = {'timestamp': stamp, 'frame_id': SCENE_FRAME, 'id': 'network',
              'lifetime': {'sec': 0, 'nsec': 0}, 'frame_locked': False, 'metadata': [],
              'arrows': [], 'cubes': [], 'spheres': spheres, 'cylinders': [], 'lines': lines,
              'triangles': [], 'texts': texts, 'models': []}
    return {'deletions': [], 'entities': [entity]}


#: JSON schema of the scene channel; Foxglove recognizes the schema by its name.
SCENE_SCHEMA = {
    'title': 'foxglove.SceneUpdate', 'type': 'object',
    'properties': {'deletions': {'type': 'array'}, 'entities': {'type': 'array'}},
}


class SceneEncoder:
    """
    :func:`scene_update` as JSON bytes, fast: what does not change is serialized once.

    ``json.loads(encoder.encode(frame)) == scene_update(frame)`` for every frame of ``view``;
    encoding takes a fraction of building and dumping the dicts (the live view sends a scene
    several times a second from the monitor's thread).
    """

    def __init__(self, view: NetworkView) -> None:
        dump = _dump
        probe = view.frame(0.0, np.zeros(view.n_agents), np.ones(view.n_agents, dtype=bool),
                           np.ones(len(view.arcs), dtype=bool))
        entity = scene_update(probe)['entities'][0]
        # Spheres: everything but the colour, split around it.
        self._spheres = []
        for sphere in entity['spheres']:
            head = dump({k: v for k, v in sphere.items() if k != 'color'})[:-1]
            self._spheres.append(head + ', "color": ')
        self._texts = ', '.join(dump(t) for t in entity['texts'][:-1])
        self._caption = entity['texts'][-1]
        per_arc = view.segments.reshape(-1, SEGMENTS_PER_ARC, 2, 2)
        self._arc_points = [', '.join(dump(_point(*p)) for seg in arc for p in seg)
                            for arc in per_arc]
        self._lines = {
            up: (dump({k: v for k, v in _lines(per_arc[:0].reshape(-1, 2, 2),
                                               ARC_UP if up else ARC_DOWN,
                                               ARC_UP_WIDTH if up else ARC_DOWN_WIDTH).items()
                       if k != 'points'})[:-1] + ', "points": [')
            for up in (True, False)}
        ring = [(RING_RADIUS * math.cos(2 * math.pi * k / RING_POINTS),
                 RING_RADIUS * math.sin(2 * math.pi * k / RING_POINTS))
                for k in range(RING_POINTS)]
        self._rings = [dump({'type': 1, 'pose': _pose(*view.positions[i]), 'thickness': 0.05,
                             'scale_invariant': False, 'points': [_point(*p) for p in ring],
                             'color': _colour(RING_COLOUR), 'colors': [], 'indices': []})
                       for i in range(view.n_agents + 1)]
        rest = {k: v for k, v in entity.items()
                if k not in ('timestamp', 'spheres', 'lines', 'texts')}
        self._rest = dump(rest)[1:-1]

    def encode(self, frame: NetworkFrame) -> bytes:
        """Return ``scene_update(frame)`` serialized as JSON."""
        dump = _dump
        spheres = ', '.join(head + dump(_colour(c)) + '}'
                            for head, c in zip(self._spheres, frame.node_colours))
        caption = dict(self._caption, text=frame.caption())
        lines = []
        for up in (True, False):
            points = ', '.join(p for p, u in zip(self._arc_points, frame.links_up) if u == up)
            lines.append(self._lines[up] + points + ']}')
        lines += [self._rings[i] for i, flag in enumerate(frame.unreachable, start=1) if flag]
        return ('{"deletions": [], "entities": [{"timestamp": ' + dump(_stamp(frame.t))
                + ', ' + self._rest + ', "spheres": [' + spheres + '], "lines": ['
                + ', '.join(lines) + '], "texts": [' + self._texts + ', ' + dump(caption)
                + ']}]}').encode()


def _dump(value: object) -> str:
    return json.dumps(value, allow_nan=False)
