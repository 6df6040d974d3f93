"""Pseudo-frames of event packages and measures of how compact they are.

A pseudo-frame is the image of a package's events (a count per pixel). The
measures make the paper's CTI-vs-AECP figure checkable:

- ``display_clusters``: the number of bursts of events in a package. A 60 Hz
  display shows the ball in jumps, and each jump starts a burst of events at
  a new ball position, so a package spanning two refreshes holds two
  clusters; a continuous display gives one uninterrupted streak.
- ``extent_px``: the spread of the events along the direction of motion
  (5th to 95th percentile), i.e. the motion blur of a package.
"""

from __future__ import annotations

import math

import numpy as np


from .reporting import pyplot, save_figure


def pseudo_frame(events: np.ndarray, shape=(128, 128), n_show: int | None = None) -> np.ndarray:
    """Count image of ``events``; ``n_show`` keeps that many, evenly spread over the package."""
    if n_show is not None and len(events) > n_show:
        events = events[np.linspace(0, len(events) - 1, n_show).round().astype(np.int64)]
    img = np.zeros(shape, dtype=np.int32)
    np.add.at(img, (events["y"].astype(np.int64), events["x"].astype(np.int64)), 1)
    return img


def bursts(events: np.ndarray, bin_ms: float = 1.0, min_frac: float = 0.2, merge_ms: float = 3.0) -> list[np.ndarray]:
    """Split a package into bursts: runs of ``bin_ms`` bins holding at least
    ``min_frac`` of the busiest bin (so sparse noise between bursts does not
    join them); runs less than ``merge_ms`` apart are one burst (the pixels'
    refractory period spreads one refresh's events over a few ms)."""
    if len(events) == 0:
        return []
    t = events["t"].astype(np.float64) / 1000.0
    b = np.floor((t - t.min()) / bin_ms).astype(np.int64)
    counts = np.bincount(b)
    busy = np.flatnonzero(counts >= max(min_frac * counts.max(), 1))
    cuts = np.flatnonzero(np.diff(busy) * bin_ms > merge_ms)
    starts = np.r_[busy[0], busy[cuts + 1]]
    ends = np.r_[busy[cuts], busy[-1]]
    return [events[(b >= s) & (b <= e)] for s, e in zip(starts, ends)]


def display_clusters(events: np.ndarray, **kw) -> int:
    """Number of event bursts (ball positions shown by the display) in a package."""
    return len(bursts(events, **kw))


def extent_px(events: np.ndarray, direction_deg: float, min_count: int = 3) -> float:
    """Spread (5th-95th percentile, px) along ``direction_deg`` of the events on
    pixels that fired at least ``min_count`` times in the package (the ball's
    pixels fire several events per jump; leak and shot noise mostly one)."""
    if len(events) < 2:
        return 0.0
    key = events["y"].astype(np.int64) * 4096 + events["x"].astype(np.int64)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    ev = events[cnt[inv] >= min_count]
    if len(ev) < 2:
        return 0.0
    a = math.radians(direction_deg)
    s = ev["x"] * math.cos(a) - ev["y"] * math.sin(a)
    lo, hi = np.percentile(s, [5, 95])
    return float(hi - lo)


def connected_clusters(img: np.ndarray, min_size: int = 3) -> int:
    """Number of 8-connected groups of non-zero pixels with at least ``min_size`` pixels."""
    mask = img > 0
    h, w = mask.shape
    lab = np.where(mask, np.arange(h * w).reshape(h, w) + 1, 0)
    big = h * w + 1
    while True:  # propagate the smallest label through each group
        padded = np.pad(np.where(mask, lab, big), 1, constant_values=big)
        nb = np.min([padded[1 + dy:h + 1 + dy, 1 + dx:w + 1 + dx]
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
        new = np.where(mask, np.minimum(lab, nb), 0)
        if np.array_equal(new, lab):
            break
        lab = new
    _, sizes = np.unique(lab[mask], return_counts=True)
    return int((sizes >= min_size).sum())


def _ball_packages(events, packer, t_mid_us):
    """The package of ``events`` (positive-only as ``packer`` says) covering ``t_mid_us``."""
    from events.packaging import package

    for pk in package(events, packer):
        if pk.t_start_us <= t_mid_us < pk.t_end_us:
            return pk
    return None


def cti_vs_aecp_figure(path, speeds=(100.0, 200.0, 400.0, 1000.0), dt_ms: float = 20.0, n_evt: int = 500,
                       dt_max_ms: float = 16.7, n_show: int = 200, refresh_hz: float | None = 60.0,
                       camera: str = "evk4", seed: int = 0, crop: int = 48, frames_dir=None) -> dict:
    """The paper's CTI-vs-AECP figure: one column per ball speed, CTI (top) and
    AECP (bottom) pseudo-frames of ``n_show`` positive events around the ball
    as it crosses the centre. Returns the measures of each panel."""
    plt = pyplot()

    from sim.camera import EventCamera
    from sim.display import Display
    from sim.minimal import MinimalSim
    from events.packaging import AECP, CTI
    from sim.pipeline import record

    fig, axes = plt.subplots(2, len(speeds), figsize=(2.3 * len(speeds), 4.9), squeeze=False)
    measures = {}
    for j, v in enumerate(speeds):
        sim = MinimalSim("line", 0.0, speed=v, duration_s=10.0)
        t_mid_s = -sim.start / v  # the ball's centre crosses the field's centre
        ev, gt = record(sim, t_mid_s + 0.05, Display(refresh_hz), EventCamera(camera, seed=seed))
        t_mid = int(t_mid_s * 1e6)
        for i, (name, packer) in enumerate((("CTI", CTI(dt_ms, True)), ("AECP", AECP(n_evt, dt_max_ms, True)))):
            pk = _ball_packages(ev, packer, t_mid)
            img = pseudo_frame(pk.events, n_show=n_show)
            c = 64
            sub = img[c - crop // 2:c + crop // 2, c - crop // 2:c + crop // 2]
            ax = axes[i, j]
            ys, xs = np.nonzero(sub)
            ax.set_facecolor("black")
            ax.scatter(xs, ys, s=4, c="limegreen", marker="s", linewidths=0)
            ax.set_xlim(-0.5, crop - 0.5)
            ax.set_ylim(crop - 0.5, -0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            m = dict(duration_ms=pk.duration_ms, events=len(pk), clusters=display_clusters(pk.events),
                     extent_px=extent_px(pk.events, 0.0))
            measures[(name, v)] = m
            ax.set_title(f"{name} {v:g} px/s\ndT={m['duration_ms']:.1f} ms, {m['clusters']} cl.", fontsize=8)
            if frames_dir is not None:
                import os

                os.makedirs(frames_dir, exist_ok=True)
                plt.imsave(os.path.join(frames_dir, f"{name.lower()}_{int(v)}.png"), img > 0, cmap="Greens_r")
    fig.suptitle(f"{n_show} positive events per pseudo-frame, {Display(refresh_hz).label} display: "
                 f"CTI dT={dt_ms:g} ms (top) vs AECP N={n_evt}, dTmax={dt_max_ms:g} ms (bottom)", fontsize=8)
    save_figure(fig, path, 80)
    return measures


def playfield_figure(path, regime: str = "solid", seed: int = 3, frames: int = 150) -> None:
    """Snapshot: the whole table with the camera's field of view, the 128 x 128
    image the camera sees, and the positive/negative events of the last 20 ms."""
    plt = pyplot()

    from sim.pinball import PinballSim
    from sim.pipeline import EventPipeline
    from sim.render import View

    sim = PinballSim(regime, seed=seed)
    pipe = EventPipeline(sim, seed=seed)
    evs = []
    for k in range(frames):
        _, ev = pipe.step(k % 40 == 30, k % 40 == 34)
        evs.append(ev)
    ev = np.concatenate(evs)
    ev = ev[ev["t"] >= ev["t"].max() - 20000]
    table = sim.render(View(0, 0, sim.table.width, 256, height=sim.table.height))
    fig, axes = plt.subplots(1, 3, figsize=(9.6, 4.4), gridspec_kw=dict(width_ratios=[1, 2, 2]))
    axes[0].imshow(table, cmap="gray", vmin=0, vmax=1)
    x0, y0, s = sim.table.fov
    axes[0].add_patch(plt.Rectangle((x0, y0), s - 1, s - 1, fill=False, ec="w", lw=1))
    axes[0].set_title("playfield + camera FOV", fontsize=8)
    axes[1].imshow(sim.render(), cmap="gray", vmin=0, vmax=1)
    axes[1].set_title("display seen by the camera (128x128 ROI)", fontsize=8)
    rgb = np.zeros((128, 128, 3))
    on, off = ev[ev["p"] == 1], ev[ev["p"] == 0]
    rgb[on["y"], on["x"], 1] = 1.0
    rgb[off["y"], off["x"], 0] = 1.0
    axes[2].imshow(rgb)
    axes[2].set_title(f"events, last 20 ms (green ON {len(on)}, red OFF {len(off)})", fontsize=8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    save_figure(fig, path, 80)


def draw_table_check(table, events: np.ndarray, path, window_ms: float = 50.0, at_ms: float | None = None):
    """``snn-pinball calibrate``: a pseudo-frame of ``window_ms`` of a recording of the physical table,
    on the sensor with the table's ROI (left) and on the network's input with both flippers (lowered
    and raised) and their strike regions (right), so a user checks a ``TABLE.yaml`` by eye.
    ``at_ms``: where the window starts (default: the window with the most events). Returns ``path``."""
    plt = pyplot()

    from closed_loop.policy import Capsule, strike_region

    if not len(events):
        from snn_graph.errors import InputError

        raise InputError("the recording holds no events", fix="record the table while something moves")
    t = events["t"].astype(np.int64)
    w_us = int(window_ms * 1000)
    if at_ms is None:  # the busiest window: most events in [t, t + w)
        ends = np.searchsorted(t, t + w_us)
        start = int(t[int(np.argmax(ends - np.arange(len(t))))])
    else:
        start = int(t[0] + at_ms * 1000)
    ev = events[(t >= start) & (t < start + w_us)]
    sw, sh = table.sensor
    on_sensor = ev[(ev["x"] < sw) & (ev["y"] < sh)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.8))
    axes[0].imshow(np.log1p(pseudo_frame(on_sensor, (sh, sw))), cmap="gray")
    x0, y0, w, h = table.roi
    axes[0].add_patch(plt.Rectangle((x0 - 0.5, y0 - 0.5), w, h, fill=False, ec="tab:orange", lw=1.5))
    axes[0].set_title(f"sensor {sw}x{sh}, {window_ms:g} ms from {start / 1000:.1f} ms; ROI {list(table.roi)}",
                      fontsize=8)
    n = table.input_size
    axes[1].imshow(np.log1p(pseudo_frame(table.to_input(ev), (n, n))), cmap="gray")
    pt = table.policy_table()
    for geom, colour in ((pt.left, "tab:blue"), (pt.right, "tab:red")):
        for deg, style in ((geom.idle_deg, ":"), (geom.active_deg, "-")):
            c = geom.capsule(deg)
            axes[1].plot([c.ax, c.bx], [c.ay, c.by], style, color=colour, lw=2)
        region = strike_region(geom, table.regime, pt.ball_radius, table.size)
        if isinstance(region, Capsule):
            (ax_, ay_), (bx_, by_) = region.a, region.b
            a = np.linspace(0, 2 * np.pi, 73)
            d = np.hypot(bx_ - ax_, by_ - ay_) or 1.0
            ux, uy = (bx_ - ax_) / d, (by_ - ay_) / d
            # the capsule's outline: two half circles joined by straight sides
            half1 = [(ax_ + region.r * np.cos(q), ay_ + region.r * np.sin(q)) for q in a
                     if (np.cos(q) * ux + np.sin(q) * uy) <= 0]
            half2 = [(bx_ + region.r * np.cos(q), by_ + region.r * np.sin(q)) for q in a
                     if (np.cos(q) * ux + np.sin(q) * uy) >= 0]
            pts = np.array(half1 + half2)
            ang = np.arctan2(pts[:, 1] - (ay_ + by_) / 2, pts[:, 0] - (ax_ + bx_) / 2)
            pts = pts[np.argsort(ang)]
            axes[1].fill(pts[:, 0], pts[:, 1], color=colour, alpha=0.25)
        else:
            v = np.array(region.vertices)
            axes[1].fill(v[:, 0], v[:, 1], color=colour, alpha=0.25)
    axes[1].set_xlim(-0.5, n - 0.5)
    axes[1].set_ylim(n - 0.5, -0.5)
    axes[1].set_title(f"input {n}x{n}: flippers lowered (dotted) and raised, {table.regime} strike regions "
                      f"s{table.size}", fontsize=8)
    fig.suptitle(f"table check: {table.name}", fontsize=9)
    save_figure(fig, path, 90)
    return path
