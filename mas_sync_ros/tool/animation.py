"""
The network's animation of a run (``mas-sync report --animate``): network.gif, network.mp4.

Each frame draws the network at one record as the live view does (core/netview.py): the
arcs up or down, each agent's error and reachability.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import numpy as np

from .report import pyplot, run_title
from ..core.tracefile import read_run


#: Most frames of an animation: a longer run is drawn every few records.
MAX_FRAMES = 300
#: Frames per second of the animation.
ANIMATION_FPS = 10
#: Size of the animation [inches] and its resolution [dots per inch].
ANIMATION_SIZE = (6.4, 4.8)
ANIMATION_DPI = 80
#: Colours of one GIF frame's palette (adaptive, no dithering: the same run gives the same file).
GIF_COLOURS = 64
#: The animation's file name in the report folder.
ANIMATION_FILE = 'network.gif'
#: The same frames as H.264 video, written where an ffmpeg exists (:func:`ffmpeg_executable`).
VIDEO_FILE = 'network.mp4'
#: Longest ffmpeg may take to finish the video once every frame is written, [s].
FFMPEG_TIMEOUT_S = 120.0


class NetworkFigure:
    """
    The animation's figure: the live scene's picture (``core.netview``) drawn by matplotlib.

    :meth:`draw` updates the artists to a :class:`~mas_sync_ros.core.netview.NetworkFrame`:
    ``arcs`` (a LineCollection, ``SEGMENTS_PER_ARC`` segments per arc, in the arcs' order),
    ``nodes`` (the discs, leader first), ``rings`` (unreachable agents) and ``caption``.
    """

    def __init__(self, view, title: str) -> None:
        from matplotlib.collections import LineCollection
        from ..core import netview
        self.netview = netview
        plt = pyplot()
        self.plt = plt
        self.fig, ax = plt.subplots(figsize=ANIMATION_SIZE, dpi=ANIMATION_DPI)
        self.ax = ax
        pos = view.positions
        self.arcs = LineCollection(view.segments, zorder=1)
        ax.add_collection(self.arcs)
        self.rings = ax.scatter([], [], s=1, facecolors='none', edgecolors='k', zorder=2)
        self.nodes = ax.scatter(pos[:, 0], pos[:, 1], zorder=3, edgecolors='none')
        self.pos = pos
        for i, (x, y) in enumerate(pos):
            ax.text(x, y, 'L' if i == 0 else str(i), ha='center', va='center', fontsize=6,
                    zorder=4, color='black')
        self.caption = ax.text(0.01, 0.99, '', transform=ax.transAxes, ha='left', va='top',
                               fontsize=8, family='monospace')
        ax.set_title(title, fontsize=8)
        ax.set_aspect('equal')
        margin = netview.RING_RADIUS + 0.3
        ax.set_xlim(pos[:, 0].min() - margin, pos[:, 0].max() + margin)
        ax.set_ylim(pos[:, 1].min() - margin, pos[:, 1].max() + margin + 0.8)
        ax.axis('off')
        self.fig.tight_layout()
        # Disc and ring sizes in points^2 from the scene's radii.
        scale = (ax.transData.transform((1.0, 0.0))[0] - ax.transData.transform((0.0, 0.0))[0])
        points = scale * 72.0 / ANIMATION_DPI
        self.nodes.set_sizes([(2 * netview.NODE_RADIUS * points) ** 2])
        self.rings.set_sizes([(2 * netview.RING_RADIUS * points) ** 2])
        self.width_points = points

    def draw(self, frame) -> None:
        """Show ``frame``: node colours, arc colours and widths, rings, caption."""
        nv = self.netview
        colours, widths = [], []
        for e, up in enumerate(frame.links_up):
            colour = frame.arc_colour(e)
            width = (nv.ARC_UP_WIDTH if up else nv.ARC_DOWN_WIDTH) * self.width_points
            colours += [colour] * nv.SEGMENTS_PER_ARC
            widths += [max(width, 0.5)] * nv.SEGMENTS_PER_ARC
        self.arcs.set_colors(colours)
        self.arcs.set_linewidths(widths)
        self.nodes.set_facecolors(frame.node_colours)
        marked = [i + 1 for i, flag in enumerate(frame.unreachable) if flag]
        self.rings.set_offsets(self.pos[marked] if marked else np.empty((0, 2)))
        self.caption.set_text(frame.caption())

    def image(self):
        """Render the figure; return the picture as an RGB PIL image."""
        from PIL import Image
        self.fig.canvas.draw()
        rgba = np.asarray(self.fig.canvas.buffer_rgba())
        return Image.fromarray(rgba[:, :, :3].copy())

    def close(self) -> None:
        """Close the figure."""
        self.plt.close(self.fig)


def animation_frames(n_records: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Record indices drawn: every record, or every k-th so that at most ``max_frames``."""
    step = max(1, math.ceil(n_records / max_frames))
    return np.arange(0, n_records, step)


def ffmpeg_executable() -> Optional[str]:
    """Return an ffmpeg to encode the video with: the PATH's, else imageio-ffmpeg's, or None."""
    import shutil
    found = shutil.which('ffmpeg')
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:  # the wheel has no binary for this platform
        return None


class VideoWriter:
    """
    Frames piped to ffmpeg as they are drawn: an H.264 MP4 that any player opens.

    The frames are not kept (a 300-frame run would hold half a gigabyte of RGB); the
    encoder is bit-exact and single-threaded, so the same frames give the same file.
    """

    def __init__(self, path: Path, ffmpeg: str, fps: float):
        self.path, self.ffmpeg, self.fps = Path(path), ffmpeg, fps
        self.proc = None
        self.size = None

    def add(self, image) -> None:
        """Append one RGB PIL image (every frame the size of the first)."""
        import subprocess
        if self.proc is None:
            self.size = image.size
            width, height = image.size
            self.proc = subprocess.Popen(
                [self.ffmpeg, '-loglevel', 'error', '-y', '-f', 'rawvideo', '-pix_fmt',
                 'rgb24', '-s', f'{width}x{height}', '-r', f'{self.fps:g}', '-i', '-',
                 '-vf', 'pad=ceil(iw/2)*2:ceil(ih/2)*2', '-c:v', 'libx264', '-pix_fmt',
                 'yuv420p', '-threads', '1', '-fflags', '+bitexact', '-flags:v', '+bitexact',
                 '-map_metadata', '-1', '-movflags', '+faststart', str(self.path)],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if image.size != self.size:
            raise ValueError(f'{self.path.name}: frame of {image.size}, not {self.size}')
        self.proc.stdin.write(image.tobytes())

    def close(self) -> Path:
        """Finish the file; return its path (``RuntimeError`` naming ffmpeg's complaint)."""
        import subprocess
        if self.proc is None:
            raise RuntimeError(f'{self.path.name}: no frame')
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=FFMPEG_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        err = self.proc.stderr.read().decode(errors='replace').strip().splitlines()
        self.proc.stderr.close()
        if self.proc.returncode != 0:
            self.path.unlink(missing_ok=True)
            raise RuntimeError(f'{self.path.name}: ffmpeg exited with status '
                               f'{self.proc.returncode}' + (f': {err[-1]}' if err else ''))
        return self.path

    def abort(self) -> None:
        """Stop ffmpeg and remove the unfinished file."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self.proc is not None:
            for stream in (self.proc.stdin, self.proc.stderr):
                try:
                    stream.close()
                except (OSError, ValueError):
                    pass
        self.path.unlink(missing_ok=True)


def animate(run_dir: Path, out_dir: Optional[Path] = None, max_frames: int = MAX_FRAMES,
            fps: float = ANIMATION_FPS, on_frame=None, video: bool = True) -> List[Path]:
    """
    Write ``network.gif`` (and ``network.mp4``): the network at the run's records.

    The picture is the live view's scene.

    Agents at the layout's fixed positions coloured by ``log10`` of their error norm,
    unreachable agents (the trace's centralized reachability) ringed, every arc in the
    colour of its link state in ``links.json`` at the frame's time, the time and the largest
    error in the corner.  One frame per record, or per few records
    (:func:`animation_frames`); deterministic.

    Parameters
    ----------
    run_dir : pathlib.Path
        A run directory (distributed or simulated): its trace and links.json.
    out_dir : pathlib.Path, optional
        Default ``run_dir/report``.
    max_frames : int
        Most frames.
    fps : float
        Frames per second of the GIF.
    on_frame : callable, optional
        ``(record index, NetworkFrame, NetworkFigure)`` after each frame is drawn.
    video : bool
        Also ``network.mp4`` (H.264, the same frames), where :func:`ffmpeg_executable`
        finds an ffmpeg.

    Returns
    -------
    list of pathlib.Path
        The GIF, then the MP4 when one was written.

    Raises
    ------
    RuntimeError
        When ffmpeg fails on the video (the GIF is written all the same).

    """
    from PIL import Image
    from ..core.links import LinkSchedule
    from ..core.netview import NetworkView
    from ..core.tracefile import LINKS_FILE
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / 'report'
    out.mkdir(parents=True, exist_ok=True)
    tr = read_run(run_dir)[1]
    schedule = LinkSchedule.load(run_dir / LINKS_FILE)
    n = tr['error_norm'].shape[1] - 1
    view = NetworkView(n, schedule.arcs)
    figure = NetworkFigure(view, run_title(run_dir))
    ffmpeg = ffmpeg_executable() if video else None
    writer = VideoWriter(out / VIDEO_FILE, ffmpeg, fps) if ffmpeg else None
    images = []
    try:
        for k in animation_frames(len(tr['t']), max_frames):
            t = float(tr['t'][k])
            true = tr['reachable_true'][k, 1:]
            frame = view.frame(t, tr['error_norm'][k, 1:], np.nan_to_num(true) > 0,
                               schedule.state_at(t))
            figure.draw(frame)
            rgb = figure.image()
            images.append(rgb.quantize(GIF_COLOURS, dither=Image.Dither.NONE))
            if writer is not None:
                writer.add(rgb)
            if on_frame is not None:
                on_frame(int(k), frame, figure)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        figure.close()
    path = out / ANIMATION_FILE
    images[0].save(path, save_all=True, append_images=images[1:], loop=0,
                   duration=int(round(1000 / fps)), optimize=False)
    return [path] if writer is None else [path, writer.close()]
