"""
Run keys (issue 30): the key file's checks, the MACs, and the codec's authenticated messages.

A MAC binds a message's exact bytes to its topic and run: any changed byte, another topic,
another run id or another key fails; the decoders refuse such a message (``mac``) before
they parse it, and read a genuine one exactly as rclpy does.
"""

import os
from pathlib import Path
import stat
import subprocess
import sys

from mas_sync_ros.core.agent import Sample
from mas_sync_ros.core.runkey import (FINGERPRINT_HEX, load_run_key, MAC_HEX, MIN_KEY_BYTES,
                                      open_json, open_text, RunKey, RunKeyError, sign_json,
                                      sign_text, write_run_key)
from mas_sync_ros.ros.cdr import (encode_header, encode_tick_done, peek_header, strip_mac,
                                  verify_header_mac)
from mas_sync_ros.ros.codec import LinkStateCodec, SampleCodec
from mas_sync_ros.ros.messages import BAD_MAC, DecodeError
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.unit

LABELS = ('q1_rad', 'q2_rad', 'dq1_rad_s', 'dq2_rad_s')
RUN = 'r3f9c01d2a4b6e8f0'
SECRET = bytes(range(40))
ARCS = np.array([[0, 1], [2, 1], [0, 2], [3, 2], [0, 3], [1, 3]])


def _key_file(tmp_path: Path, data: bytes = SECRET, mode: int = 0o600) -> Path:
    path = tmp_path / 'run.key'
    path.write_bytes(data)
    path.chmod(mode)
    return path


# --- the key file -------------------------------------------------------------------------


def test_a_good_key_file_loads_and_shows_only_its_fingerprint(tmp_path):
    key = load_run_key(str(_key_file(tmp_path)))
    assert len(key.fingerprint) == FINGERPRINT_HEX
    assert int(key.fingerprint, 16) >= 0
    assert key.fingerprint == RunKey(SECRET).fingerprint
    assert key.fingerprint != RunKey(SECRET[:-1] + b'x').fingerprint
    for text in (repr(key), str(key)):
        assert key.fingerprint in text and SECRET.hex() not in text


@pytest.mark.parametrize('case, expected', [
    ('missing', 'no such file'),
    ('short', f'at least {MIN_KEY_BYTES}'),
    ('group_readable', 'chmod 600'),
    ('world_readable', 'chmod 600'),
    ('directory', 'not a regular file'),
    ('huge', 'not a key file'),
])
def test_a_bad_key_file_is_one_line_naming_it(tmp_path, case, expected):
    path = tmp_path / 'run.key'
    if case == 'short':
        _key_file(tmp_path, SECRET[:MIN_KEY_BYTES - 1])
    elif case == 'group_readable':
        _key_file(tmp_path, mode=0o640)
    elif case == 'world_readable':
        _key_file(tmp_path, mode=0o604)
    elif case == 'directory':
        path.mkdir(mode=0o700)
    elif case == 'huge':
        _key_file(tmp_path, bytes(5000))
    with pytest.raises(RunKeyError) as err:
        load_run_key(str(path))
    text = str(err.value)
    assert text.startswith(f'run_key_file: {path}') and expected in text
    assert '\n' not in text


def test_an_unreadable_key_file_is_one_line_naming_it(tmp_path):
    """Read by a user the file does not let in (nobody, when the tests run as root)."""
    path = _key_file(tmp_path)
    path.chmod(0o600)
    code = ('import sys; from mas_sync_ros.core.runkey import load_run_key, RunKeyError\n'
            'try:\n    load_run_key(sys.argv[1])\nexcept RunKeyError as e:\n'
            '    print(e); sys.exit(2)\n')
    preexec, python = None, sys.executable
    if os.geteuid() == 0:
        # The venv's interpreter may live where nobody cannot go (/root); the module read
        # needs the standard library only.
        python = '/usr/bin/python3'
        if not os.access(python, os.X_OK):
            pytest.skip('running as root without a system python to drop privileges with')
        tmp_path.chmod(0o755)
        preexec = lambda: (os.setgid(65534), os.setuid(65534))  # noqa: E731
    env = {'PATH': '/usr/bin:/bin',
           'PYTHONPATH': str(Path(__file__).resolve().parents[2])}
    proc = subprocess.run([python, '-c', code, str(path)], capture_output=True,
                          text=True, preexec_fn=preexec, env=env, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stdout.strip() == f'run_key_file: {path}: not readable by this user'


def test_the_spawners_key_file_is_new_random_and_0600(tmp_path):
    first = write_run_key(tmp_path / 'a.key')
    second = write_run_key(tmp_path / 'b.key')
    assert stat.S_IMODE((tmp_path / 'a.key').stat().st_mode) == 0o600
    assert len((tmp_path / 'a.key').read_bytes()) == MIN_KEY_BYTES
    assert first.fingerprint != second.fingerprint
    assert load_run_key(str(tmp_path / 'a.key')).fingerprint == first.fingerprint
    with pytest.raises(RunKeyError, match='exists already'):
        write_run_key(tmp_path / 'a.key')


# --- MACs ---------------------------------------------------------------------------------


def test_a_mac_is_bound_to_its_bytes_topic_run_and_key():
    key = RunKey(SECRET)
    tag = key.channel('/links', RUN).tag(b'abc', b'def')
    assert len(tag) == MAC_HEX // 2
    assert key.channel('/links', RUN).tag(b'abcdef') == tag  # the concatenation
    assert key.channel('/links', RUN).tag(b'abcdeg') != tag
    assert key.channel('/clock/auth', RUN).tag(b'abcdef') != tag
    assert key.channel('/links', 'r2').tag(b'abcdef') != tag
    assert key.channel('/links', '').tag(b'abcdef') != tag
    assert RunKey(SECRET + b'!').channel('/links', RUN).tag(b'abcdef') != tag
    # No shifting of bytes between the topic and the run id gives the same channel.
    assert key.channel('/a', 'b').tag(b'') != key.channel('/ab', '').tag(b'')


def test_a_signed_text_opens_only_unchanged_on_its_channel():
    ch = RunKey(SECRET).channel('/ready', RUN)
    signed = sign_text(ch, f'{RUN}//agent_01/follower')
    assert open_text(ch, signed) == f'{RUN}//agent_01/follower'
    assert open_text(ch, signed.replace('agent_01', 'agent_02')) is None
    assert open_text(ch, f'{RUN}//agent_01/follower') is None
    assert open_text(RunKey(SECRET).channel('/ready', 'r2'), signed) is None
    assert open_text(ch, signed[:-1] + ('0' if signed[-1] != '0' else '1')) is None


def test_a_signed_json_object_stays_json_and_opens_only_unchanged():
    import json
    ch = RunKey(SECRET).channel('/run_config', RUN)
    text = json.dumps({'node': '/clock', 'config': {'run_key': 'ab'}}, sort_keys=True)
    signed = sign_json(ch, text)
    assert json.loads(signed)['node'] == '/clock' and len(json.loads(signed)['mac']) == MAC_HEX
    assert open_json(ch, signed) == text
    assert open_json(ch, signed.replace('/clock', '/clocx')) is None
    assert open_json(ch, text) is None
    assert open_json(RunKey(SECRET).channel('/run_config/nodes', RUN), signed) is None


# --- authenticated messages ---------------------------------------------------------------


def _keyed_codec(key=None, run=RUN):
    return SampleCodec(LABELS, key or RunKey(SECRET), run)


def _sample(tick=7):
    return Sample(tick, np.array([0.5, -1.25, 3.0, 1e-300]), stamp=tick * 0.01, hops=2)


def test_a_keyed_sample_reads_back_and_as_rclpy_reads_it():
    codec = _keyed_codec()
    sender = codec.sender(f'{RUN}/agent_7', '/agent_07/state')
    raw = sender.encode(_sample(), 0.07, 1.5, 3)
    msg = deserialize_message(raw, JointState)
    frame, mac = msg.header.frame_id.split('#')
    assert frame == f'{RUN}/agent_7' and len(mac) == MAC_HEX
    assert list(msg.position[4:]) == [0.07, 2.0, 1.5, 7.0, 3.0]
    for decoded in (codec.decode(raw, sender), codec.decode(raw, topic='/agent_07/state')):
        assert decoded.frame == f'{RUN}/agent_7'
        assert decoded.sample.tick == 7 and decoded.gain == 1.5 and decoded.late_ticks == 3
        np.testing.assert_array_equal(decoded.sample.x, _sample().x)
    # The general paths, through their own layouts, give the same.
    other = codec.sender(f'{RUN}/agent_8', '/agent_07/state')
    assert codec.decode(raw, other).frame == f'{RUN}/agent_7'
    assert codec.deserialize(raw).frame.startswith(f'{RUN}/agent_7#')


def test_every_changed_byte_of_a_keyed_sample_is_refused():
    codec = _keyed_codec()
    sender = codec.sender(f'{RUN}/agent_7', '/agent_07/state')
    raw = sender.encode(_sample(), 0.07)
    for i in range(len(raw)):
        changed = bytearray(raw)
        changed[i] ^= 0x01
        with pytest.raises(DecodeError) as err:
            codec.decode(bytes(changed), sender)
        assert err.value.reason in (BAD_MAC, 'malformed'), i
    # Bytes appended after the message are covered too.
    with pytest.raises(DecodeError, match=BAD_MAC):
        codec.decode(raw + b'\x00' * 4, sender)


def test_a_genuine_sample_moved_to_another_topic_run_key_or_tick_is_refused():
    codec = _keyed_codec()
    raw = codec.sender(f'{RUN}/agent_7', '/agent_07/state').encode(_sample(), 0.07)
    cases = {
        'topic': (codec, '/agent_08/state'),
        'run': (_keyed_codec(run='r2'), '/agent_07/state'),
        'key': (_keyed_codec(key=RunKey(SECRET + b'!')), '/agent_07/state'),
    }
    for why, (reader, topic) in cases.items():
        with pytest.raises(DecodeError, match=BAD_MAC):
            reader.decode(raw, reader.sender(f'{RUN}/agent_7', topic))
    # Another tick: the tick field rewritten (tick 7 -> 8) in the genuine bytes.
    old = np.float64(7.0).tobytes()
    at = raw.rindex(old)
    moved = raw[:at] + np.float64(8.0).tobytes() + raw[at + 8:]
    with pytest.raises(DecodeError, match=BAD_MAC):
        codec.decode(moved, topic='/agent_07/state')
    # Unkeyed bytes (a writer without the key, the run id copied) carry no MAC.
    plain = SampleCodec(LABELS).sender(f'{RUN}/agent_7').encode(_sample(), 0.07)
    with pytest.raises(DecodeError, match=BAD_MAC):
        codec.decode(plain, topic='/agent_07/state')


def test_a_keyed_codec_needs_its_channel():
    codec = _keyed_codec()
    with pytest.raises(ValueError):
        codec.sender(f'{RUN}/agent_7')
    raw = codec.sender(f'{RUN}/agent_7', '/agent_07/state').encode(_sample(), 0.07)
    with pytest.raises(ValueError):
        codec.decode(raw)


def test_keyed_link_states_read_back_and_forgeries_are_refused():
    key = RunKey(SECRET)
    codec = LinkStateCodec(ARCS, RUN, key.channel('/links', RUN))
    live = np.array([1, 0, 1, 1, 0, 1], dtype=bool)
    for until in (None, 2.5):
        raw = codec.encode(live, 1.25, until)
        t, got, held = codec.decode_state(raw)
        assert t == 1.25 and held == until
        np.testing.assert_array_equal(got, live)
        assert codec.deserialize(raw)[2] == until  # rclpy's path, the MAC stripped
        msg = deserialize_message(raw, JointState)
        assert msg.header.frame_id.startswith(f'{RUN}/links#')
    # "All up", with the run id copied, written without the key: refused.
    forged = LinkStateCodec(ARCS, RUN).encode(np.ones(6, dtype=bool), 1.25)
    with pytest.raises(DecodeError, match=BAD_MAC):
        codec.decode_state(forged)
    # The genuine state's values changed: refused.
    raw = codec.encode(live, 1.25)
    flipped = raw.replace(np.float64(0.0).tobytes(), np.float64(1.0).tobytes())
    with pytest.raises(DecodeError, match=BAD_MAC):
        codec.decode_state(flipped)


def test_keyed_headers_verify_and_give_the_frame_without_the_mac():
    ch = RunKey(SECRET).channel('/tick_done', RUN)
    raw = encode_tick_done(f'{RUN}/1,2,3', 120_000_000, ch)
    # Padded to 4 bytes by the sender (DDS would pad it between processes, after the MAC).
    assert len(raw) % 4 == 0
    for frame in ('a', 'ab', 'abc', 'abcd'):
        assert len(encode_header(5, frame, ch)) % 4 == 0
        assert peek_header(encode_header(5, frame, ch), ch) == (5, frame)
    assert peek_header(raw, ch) == (120_000_000, f'{RUN}/1,2,3')
    assert peek_header(raw)[1].startswith(f'{RUN}/1,2,3#')
    assert strip_mac(peek_header(raw)[1]) == f'{RUN}/1,2,3'
    # Far-future stamp in genuine bytes; another channel; no MAC at all.
    future = raw[:4] + (10 ** 6).to_bytes(4, 'little') + raw[8:]
    for bad, channel in ((future, ch), (raw, RunKey(SECRET).channel('/clock/auth', RUN)),
                         (encode_header(120_000_000, f'{RUN}/1,2,3'), ch)):
        with pytest.raises(DecodeError, match=BAD_MAC):
            verify_header_mac(bad, channel)
