"""What one closed-loop game leaves behind (``snn-pinball loop --out DIR``).

``write_game(loop, metrics, out)`` writes ``loop_metrics.{csv,md,json}`` (one
row of totals), ``loop_episodes.csv`` (one row per episode), ``loop_game.png``
(the camera's view at a strike with both strike regions, the ball's true
path, the decoded positions and the predictions) and ``report.md`` (the
picture and the hit rate beside the paper's; with ``video=``, the game's clip
from ``experiments.video`` when it exists: a GIF shown, an MP4 linked).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

from closed_loop.loop import ClosedLoop
from closed_loop.policy import Capsule, Triangle
from sim.render import FLIPPER, Renderer, Scene, View
from snn_graph.atomic import atomic_open, write_text
from snn_graph.cache import provenance

from .base import write_table
from .reporting import pyplot, save_figure

ROW = ["backend", "regime", "size", "episodes", "hits", "misses", "actions", "bounces", "hit_rate", "miss_rate",
       "hits_per_episode", "actions_per_episode", "conversion_rate", "sim_s", "wall_s", "packages",
       "step_ms_mean", "step_ms_p95", "loop_ms_per_package", "reaction_ms_mean", "seen_fraction"]


def game_picture(loop: ClosedLoop, path, window_s: float = 0.5) -> None:
    """The camera's field of view at the first strike (else the first command,
    else the end) with strike regions, true path, decoded and predicted positions."""
    from matplotlib.patches import Polygon
    plt = pyplot()

    tr, sim = loop.trace, loop.sim
    x0, y0, size = sim.table.fov
    if tr.hits:
        ep, t0 = tr.hits[0][0], tr.hits[0][1]
    elif tr.commands:
        ep, t0 = tr.commands[0][0], tr.commands[0][2]
    else:
        ep, t0 = (tr.frames[-1][0], tr.frames[-1][1]) if tr.frames else (0, sim.t)
    fig, ax = plt.subplots(figsize=(6, 6))
    # draw the table with resting flippers (the sim's scene history is short)
    r = Renderer(View(x0, y0, size, int(size)), sim.table)
    caps = []
    for g in (sim.table.left, sim.table.right):
        c = g.capsule(g.idle_deg)
        caps.append((c.ax, c.ay, c.bx, c.by, c.radius, FLIPPER))
    img = r.render(Scene(None, tuple(caps)))
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, extent=(x0, x0 + size, y0 + size, y0))
    for k, reg in enumerate(loop.policy.regions):
        label = "strike region" if k == 0 else None
        if isinstance(reg, Triangle):
            ax.add_patch(Polygon(reg.vertices, closed=True, fc="tab:orange", alpha=0.35, ec="tab:orange",
                                 label=label))
        elif isinstance(reg, Capsule):
            import numpy as np

            (ax_, ay_), (bx_, by_) = reg.a, reg.b
            # the capsule's outline: the half circle around b facing away from a, then the one around a
            phi = np.arctan2(by_ - ay_, bx_ - ax_)
            th = np.linspace(-np.pi / 2, np.pi / 2, 33)
            pts = [(bx_ + reg.r * np.cos(phi + t), by_ + reg.r * np.sin(phi + t)) for t in th] + \
                  [(ax_ + reg.r * np.cos(phi + np.pi + t), ay_ + reg.r * np.sin(phi + np.pi + t)) for t in th]
            ax.add_patch(Polygon(pts, closed=True, fc="tab:orange", alpha=0.35, ec="tab:orange", label=label))
    sel = [(t, x, y) for e, t, x, y in tr.frames if e == ep and t0 - window_s <= t <= t0 + window_s]
    if sel:
        ax.plot([s[1] for s in sel], [s[2] for s in sel], "-", c="tab:cyan", lw=1.5, label="true ball path")
    dec = [d for d in tr.decisions if d[0] == ep and t0 - window_s <= d[1] <= t0 + window_s]
    if dec:
        ax.plot([d[2] for d in dec], [d[3] for d in dec], ".", c="tab:blue", ms=5, label="decoded (x, y)")
        ax.plot([d[4] for d in dec], [d[5] for d in dec], "x", c="tab:red", ms=4, label="predicted (x', y')")
    cmd = [c for c in tr.commands if c[0] == ep and t0 - window_s <= c[2] <= t0 + window_s]
    if cmd:
        ax.plot([c[5] for c in cmd], [c[6] for c in cmd], "o", mfc="none", mec="yellow", ms=12,
                label="ball when a flipper fired")
    ax.set_xlim(x0, x0 + size)
    ax.set_ylim(y0 + size, y0)
    ax.set_title(f"{loop.regime} s{loop.size}, episode {ep}, t = {t0:.2f} s")
    ax.legend(fontsize=7, loc="upper right")
    save_figure(fig, path, 110)


def write_game(loop: ClosedLoop, m: dict, out, video=None) -> None:
    """Write the tables, the picture and the one-page report of a finished ``loop.run()`` (``m``);
    ``video``: the game's clip (``experiments.video.write_video``), embedded in report.md if it exists."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = dict(m)
    episodes = m.pop("episode_table", [])
    table = write_table([m], out / "loop_metrics", ROW)
    write_text(out / "loop_metrics.json", json.dumps({**m, "written_by": provenance()}, indent=1))
    if episodes:
        with atomic_open(out / "loop_episodes.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(episodes[0]))
            w.writeheader()
            w.writerows(episodes)
    game_picture(loop, out / "loop_game.png")
    _small_report(out, m, loop, table, video)


def _video_lines(out: Path, video) -> list[str]:
    if video is None or not Path(video).is_file():
        return []
    rel = Path(os.path.relpath(Path(video).resolve(), out.resolve())).as_posix()
    if rel.lower().endswith(".gif"):
        return [f"![the game]({rel})", ""]
    return [f"[the game as a video]({rel})", ""]


def _small_report(out: Path, m: dict, loop: ClosedLoop, table: str, video=None) -> None:
    """A one-page look at the game: the picture (and the clip), the hit rate, the paper's figures beside ours."""
    lines = [f"# sP network playing pinball: {loop.regime} flippers, {m['episodes']} balls on `{m['backend']}`", "",
             "![the game](loop_game.png)", "", *_video_lines(out, video),
             f"Hit rate **{100 * m['hit_rate']:.1f} %** ({m['hits']} hits of {m['actions']} flipper actions); "
             f"{m['hits_per_episode']:.2f} hits and {m['actions_per_episode']:.2f} actions per ball.",
             ""]
    if loop.regime == "binary":
        lines += ["The paper's closed loop on SpiNNaker (Table tab:human_test, 10 runs x 100 balls): hit rate "
                  "56.1 %, 0.64 hits and 1.14 actions per ball.", ""]
    lines += [f"Reaction (package + network delays, simulated): {m['reaction_ms_mean']:.1f} ms on average "
              "(paper: 21.7 ms); wall time per package: "
              f"{m['loop_ms_per_package']:.1f} ms for the whole loop.", "", table, "", f"Written by {provenance()}.", ""]
    write_text(out / "report.md", "\n".join(lines))
