"""A video of one closed-loop game (``snn-pinball loop --video OUT.gif|OUT.mp4``).

Each video frame shows, left to right:

- the whole table with the camera's field of view (white square);
- the camera's 128 x 128 view of the playfield as it rendered it, with the
  camera's events since the previous video frame (green ON, red OFF), both
  strike regions (orange outlines, ``StrikePolicy.regions``), the decoded ball
  position of the latest package (blue ring), the policy's prediction (magenta
  cross, joined to the decoded position) and a flipper filled in yellow in the
  frames where a command acts on it;
- the spike counts of the eight DS populations ds_0 .. ds_315 in that package
  (polar bars, each at its preferred direction) and of the 36 angle-readout
  neurons (bars, the decoded direction as a line);

and a text line with the game time, the ball, the hits and the commands so far.

What it draws is kept while the loop runs, only when asked and only for the
first ``video_s`` seconds: ``loop.trace = Trace(video_s=...)`` before
``loop.run()`` (``closed_loop.loop.Trace``: per frame the scene and the
events, per package the decoded state, the prediction and the DS/readout
counts). Game frames (60 fps) are shown at ``fps`` (default 30): each video
frame shows the last of the game frames it covers and the events of all of them.

Written with matplotlib's animation writers: ``PillowWriter`` for ``.gif``,
``FFMpegWriter`` for ``.mp4`` (ffmpeg from the ``imageio-ffmpeg`` package when
it is installed, else from PATH), atomically (``snn_graph.atomic``).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snn_graph.atomic import atomic_path
from snn_graph.errors import InputError

from .reporting import pyplot

SUFFIXES = (".gif", ".mp4")
HIGHLIGHT = "#ffe000"  # a flipper a command acts on
ON_RGB, OFF_RGB = (0.1, 0.95, 0.1), (1.0, 0.15, 0.15)
DECODED, PREDICTED, REGION = "#2a7fff", "#ff3cff", "tab:orange"
FIG_PX = (640, 320)  # even sides: h264 needs them
DPI = 80


def check_video_path(path) -> Path:
    """``path`` as a Path if a video can be written there: a known suffix (``SUFFIXES``) and, for
    ``.mp4``, an ffmpeg. Raises ``InputError`` (the CLI's exit 2) otherwise."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"--video {path}: cannot write a video with the suffix {path.suffix or '(none)'!r}",
                         fix="name the file OUT.gif (no extra package) or OUT.mp4 (needs ffmpeg)")
    if path.exists() and not path.is_file():
        raise InputError(f"--video {path} is a directory", fix="name a file, e.g. OUT.gif")
    if suffix == ".mp4":
        ffmpeg_exe()
    return path


def check_video(path, seconds: float, fps: float, game_fps: float = 60.0) -> Path:
    """The ``--video``, ``--video-s`` and ``--video-fps`` of a game, checked before it is played."""
    if not seconds > 0:
        raise InputError(f"--video-s {seconds:g} must be > 0 (seconds of game in the video)", fix="e.g. --video-s 20")
    frame_plan(1, game_fps, fps)
    return check_video_path(path)


def ffmpeg_exe() -> str:
    """The ffmpeg binary for ``.mp4``: imageio-ffmpeg's, else one on PATH."""
    try:
        import imageio_ffmpeg
    except ImportError:
        exe = shutil.which("ffmpeg")
        if exe is None:
            raise InputError("writing an .mp4 needs ffmpeg, and none was found (no imageio-ffmpeg package, "
                             "no ffmpeg on PATH)",
                             fix="write a .gif instead (--video game.gif), or install imageio-ffmpeg "
                                 "(pip install 'snn-compile[video]')") from None
        return exe
    return imageio_ffmpeg.get_ffmpeg_exe()


@dataclass
class VideoInfo:
    """What ``write_video`` wrote: ``shown[k]`` the game frame video frame ``k`` shows, ``commands[k]``
    (left, right) the commands that act in the game frames it covers; ``to_px(x, y)`` maps playfield px
    to (column, row) of the camera panel in a frame's image."""

    path: Path
    n_frames: int
    fps: float
    shown: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    camera_box: tuple = ()  # (x0, y0, x1, y1) of the camera panel's image, in frame px (rows down)
    fov: tuple = ()  # (x0, y0, size) of the camera's field of view, playfield px

    def to_px(self, x: float, y: float) -> tuple[float, float]:
        c0, r0, c1, r1 = self.camera_box
        fx, fy, s = self.fov
        return c0 + (x - fx) / s * (c1 - c0), r0 + (y - fy) / s * (r1 - r0)


def frame_plan(n_game: int, game_fps: float, fps: float) -> list[tuple[int, int]]:
    """Video frames of ``n_game`` recorded game frames at ``fps``: per video frame the half-open range
    ``[a, b)`` of game frames (indices into the record) it covers; it shows frame ``b - 1``."""
    if not 0 < fps <= game_fps:
        raise InputError(f"--video-fps {fps:g} must lie in (0, {game_fps:g}] (the game's frame rate)",
                         fix="e.g. --video-fps 30")
    step = game_fps / fps
    out, a, k = [], 0, 1
    while a < n_game:
        b = min(max(int(math.floor(k * step + 1e-9)), a + 1), n_game)
        out.append((a, b))
        a, k = b, k + 1
    return out


def capsule_outline(a, b, r, n: int = 24) -> np.ndarray:
    """Outline (m, 2) of the points within ``r`` of the segment ``a``-``b``: two half circles joined."""
    (ax, ay), (bx, by) = a, b
    u = math.atan2(by - ay, bx - ax)
    q_b = np.linspace(u - math.pi / 2, u + math.pi / 2, n)
    q_a = np.linspace(u + math.pi / 2, u + 3 * math.pi / 2, n)
    return np.r_[np.c_[bx + r * np.cos(q_b), by + r * np.sin(q_b)],
                 np.c_[ax + r * np.cos(q_a), ay + r * np.sin(q_a)]]


def region_outline(region) -> np.ndarray:
    """Outline of a strike region (``closed_loop.policy``: Capsule, Triangle or Disc)."""
    from closed_loop.policy import Capsule, Disc, Triangle

    if isinstance(region, Capsule):
        return capsule_outline(region.a, region.b, region.r)
    if isinstance(region, Triangle):
        return np.asarray(region.vertices, dtype=np.float64)
    if isinstance(region, Disc):
        q = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
        return np.c_[region.cx + region.r * np.cos(q), region.cy + region.r * np.sin(q)]
    raise TypeError(f"no outline for a strike region of type {type(region).__name__}")


def _movie_writer(path: Path, fps: float):
    """matplotlib's writer for ``path``'s suffix, and the rc settings it needs while it writes."""
    from matplotlib import animation

    if path.suffix.lower() == ".gif":
        from PIL import Image

        class PalettedPillowWriter(animation.PillowWriter):
            """PillowWriter keeping each frame as a 256-colour image as soon as it is grabbed (a third of
            the memory of its RGB frames; a GIF holds 256 colours anyway)."""

            def grab_frame(self, **savefig_kwargs):
                super().grab_frame(**savefig_kwargs)
                frames = getattr(self, "_frames", None)
                if frames and frames[-1].mode == "RGB":
                    frames[-1] = frames[-1].quantize(256, method=Image.Quantize.FASTOCTREE)

        return PalettedPillowWriter(fps=fps), {}
    writer = animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p", "-crf", "23"])
    return writer, {"animation.ffmpeg_path": ffmpeg_exe()}


def _scale(counts: list) -> int:
    """Full scale of a bar panel: the 95th percentile of each package's largest count (at least 1)."""
    if not counts:
        return 1
    return max(int(math.ceil(np.percentile([int(np.max(c)) for c in counts], 95))), 1)


class _Painter:
    """The figure and its artists, made once; ``show(k)`` updates them to video frame ``k``.

    What never changes (titles, axes, ticks, the polar grid, the legend) is drawn once into a
    background image of the whole figure and then hidden, so a frame draws only the images, the
    markers, the bars and the text line."""

    def __init__(self, loop, plan):
        from matplotlib.collections import PolyCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch, Polygon, Rectangle
        plt = pyplot()

        from pinball_model.builder import DIRECTIONS
        from sim.render import Renderer, View

        tr, sim = loop.trace, loop.sim
        self.tr, self.plan, self.loop = tr, plan, loop
        table = sim.table
        fx, fy, fs = table.fov
        self.fov = (fx, fy, fs)
        self.cam = Renderer(loop.view, table)  # what the camera sees: its 128 x 128 view
        self.whole = Renderer(View(0.0, 0.0, table.width, 128, height=table.height), table)
        self.fig = fig = plt.figure(figsize=(FIG_PX[0] / DPI, FIG_PX[1] / DPI), dpi=DPI, facecolor="white")
        live, static = [], []  # artists drawn every frame; artists drawn once into the background
        # the whole table
        ax_t = fig.add_axes((0.005, 0.1, 0.19, 0.76))
        self.im_t = ax_t.imshow(self.whole.render(tr.scenes[0].scene), cmap="gray", vmin=0, vmax=1,
                                extent=(0, table.width, table.height, 0), interpolation="nearest")
        live += [self.im_t, ax_t.add_patch(Rectangle((fx, fy), fs, fs, fill=False, ec="white", lw=1))]
        static.append(ax_t.set_title("table, camera's view", fontsize=7))
        # the camera's view
        ax_c = fig.add_axes((0.2, 0.1, 0.42, 0.76))
        self.im_c = ax_c.imshow(np.zeros(loop.view.shape + (3,)), extent=(fx, fx + fs, fy + fs, fy),
                                interpolation="nearest")
        live.append(self.im_c)
        for reg in loop.policy.regions:
            live.append(ax_c.add_patch(Polygon(region_outline(reg), closed=True, fill=False, ec=REGION, lw=1.2)))
        self.flips = [ax_c.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=HIGHLIGHT, ec=HIGHLIGHT, lw=3,
                                             visible=False)) for _ in range(2)]
        self.trail, = ax_c.plot([], [], ".", c=DECODED, ms=3, alpha=0.6)
        self.pred_line, = ax_c.plot([], [], "-", c=PREDICTED, lw=1)
        self.dec, = ax_c.plot([], [], "o", mfc="none", mec=DECODED, mew=2, ms=10)
        self.pred, = ax_c.plot([], [], "x", c=PREDICTED, mew=2, ms=8)
        self.hit_text = ax_c.text(fx + fs / 2, fy + 0.12 * fs, "HIT", color=HIGHLIGHT, fontsize=14,
                                  fontweight="bold", ha="center", va="center", visible=False)
        live += self.flips + [self.trail, self.pred_line, self.dec, self.pred, self.hit_text]
        ax_c.set_xlim(fx, fx + fs)
        ax_c.set_ylim(fy + fs, fy)
        for ax in (ax_t, ax_c):
            ax.set_xticks([])
            ax.set_yticks([])
        static.append(ax_c.set_title("camera 128x128: events, strike regions, decoded and predicted ball",
                                     fontsize=7))
        handles = [Patch(fc=ON_RGB, label="ON"), Patch(fc=OFF_RGB, label="OFF"),
                   Patch(fc="none", ec=REGION, label="strike region"),
                   Line2D([], [], marker="o", ls="", mfc="none", mec=DECODED, mew=2, label="decoded"),
                   Line2D([], [], marker="x", ls="", c=PREDICTED, mew=2, label="predicted"),
                   Patch(fc=HIGHLIGHT, label="command")]
        static.append(fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.2, 0.0), ncol=6,
                                 fontsize=6, frameon=False, handlelength=1.2, columnspacing=0.8))
        # the network's activity
        pk = tr.packages
        self.network = any(p.ds is not None for p in pk)
        # full scale: the 95th percentile of the packages' largest counts (a rare burst overflows a little)
        ds_max = _scale([p.ds for p in pk if p.ds is not None])
        ro_max = _scale([p.readout for p in pk if p.readout is not None])
        # DS populations: a wedge per population at its preferred direction (90 deg = up), radius = count
        ax_d = fig.add_axes((0.68, 0.47, 0.28, 0.36))
        self.theta = np.deg2rad(list(DIRECTIONS))
        self.ds_max, self.ro_max = ds_max, ro_max
        q = np.linspace(0, 2 * np.pi, 73)
        for r in (0.5, 1.0):
            static += ax_d.plot(r * np.cos(q), r * np.sin(q), c="0.8", lw=0.6)
        for a, t in zip(DIRECTIONS, self.theta):
            static += ax_d.plot([0, np.cos(t)], [0, np.sin(t)], c="0.85", lw=0.6)
            static.append(ax_d.text(1.22 * np.cos(t), 1.14 * np.sin(t), f"ds_{a}", fontsize=5,
                                    ha="center", va="center"))
        for r in (0.5, 1.0):
            static.append(ax_d.text(r * np.cos(np.pi / 8), r * np.sin(np.pi / 8), f"{r * ds_max:g}", fontsize=5,
                                    color="0.4", ha="left", va="bottom"))
        self.ds_bars = PolyCollection([np.zeros((2, 2))] * len(self.theta), fc="tab:green", ec="none", alpha=0.85)
        ax_d.add_collection(self.ds_bars)
        ax_d.set_xlim(-1.45, 1.45)
        ax_d.set_ylim(-1.2, 1.2)
        ax_d.set_aspect("equal")
        ax_d.set_axis_off()
        static.append(ax_d.set_title("DS populations (spikes / package)", fontsize=7, pad=2))
        # the angle readout: a bar per neuron (10 deg apart)
        ax_r = fig.add_axes((0.68, 0.12, 0.3, 0.24))
        self.ro_bars = PolyCollection([np.zeros((2, 2))] * 36, fc="tab:purple", ec="none")
        ax_r.add_collection(self.ro_bars)
        self.phi_line = ax_r.axvline(0.0, color=DECODED, lw=1.2, visible=False)
        live += [self.ds_bars, self.ro_bars, self.phi_line]
        ax_r.set_xlim(-5, 355)
        ax_r.set_ylim(0, 1.1 * ro_max)
        ax_r.set_xticks(range(0, 360, 90))
        ax_r.tick_params(labelsize=5, pad=1)
        ax_r.set_xlabel("angle readout neuron (deg): spikes / package", fontsize=6, labelpad=1)
        if not self.network:
            static.append(ax_r.text(175, ro_max / 2, "oracle decoder: no network", ha="center", va="center",
                                    fontsize=7))
        self.text = fig.text(0.005, 0.985, "", fontsize=7.5, family="monospace", va="top")
        live.append(self.text)
        # the background: everything but the live artists, drawn once; then only the live ones are drawn
        shown = {a: a.get_visible() for a in live}
        for a in live:
            a.set_visible(False)
        fig.canvas.draw()
        bg = np.asarray(fig.canvas.buffer_rgba()).copy()
        for a, v in shown.items():
            a.set_visible(v)
        for a in static:
            a.set_visible(False)
        for ax in (ax_t, ax_c, ax_d, ax_r):
            ax.set_axis_off()
            ax.patch.set_visible(False)
            ax.set_title("", y=1.0)  # a placed (empty) title: no title layout per frame
        fig.patch.set_visible(False)
        fig.figimage(bg, xo=0, yo=0, origin="upper", zorder=-10)
        # per video frame: the commands acting, the latest package, hits and commands so far
        sc = tr.scenes
        frame_of = np.array([s.frame for s in sc])
        cmd = {}
        for c in tr.commands:
            lr = cmd.setdefault(c[1], [False, False])
            lr[0] |= bool(c[3])
            lr[1] |= bool(c[4])
        self.commands, self.latest, self.hits, self.n_cmd, self.hit_now = [], [], [], [], []
        pk_frames = np.array([p.frame for p in pk], dtype=np.int64)
        hit_t = np.array([h[1] for h in tr.hits], dtype=np.float64)
        cmd_frames = sorted(cmd)
        cmd_count = np.cumsum([sum(cmd[f]) for f in cmd_frames], dtype=np.int64)
        for a, b in plan:
            lr = [False, False]
            for f in frame_of[a:b]:
                if f in cmd:
                    lr[0] |= cmd[f][0]
                    lr[1] |= cmd[f][1]
            self.commands.append(tuple(lr))
            last = sc[b - 1]
            self.latest.append(int(np.searchsorted(pk_frames, last.frame, side="right")) - 1)
            self.hits.append(int(np.searchsorted(hit_t, last.t_s + 1e-9, side="right")))
            self.hit_now.append(bool(np.any((hit_t > last.t_s - 0.25) & (hit_t <= last.t_s + 1e-9))))
            i = int(np.searchsorted(cmd_frames, last.frame, side="right"))
            self.n_cmd.append(int(cmd_count[i - 1]) if i else 0)
        # where the camera panel's image lies in a frame (rows down), for VideoInfo.to_px
        (x0, y0), (x1, y1) = ax_c.transData.transform([(fx, fy), (fx + fs, fy + fs)])
        self.camera_box = (float(x0), float(FIG_PX[1] - y0), float(x1), float(FIG_PX[1] - y1))

    def show(self, k: int) -> None:
        tr = self.tr
        a, b = self.plan[k]
        last = tr.scenes[b - 1]
        self.im_t.set_data(self.whole.render(last.scene))
        grey = self.cam.render(last.scene)
        rgb = np.repeat(grey[:, :, None], 3, axis=2)
        ev = np.concatenate([s.events for s in tr.scenes[a:b]]) if b > a else np.zeros((0, 3), np.uint16)
        if len(ev):
            on = ev[:, 2] > 0
            h, w = grey.shape
            x, y = ev[:, 0].astype(np.int64), ev[:, 1].astype(np.int64)
            ok = (x < w) & (y < h)
            rgb[y[ok & ~on], x[ok & ~on]] = OFF_RGB
            rgb[y[ok & on], x[ok & on]] = ON_RGB
        self.im_c.set_data(rgb)
        caps = last.scene.capsules
        for side, p in enumerate(self.flips):
            acts = self.commands[k][side] and side < len(caps)
            if acts:
                ax_, ay_, bx_, by_, r, _ = caps[side]
                p.set_xy(capsule_outline((ax_, ay_), (bx_, by_), r))
            p.set_visible(acts)
        self.hit_text.set_visible(self.hit_now[k])
        j = self.latest[k]
        pk = tr.packages[j] if j >= 0 else None
        if pk is not None and pk.episode == last.episode and pk.state is not None:
            x, y = pk.state[0], pk.state[1]
            self.dec.set_data([x], [y])
            if pk.prediction is not None:
                self.pred.set_data([pk.prediction[0]], [pk.prediction[1]])
                self.pred_line.set_data([x, pk.prediction[0]], [y, pk.prediction[1]])
            else:
                self.pred.set_data([], [])
                self.pred_line.set_data([], [])
        else:
            for art in (self.dec, self.pred, self.pred_line):
                art.set_data([], [])
        recent = [p for p in tr.packages[max(j - 12, 0):j + 1]
                  if j >= 0 and p.state is not None and p.episode == last.episode]
        self.trail.set_data([p.state[0] for p in recent], [p.state[1] for p in recent])
        ds = pk.ds if pk is not None and pk.ds is not None else None
        ds = pk.ds if pk is not None and pk.ds is not None else np.zeros(len(self.theta))
        half = np.pi / len(self.theta) * 0.8
        arc = np.linspace(-half, half, 7)
        wedges = []
        for t, n in zip(self.theta, ds):
            r = min(float(n) / self.ds_max, 1.1)
            wedges.append(np.r_[[(0.0, 0.0)], np.c_[r * np.cos(t + arc), r * np.sin(t + arc)]])
        self.ds_bars.set_verts(wedges)
        ro = pk.readout if pk is not None and pk.readout is not None else np.zeros(36)
        top = np.minimum(ro, 1.1 * self.ro_max)
        self.ro_bars.set_verts([[(10 * j - 4, 0), (10 * j - 4, n), (10 * j + 4, n), (10 * j + 4, 0)]
                                for j, n in enumerate(top)])
        phi = pk.state[3] if pk is not None and pk.state is not None and self.network else None
        if phi is not None:
            self.phi_line.set_xdata([phi, phi])
        self.phi_line.set_visible(phi is not None)
        n_ev = f"{pk.n_events:3d} ev / {1000 * (pk.t_end_s - pk.t_start_s):4.1f} ms" if pk is not None else ""
        cmd = "".join(s for s, on in zip(("L", "R"), self.commands[k]) if on) or "-"
        self.text.set_text(f"t {last.t_s:6.2f} s  ball {last.episode + 1}  hits {self.hits[k]}  "
                           f"commands {self.n_cmd[k]}  now {cmd:2s}  package {n_ev}   "
                           f"{self.loop.regime} s{self.loop.size} {self.loop.backend}")


def write_video(loop, path, fps: float = 30.0, progress: bool = False) -> VideoInfo:
    """Write the video of a finished ``loop.run()`` whose ``loop.trace`` kept a video part
    (``Trace(video_s=...)``) to ``path`` (``.gif`` or ``.mp4``). Returns what it wrote."""
    import matplotlib

    plt = pyplot()

    path = check_video_path(path)
    tr = loop.trace
    if tr is None or not tr.scenes:
        raise InputError("the game kept nothing for a video",
                         fix="set loop.trace = closed_loop.loop.Trace(video_s=SECONDS) before loop.run()")
    plan = frame_plan(len(tr.scenes), loop.fps, fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    painter = _Painter(loop, plan)
    writer, rc = _movie_writer(path, fps)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(plan), unit="frame", desc=f"video {path.name}")
    try:
        with atomic_path(path) as tmp, matplotlib.rc_context(rc):
            with writer.saving(painter.fig, str(tmp), DPI):
                for k in range(len(plan)):
                    painter.show(k)
                    writer.grab_frame()
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        plt.close(painter.fig)
    shown = [tr.scenes[b - 1].frame for _, b in plan]
    return VideoInfo(path, len(plan), float(fps), shown, list(painter.commands), painter.camera_box,
                     painter.fov)
