"""The live view in process: a foxglove-sdk server on loopback and a websockets client."""

import json
from pathlib import Path
import socket
import sys
import threading
import time

from mas_sync_ros.core.netview import ARC_DOWN, ARC_UP
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.ros import live
import numpy as np
import pytest

pytest.importorskip('foxglove')
pytest.importorskip('websockets')
from support.foxglove_client import FoxgloveClient, open_connection  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402, I100

pytestmark = pytest.mark.unit
REPO = Path(__file__).resolve().parents[2]
#: Agents of the stuck-client test: records large enough (~9 kB of error norms, gains and
#: reachability each) that the kernel's socket buffers fill within a few thousand.
MANY_AGENTS = 300


@pytest.fixture
def view():
    sc = load_scenario('counterexample_3')
    arcs = sc.topology.arcs
    warned = []
    lv = live.open_live_view('127.0.0.1', 0, 3, arcs, sc.plant.state_labels,
                             [f'{s}->{d}' for s, d in arcs], warned.append)
    assert lv is not None and not warned
    yield lv
    lv.close()


def _record(lv, k, n_arcs):
    err = np.array([1e-3 * (k + 1), np.nan, 2.0 ** -k])
    lv.record(0.05 * k, np.array([1.0, 2.0, 3.0, float(k)]), err, np.array([1.0, 2.0, 3.0]),
              np.array([True, False, True]), np.array([True, True, k % 2 == 0]),
              np.arange(n_arcs) % 2 == k % 2, 0.25, k)


def test_a_client_hears_server_info_channels_and_every_record(view):
    client = FoxgloveClient(f'ws://127.0.0.1:{view.port}')
    assert client.wait_for(lambda c: c.server_info and len(c.channels) == len(live.SCHEMAS), 5)
    assert client.server_info['name'] == live.SERVER_NAME
    assert {t: c['schemaName'] for t, c in client.channels.items()} == {
        t: s['title'] for t, s in live.SCHEMAS.items()}
    assert all(c['encoding'] == 'json' for c in client.channels.values())
    client.subscribe(list(live.SCHEMAS))
    client.poll(0.3)
    n_arcs = len(view.view.arcs)
    for k in range(4):
        _record(view, k, n_arcs)
    assert client.wait_for(lambda c: len(c.messages.get(live.TOPIC_RUN, ())) == 4, 5)
    agents = client.messages[live.TOPIC_AGENTS]
    assert [t for t, _ in agents] == [0, 50_000_000, 100_000_000, 150_000_000]
    t, last = agents[-1]
    assert last['header']['stamp'] == {'sec': 0, 'nanosec': 150_000_000}
    assert last['name'] == ['agent_1', 'agent_2', 'agent_3']
    assert last['position'] == [0.004, None, 0.125]  # no sample: null
    assert last['velocity'] == [1.0, 2.0, 3.0] and last['effort'] == [1.0, 0.0, 1.0]
    assert [m['data'] for _, m in client.messages[live.TOPIC_UNREACHABLE]] == [0, 1, 0, 1]
    assert client.messages[live.TOPIC_LEADER][-1][1]['position'] == [1.0, 2.0, 3.0, 3.0]
    links = client.messages[live.TOPIC_LINKS][-1][1]
    assert links['name'][0] == f'{view.view.arcs[0][0]}->{view.view.arcs[0][1]}'
    assert links['position'] == [float(k % 2 == 1) for k in range(n_arcs)]
    run = client.messages[live.TOPIC_RUN][-1][1]
    assert run['max_error'] == 0.125 and run['unreachable'] == 1
    assert run['late_percent'] == 25.0 and run['missing_records'] == 3
    assert run['real_time_factor'] > 0
    # The scene: at most one per SCENE_PERIOD_S of wall time, the first one at once.
    scene = client.messages[live.TOPIC_NETWORK][0][1]['entities'][0]
    assert scene['lines'][0]['color'] == dict(zip('rgba', ARC_UP))
    assert scene['lines'][1]['color'] == dict(zip('rgba', ARC_DOWN))
    view.diagnostics(0.15, [])
    assert client.wait_for(lambda c: live.TOPIC_DIAGNOSTICS in c.messages, 5)
    client.close()


def test_a_stuck_client_does_not_hold_up_the_monitor(view):
    """A client that reads nothing: its messages are dropped, record() does not wait."""
    stuck = open_connection(f'ws://127.0.0.1:{view.port}', max_queue=1, close_timeout=0.5)
    reader = FoxgloveClient(f'ws://127.0.0.1:{view.port}')
    assert reader.wait_for(lambda c: len(c.channels) == len(live.SCHEMAS), 5)
    ids = [c['id'] for c in reader.channels.values()]
    stuck.send(json.dumps({'op': 'subscribe', 'subscriptions': [
        {'id': k, 'channelId': i} for k, i in enumerate(ids)]}))
    reader.subscribe([live.TOPIC_RUN])
    time.sleep(0.3)
    n_arcs = len(view.view.arcs)
    started = time.perf_counter()
    longest = 0.0
    for k in range(3000):  # ~ 3000 x 6 messages: far beyond the stuck client's backlog
        t0 = time.perf_counter()
        _record(view, k, n_arcs)
        longest = max(longest, time.perf_counter() - t0)
    total = time.perf_counter() - started
    print(f'3000 records with a stuck client: {total:.2f} s, longest {longest * 1e3:.1f} ms')
    assert total < 5.0 and longest < 0.1, (total, longest)
    # The reading client got the last record all the same, and the run's sim time with it.
    assert reader.wait_for(
        lambda c: c.messages.get(live.TOPIC_RUN, [(0, {})])[-1][1].get('sim_time_s')
        == pytest.approx(0.05 * 2999), 10)
    assert 'time' in reader.server_info['capabilities']
    assert reader.wait_for(lambda c: c.times and c.times[-1] == round(0.05 * 2999 * 1e9), 10)
    assert not reader.closed
    reader.close()
    stuck.close()


def test_a_stuck_client_is_dropped_and_a_reading_one_is_not():
    """Once what is queued for a client that reads nothing fills, the server closes it."""
    n = MANY_AGENTS
    arcs = np.array([(i, i % n + 1) for i in range(1, n + 1)] + [(0, 1)])
    lv = live.open_live_view('127.0.0.1', 0, n, arcs, ['x'], [f'{s}->{d}' for s, d in arcs],
                             pytest.fail)
    url = f'ws://127.0.0.1:{lv.port}'
    try:
        stuck = open_connection(url, max_queue=1, close_timeout=0.5)
        reader = FoxgloveClient(url)
        assert reader.wait_for(lambda c: len(c.channels) == len(live.SCHEMAS), 5)
        ids = [c['id'] for c in reader.channels.values()]
        stuck.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': k, 'channelId': i} for k, i in enumerate(ids)]}))
        reader.subscribe([live.TOPIC_RUN])  # small messages: a reader that keeps up
        time.sleep(0.3)
        done = threading.Event()

        def read():
            while not done.is_set():
                reader.poll(0.05)
        polling = threading.Thread(target=read, daemon=True)
        polling.start()
        err, ones = np.linspace(1e-3, 1.0, n), np.ones(n, bool)
        last = 3000
        for k in range(last + 1):
            lv.record(0.01 * k, np.array([float(k)]), err, err, ones, ones, None, 0.0, 0)
        # What the stuck client finds when it reads at last: what the kernel held for it,
        # then the end of the stream.
        frames = 0
        with pytest.raises(ConnectionClosed):
            while True:
                stuck.recv(timeout=5.0)
                frames += 1
        time.sleep(1.0)
        done.set()
        polling.join()
        assert reader.wait_for(lambda c: c.times and c.times[-1] == round(0.01 * last * 1e9),
                               10), (reader.closed, len(reader.times), reader.times[-1:])
        assert not reader.closed
        # A reader slower than this loop loses old data messages (the SDK's backlog), not the
        # newest one, and not its connection.
        got = [m['sim_time_s'] for _, m in reader.messages[live.TOPIC_RUN]]
        assert got[-1] == pytest.approx(0.01 * last) and got == sorted(got)
        print(f'stuck client: {frames} frames, then closed; '
              f'reader: {len(got)} of {last + 1} records, {len(reader.times)} times')
    finally:
        lv.close()


def test_a_busy_port_or_a_missing_sdk_is_one_warning(monkeypatch):
    sc = load_scenario('counterexample_3')
    arcs = sc.topology.arcs
    names = [f'{s}->{d}' for s, d in arcs]
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        port = busy.getsockname()[1]
        warned = []
        assert live.open_live_view('127.0.0.1', port, 3, arcs, sc.plant.state_labels, names,
                                   warned.append) is None
        assert len(warned) == 1 and warned[0].startswith(
            f'live view off: cannot serve on 127.0.0.1:{port}: ')
    monkeypatch.setitem(sys.modules, 'foxglove', None)
    warned = []
    assert live.open_live_view('127.0.0.1', 0, 3, arcs, sc.plant.state_labels, names,
                               warned.append) is None
    assert warned == ['live view off: foxglove-sdk is not installed (pip install foxglove-sdk)']


def test_the_shipped_layout_is_the_generated_one():
    shipped = (REPO / 'config' / live.LAYOUT_FILE).read_text()
    assert shipped == live.foxglove_layout(30)
    layout = json.loads(shipped)
    text = json.dumps(layout)
    for topic in (live.TOPIC_NETWORK, live.TOPIC_AGENTS, live.TOPIC_RUN,
                  live.TOPIC_DIAGNOSTICS):
        assert topic in text
    assert '/monitor/agents.position[29].@log10' in text


def test_spawn_live_options_reach_the_monitor_only_and_bad_ones_are_one_line(capsys):
    from mas_sync_ros.spawner import cli as spawn, plan
    from mas_sync_ros.core import codes
    cmds = dict(plan.node_commands(plan.RunConfig(Path('/p'), 'counterexample_3', 3, Path('/o'),
                                                  7, live=plan.LiveAddress(9000, '127.0.0.1'))))
    assert [n for n, argv in cmds.items() if 'live_port:=9000' in argv] == ['monitor']
    for argv, message in [
            (['--live', '0'], '--live: port 0 is out of range: give 1..65535'),
            (['--live', '--live-address', 'x'], "--live-address: 'x' is not an IPv4 address"),
            (['--live', '--nodes', 'agents:1-3', '--seed', '1', '--domain-id', '5'],
             '--live: the monitor runs on another host')]:
        assert spawn.main(['--scenario', 'counterexample_3', *argv]) == codes.EXIT_USAGE
        assert message in capsys.readouterr().err


def test_what_is_logged_before_close_reaches_a_connected_client():
    """The final status goes out at the monitor's exit, right before the server stops."""
    sc = load_scenario('counterexample_3')
    arcs = sc.topology.arcs
    for attempt in range(5):
        lv = live.open_live_view('127.0.0.1', 0, 3, arcs, sc.plant.state_labels,
                                 [f'{s}->{d}' for s, d in arcs], lambda _: None)
        client = FoxgloveClient(f'ws://127.0.0.1:{lv.port}')
        assert client.wait_for(lambda c: len(c.channels) == len(live.SCHEMAS), 5)
        client.subscribe([live.TOPIC_DIAGNOSTICS])
        client.poll(0.3)
        lv.diagnostics(0.1, [])
        lv.diagnostics(0.2, [])
        lv.close()
        client.poll(1.0)
        got = [t for t, _ in client.messages.get(live.TOPIC_DIAGNOSTICS, ())]
        client.close()
        assert got == [100_000_000, 200_000_000], (attempt, got)
