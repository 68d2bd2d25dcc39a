"""The live view of a real run: a websockets client on the monitor's Foxglove server."""

import os
import socket
import time

from mas_sync_ros.core import codes
from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.netview import SEGMENTS_PER_ARC
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.ros import live
from mas_sync_ros.spawner import supervise
import numpy as np  # noqa: I100, I201 (the ament linter's order)
import pytest

pytest.importorskip('foxglove')
pytest.importorskip('websockets')
from support.foxglove_client import FoxgloveClient, open_connection  # noqa: E402
from support.runs import domain as run_domain, spawn_argv  # noqa: E402

pytestmark = pytest.mark.system


def _values(numbers):
    """JSON numbers as floats, null as NaN (what the live view sends for NaN)."""
    return np.array([np.nan if v is None else v for v in numbers], dtype=float)


def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _connect(url, run, **options):
    """Connect once the monitor's server listens (it starts with the monitor)."""
    deadline = time.monotonic() + 60
    while True:
        try:
            return options.pop('factory', FoxgloveClient)(url, **options)
        except OSError:
            if time.monotonic() > deadline or run.poll() is not None:
                raise
            time.sleep(0.1)


def test_a_live_client_hears_the_trace_and_a_stuck_one_holds_nothing_up(prefix, tmp_path):
    out = tmp_path / 'run'
    domain = run_domain(53)
    port = _free_port()
    url = f'ws://127.0.0.1:{port}'
    with supervise.ProcessGroup(tmp_path / 'logs') as group:
        run = group.start('run', spawn_argv(prefix, out, domain, 6.0) + ['--live', str(port)],
                          dict(os.environ))
        client = _connect(url, run)
        assert client.wait_for(lambda c: c.server_info and len(c.channels) == len(live.SCHEMAS),
                               10)
        # A client that subscribes to everything and then reads nothing.
        stuck = _connect(url, run, factory=open_connection, max_queue=1, close_timeout=0.5)
        stuck.send(json_subscribe([c['id'] for c in client.channels.values()]))
        client.subscribe(list(live.SCHEMAS))
        while run.poll() is None:
            client.poll(0.2)
        code = run.wait(timeout=180)
        client.poll(0.5)
        stuck.close()
    assert code == codes.EXIT_OK
    assert client.server_info['name'] == live.SERVER_NAME
    assert {t: c['schemaName'] for t, c in client.channels.items()} == {
        t: s['title'] for t, s in live.SCHEMAS.items()}
    tr = read_trace(out / 'trace.csv')
    row = {round(t * 1e9): k for k, t in enumerate(tr['t'])}
    agents = client.messages[live.TOPIC_AGENTS]
    # Every record of the run (121 in 6 s at 50 ms), each equal to the trace's at its time.
    assert len(agents) == len(tr['t']) == 121
    for log_time, msg in agents:
        k = row[log_time]
        stamp = msg['header']['stamp']
        assert stamp['sec'] * 1_000_000_000 + stamp['nanosec'] == log_time
        np.testing.assert_allclose(_values(msg['position']), tr['error_norm'][k, 1:], rtol=0,
                                   atol=1e-12)
        np.testing.assert_allclose(_values(msg['velocity']), tr['gain'][k, 1:], rtol=0,
                                   atol=1e-12)
        np.testing.assert_array_equal(msg['effort'], tr['reachable'][k, 1:])
    for log_time, msg in client.messages[live.TOPIC_LEADER]:
        np.testing.assert_allclose(_values(msg['position']), tr['x'][row[log_time], 0], rtol=0,
                                   atol=1e-12)
    unreachable = [(t, m['data']) for t, m in client.messages[live.TOPIC_UNREACHABLE]]
    assert unreachable == [(t, int((tr['reachable_true'][row[t], 1:] == 0).sum()))
                           for t, _ in unreachable]
    assert len(unreachable) == 121
    # The link states are those of links.json at each record's time.
    schedule = LinkSchedule.load(out / 'links.json')
    links = client.messages[live.TOPIC_LINKS]
    assert len(links) == 121
    for log_time, msg in links:
        assert msg['name'] == [f'{s}->{d}' for s, d in schedule.arcs]
        np.testing.assert_array_equal(np.array(msg['position'], dtype=bool),
                                      schedule.state_at(log_time * 1e-9))
    runs = client.messages[live.TOPIC_RUN]
    for log_time, msg in runs:
        k = row[log_time]
        assert msg['max_error'] == pytest.approx(np.nanmax(tr['error_norm'][k, 1:]), abs=1e-12)
        # Lockstep: no late input (unknown, null, before the agents' first counts arrive).
        assert msg['late_percent'] in (None, 0.0) and msg['missing_records'] == 0
    assert runs[-1][1]['sim_time_s'] == pytest.approx(6.0)
    assert runs[-1][1]['late_percent'] == 0.0
    assert any(m['real_time_factor'] for _, m in runs)
    # Scenes: arcs drawn up exactly where links.json has them up at the scene's time.
    scenes = client.messages[live.TOPIC_NETWORK]
    assert scenes
    for log_time, msg in scenes:
        entity = msg['entities'][0]
        up = schedule.state_at(log_time * 1e-9)
        up_points, down_points = (len(entity['lines'][j]['points']) for j in (0, 1))
        assert up_points == 2 * SEGMENTS_PER_ARC * up.sum()
        assert down_points == 2 * SEGMENTS_PER_ARC * (~up).sum()
    statuses = [m for _, m in client.messages[live.TOPIC_DIAGNOSTICS]]
    assert statuses and statuses[-1]['status'][0]['message'] == 'finished, clean'


def json_subscribe(channel_ids):
    import json
    return json.dumps({'op': 'subscribe', 'subscriptions': [
        {'id': k, 'channelId': i} for k, i in enumerate(channel_ids)]})
