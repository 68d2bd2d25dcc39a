"""report --animate: the network's GIF, frame count and arc colours against links.json."""

import hashlib
import subprocess

from mas_sync_ros.core import netview
from mas_sync_ros.core.links import LinkSchedule
from mas_sync_ros.core.metrics import write_run
from mas_sync_ros.core.scenario import load_scenario
from mas_sync_ros.core.simulate import simulate
from mas_sync_ros.core.tracefile import read_trace
from mas_sync_ros.tool.animation import (animate, ANIMATION_FILE, animation_frames,
                                         ffmpeg_executable, VIDEO_FILE)
from mas_sync_ros.tool.cli import main as cli_main
import numpy as np  # noqa: I100, I201 (the ament linter's order)
import pytest

pytest.importorskip('matplotlib')
Image = pytest.importorskip('PIL.Image')
pytestmark = pytest.mark.unit


@pytest.fixture(scope='module')
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp('anim') / 'run'
    sc = load_scenario('counterexample_3', ['horizon=2', 'mode=sampled'])
    write_run(simulate(sc, seed=2), out)
    return out


def test_the_gif_has_one_frame_per_record_and_arcs_coloured_as_links_json(run_dir, tmp_path):
    tr = read_trace(run_dir / 'trace.csv')
    schedule = LinkSchedule.load(run_dir / 'links.json')
    seen = {}

    def check(k, frame, figure):
        colours = figure.arcs.get_colors()
        seen[k] = [tuple(colours[netview.SEGMENTS_PER_ARC * e]) for e in range(len(frame.arcs))]
        rings = {tuple(p) for p in figure.rings.get_offsets()}
        assert rings == {tuple(frame.positions[i]) for i in range(1, 4)
                         if tr['reachable_true'][k, i] == 0}

    path = animate(run_dir, tmp_path, on_frame=check, video=False)[0]
    assert path == tmp_path / ANIMATION_FILE
    assert not (tmp_path / VIDEO_FILE).exists()
    with Image.open(path) as gif:
        assert gif.n_frames == len(tr['t']) == 41
    # Arc colours at chosen frames: up where links.json has the link up at that time.
    changes = {int(np.searchsorted(tr['t'], t)) for t in schedule.times if t < tr['t'][-1]}
    chosen = sorted({0, 20, 40} | set(sorted(changes)[:3]))
    for k in chosen:
        up = schedule.state_at(float(tr['t'][k]))
        assert seen[k] == [netview.ARC_UP if u else netview.ARC_DOWN for u in up], k
    assert any(not u for k in chosen for u in schedule.state_at(float(tr['t'][k])))
    # Deterministic: the same run gives the same file.
    again = animate(run_dir, tmp_path / 'again', video=False)[0]
    assert hashlib.sha256(again.read_bytes()).digest() == \
        hashlib.sha256(path.read_bytes()).digest()


def test_a_long_run_is_drawn_every_few_records():
    assert list(animation_frames(5, 300)) == [0, 1, 2, 3, 4]
    frames = animation_frames(601, 300)
    assert len(frames) <= 300 and frames[1] == 3 and frames[0] == 0


def test_report_animate_on_the_command_line(run_dir, tmp_path, capsys):
    assert cli_main(['report', str(run_dir), '--animate', '--agent', '1',
                     '--out', str(tmp_path)]) == 0
    assert str(tmp_path / ANIMATION_FILE) in capsys.readouterr().out.split()
    with Image.open(tmp_path / ANIMATION_FILE) as gif:
        assert gif.n_frames == 41
    assert cli_main(['report', str(run_dir), '--animate', '--frames', '10', '--agent', '1',
                     '--out', str(tmp_path / 'ten')]) == 0
    with Image.open(tmp_path / 'ten' / ANIMATION_FILE) as gif:
        assert gif.n_frames == 9  # every 5th of 41 records
    assert cli_main(['report', str(run_dir), '--animate', '--frames', '0']) == 2
    assert '--frames 0: give 1 or more' in capsys.readouterr().err


def _decoded_frames(ffmpeg, path, size):
    """Return the video's frames as RGB arrays, decoded by ffmpeg."""
    raw = subprocess.run([ffmpeg, '-loglevel', 'error', '-i', str(path), '-f', 'rawvideo',
                          '-pix_fmt', 'rgb24', '-'], capture_output=True, check=True).stdout
    width, height = size
    width, height = width + width % 2, height + height % 2  # padded to even sizes
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, 3)


def test_the_video_has_the_gif_frames_in_order(run_dir, tmp_path):
    ffmpeg = ffmpeg_executable()
    if ffmpeg is None:
        pytest.skip('no ffmpeg (PATH or imageio-ffmpeg): no video to check')
    gif_path, video = animate(run_dir, tmp_path)
    assert video == tmp_path / VIDEO_FILE
    with Image.open(gif_path) as gif:
        size = gif.size
        gif_frames = []
        for k in range(gif.n_frames):
            gif.seek(k)
            gif_frames.append(np.asarray(gif.convert('RGB'), dtype=float))
    frames = _decoded_frames(ffmpeg, video, size)[:, :size[1], :size[0]].astype(float)
    assert len(frames) == len(gif_frames) == 41
    # Each video frame is its GIF frame (lossy codecs apart), closer to it than to any other
    # frame that looks different (the time in the corner, the arcs).
    for k in (0, 20, 40):
        own = np.mean(np.abs(frames[k] - gif_frames[k]))
        assert own < 3.0, k
        others = [np.mean(np.abs(frames[k] - g)) for j, g in enumerate(gif_frames)
                  if j != k and np.any(g != gif_frames[k])]
        assert own < min(others), k
    again = animate(run_dir, tmp_path / 'again')[1]
    assert again.read_bytes() == video.read_bytes()
