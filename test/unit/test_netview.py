"""The picture of the network: layout, colours, arcs and the Foxglove scene (no ROS)."""

import json

from mas_sync_ros.core import netview
from mas_sync_ros.core.scenario import load_scenario
import numpy as np
import pytest

pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def paper():
    sc = load_scenario('paper_manipulators_30')
    return sc, netview.NetworkView(sc.n_agents, sc.topology.arcs)


def test_layout_puts_the_leader_in_the_centre_and_agents_on_hop_rings(paper):
    sc, view = paper
    hops = netview.hop_layers(sc.n_agents, sc.topology.arcs)
    pins = [int(i) for i in sc.topology.pins]
    assert hops[0] == 0 and all(hops[i] == 1 for i in pins)
    assert sorted(i for i in range(1, 31) if hops[i] == 1) == sorted(pins)
    pos = view.positions
    assert tuple(pos[0]) == (0.0, 0.0)
    np.testing.assert_allclose(np.hypot(pos[1:, 0], pos[1:, 1]),
                               hops[1:] * netview.RING_SPACING, atol=1e-8)
    # No two nodes share a position, and the layout is the same every time.
    assert len({tuple(p) for p in pos}) == 31
    np.testing.assert_array_equal(netview.graph_layout(30, sc.topology.arcs), pos)


def test_an_agent_no_path_reaches_gets_a_last_ring():
    pos = netview.graph_layout(3, np.array([[0, 1], [1, 2]]))
    assert np.hypot(*pos[3]) == pytest.approx(3 * netview.RING_SPACING)


def test_error_colours_run_from_green_to_red_on_a_log_scale():
    low = netview.error_colour(10 ** netview.LOG_ERROR_MIN)
    high = netview.error_colour(10 ** netview.LOG_ERROR_MAX)
    assert low[:3] == pytest.approx(netview.ERROR_SCALE[0])
    assert high[:3] == pytest.approx(netview.ERROR_SCALE[-1])
    mid = netview.error_colour(10 ** ((netview.LOG_ERROR_MIN + netview.LOG_ERROR_MAX) / 2))
    assert mid[:3] == pytest.approx(netview.ERROR_SCALE[1])
    # Clamped beyond the scale; zero is the bottom; no sample is grey.
    assert netview.error_colour(1e30) == high and netview.error_colour(0.0) == low
    assert netview.error_colour(float('nan')) == netview.NO_SAMPLE


def test_arc_segments_join_the_discs_and_separate_reverse_pairs():
    pos = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]])
    seg = netview.arc_segments(pos, np.array([[0, 1], [1, 2], [2, 1]]))
    assert seg.shape == (3 * netview.SEGMENTS_PER_ARC, 2, 2)
    shaft = seg[0]
    np.testing.assert_allclose(shaft, [[netview.NODE_RADIUS, 0], [2 - netview.NODE_RADIUS, 0]])
    # 1->2 and 2->1 are shifted to opposite sides; the head strokes start at the tip.
    assert seg[3][0][1] == pytest.approx(-netview.PAIR_OFFSET)
    assert seg[6][0][1] == pytest.approx(netview.PAIR_OFFSET)
    np.testing.assert_allclose(seg[4][0], seg[3][1])


def test_scene_update_draws_every_node_arc_and_unreachable_agent(paper):
    sc, view = paper
    n_arcs = len(sc.topology.arcs)
    up = np.arange(n_arcs) % 3 != 0
    err = np.full(30, 1e-3)
    err[4] = np.nan
    reach = np.ones(30, dtype=bool)
    reach[[6, 9]] = False
    frame = view.frame(2.5, err, reach, up)
    scene = json.loads(json.dumps(netview.scene_update(frame), allow_nan=False))
    entity, = scene['entities']
    assert entity['timestamp'] == {'sec': 2, 'nsec': 500_000_000}
    assert entity['frame_id'] == netview.SCENE_FRAME
    assert len(entity['spheres']) == 31
    assert entity['spheres'][5]['color'] == dict(zip('rgba', netview.NO_SAMPLE))
    assert entity['spheres'][1]['color'] == dict(zip('rgba', netview.error_colour(1e-3)))
    up_lines, down_lines, *rings = entity['lines']
    points = 2 * netview.SEGMENTS_PER_ARC
    assert len(up_lines['points']) == points * up.sum()
    assert len(down_lines['points']) == points * (~up).sum()
    assert up_lines['color'] == dict(zip('rgba', netview.ARC_UP))
    assert down_lines['color'] == dict(zip('rgba', netview.ARC_DOWN))
    centres = [(r['pose']['position']['x'], r['pose']['position']['y']) for r in rings]
    assert centres == [tuple(view.positions[7]), tuple(view.positions[10])]
    assert entity['texts'][-1]['text'] == 't =   2.50 s   largest error 0.001'
    assert frame.arc_colour(0) == netview.ARC_DOWN and frame.arc_colour(1) == netview.ARC_UP


def test_a_frame_before_the_first_link_state_draws_every_arc_down(paper):
    sc, view = paper
    frame = view.frame(0.0, np.zeros(30), np.zeros(30, dtype=bool), None)
    assert not any(frame.links_up) and all(frame.unreachable)
    assert np.isnan(view.frame(0.0, np.full(30, np.nan), np.ones(30), None).max_error)


def test_the_scene_encoder_writes_what_scene_update_builds(paper):
    sc, view = paper
    encoder = netview.SceneEncoder(view)
    rng = np.random.default_rng(3)
    for k in range(10):
        err = 10 ** rng.uniform(-8, 3, 30)
        err[k] = np.nan
        frame = view.frame(0.37 * k, err, rng.random(30) < 0.5,
                           rng.random(len(view.arcs)) < 0.5 if k else None)
        assert json.loads(encoder.encode(frame)) == netview.scene_update(frame), k
