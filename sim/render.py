"""Headless numpy renderer: a scene to a grey-level float image in [0, 1].

Shapes are drawn with anti-aliased coverage from the distance of each pixel
centre to the shape, ``coverage = clip(r + 1/2 - d, 0, 1)`` (in output px),
only on the shape's bounding box (compiled by numba when it is installed), so a
frame costs a few microseconds. The image is what the monitor shows; its value
is relative luminance (1 = white).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

try:
    from numba import njit
except ImportError:  # then the drawing loops run as plain Python (slow, same arithmetic)
    njit = None

#: grey levels of the playfield (relative luminance)
BACKGROUND, WALL, BUMPER, FLIPPER, BALL, LED_OFF, LED_ON = 0.1, 0.45, 0.55, 0.75, 1.0, 0.14, 0.9


@dataclass(frozen=True)
class Scene:
    """What is on the playfield at one instant (playfield px).

    ``ball``: (x, y, r) or None; ``capsules``: moving segments
    (ax, ay, bx, by, r, level), i.e. flippers; ``discs``: (x, y, r, level),
    i.e. LEDs that are on.
    """

    ball: tuple[float, float, float] | None
    capsules: tuple = ()
    discs: tuple = ()


@dataclass(frozen=True)
class View:
    """The window ``(x0, y0)``..``(x0 + size, y0 + size)`` of the playfield, drawn on
    ``out`` x ``out`` pixels (scale ``out / size``; 256 px -> 128 px is the 2x
    downsampling of the camera ROI)."""

    x0: float
    y0: float
    size: float
    out: int
    height: float | None = None  # non-square views (whole table): playfield height

    def __post_init__(self):
        if self.size <= 0 or self.out <= 0:
            raise ValueError(f"view size and output size must be > 0, got {self.size}, {self.out}")

    @property
    def scale(self) -> float:
        return self.out / self.size

    @property
    def shape(self) -> tuple[int, int]:
        rows = self.out if self.height is None else int(round(self.height * self.scale))
        return rows, self.out


def _bounds(h, w, x0, y0, x1, y1):
    """The pixel rows ``i0..i1`` and columns ``j0..j1`` of an ``h`` x ``w`` image that the box may cover."""
    j0, j1 = max(int(np.floor(x0)), 0), min(int(np.ceil(x1)) + 1, w)
    i0, i1 = max(int(np.floor(y0)), 0), min(int(np.ceil(y1)) + 1, h)
    return i0, i1, j0, j1


def _draw_disc(img, cx, cy, r, level):
    h, w = img.shape
    i0, i1, j0, j1 = _bounds(h, w, cx - r - 1, cy - r - 1, cx + r + 1, cy + r + 1)
    for i in range(i0, i1):
        dy = i + 0.5 - cy
        for j in range(j0, j1):
            dx = j + 0.5 - cx
            cov = min(max(r + 0.5 - np.sqrt(dx * dx + dy * dy), 0.0), 1.0)
            img[i, j] += cov * (level - img[i, j])


def _draw_capsule(img, ax, ay, bx, by, r, level):
    h, w = img.shape
    i0, i1, j0, j1 = _bounds(h, w, min(ax, bx) - r - 1, min(ay, by) - r - 1, max(ax, bx) + r + 1,
                             max(ay, by) + r + 1)
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    for i in range(i0, i1):
        py = i + 0.5 - ay
        for j in range(j0, j1):
            px = j + 0.5 - ax
            s = min(max((px * dx + py * dy) / ll, 0.0), 1.0) if ll > 0 else 0.0
            ex, ey = px - s * dx, py - s * dy
            cov = min(max(r + 0.5 - np.sqrt(ex * ex + ey * ey), 0.0), 1.0)
            img[i, j] += cov * (level - img[i, j])


if njit is not None:
    _bounds = njit(cache=True, nogil=True, inline="always")(_bounds)
    _draw_disc = njit(cache=True, nogil=True)(_draw_disc)
    _draw_capsule = njit(cache=True, nogil=True)(_draw_capsule)


def draw_disc(img: np.ndarray, cx: float, cy: float, r: float, level: float) -> None:
    """Composite an anti-aliased disc (centre and radius in output px) onto ``img``, in place."""
    _draw_disc(img, float(cx), float(cy), float(r), float(level))


def draw_capsule(img: np.ndarray, ax, ay, bx, by, r, level) -> None:
    """Composite an anti-aliased capsule (output px) onto ``img``, in place."""
    _draw_capsule(img, float(ax), float(ay), float(bx), float(by), float(r), float(level))


class Renderer:
    """Draws scenes of one table through one view. The static layer (walls,
    bumpers, LEDs when off) is drawn once and copied for every frame."""

    def __init__(self, view: View, table=None, background: float = BACKGROUND):
        self.view = view
        self.static = np.full(view.shape, background, dtype=np.float32)
        if table is not None:
            k = view.scale
            for (ax, ay, bx, by) in table.walls:
                draw_capsule(self.static, *self._xy(ax, ay), *self._xy(bx, by), 2.0 * k, WALL)
            for b in table.bumpers:
                draw_disc(self.static, *self._xy(b.x, b.y), b.radius * k, BUMPER)
            for led in table.leds:
                draw_disc(self.static, *self._xy(led.x, led.y), led.radius * k, LED_OFF)

    def _xy(self, x, y):
        k = self.view.scale
        return (x - self.view.x0) * k, (y - self.view.y0) * k

    def render(self, scene: Scene) -> np.ndarray:
        img = self.static.copy()
        k = self.view.scale
        for (x, y, r, level) in scene.discs:
            draw_disc(img, *self._xy(x, y), r * k, level)
        for (ax, ay, bx, by, r, level) in scene.capsules:
            draw_capsule(img, *self._xy(ax, ay), *self._xy(bx, by), r * k, level)
        if scene.ball is not None:
            x, y, r = scene.ball
            draw_disc(img, *self._xy(x, y), r * k, BALL)
        return img
