"""Ball physics of PinballSim: a disc against capsules (segments with a radius).

Units: px, s, px/s. Image coordinates: x right, y down, so gravity is +y.

Static colliders (walls, bumpers, a flipper at rest) are met by an exact
swept-circle test: the ball centre moves on a straight line within a
sub-step and the first time of impact (TOI) with the collider grown by the
ball radius is solved in closed form, so no speed can tunnel through them.
A rotating flipper is not a straight-line problem; it is handled by overlap
resolution on sub-steps so short that the relative displacement of ball and
flipper surface is at most ``max_step_px`` (see ``PinballSim``).

Contact response, normal ``n`` pointing from the collider to the ball,
surface velocity ``u`` (zero for static colliders)::

    v_rel = v - u;  if v_rel . n < 0:  v <- v - (1 + e) (v_rel . n) n

with restitution ``e`` <= 1, so a static contact adds no kinetic energy unless its
``gain`` > 1 (the upstream game's bumpers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: contact codes of the ground truth (bit mask, several may occur in one step)
CONTACT_WALL, CONTACT_BUMPER, CONTACT_LEFT, CONTACT_RIGHT = 1, 2, 4, 8


@dataclass(frozen=True)
class Capsule:
    """Segment ``(ax, ay)``-``(bx, by)`` thickened by ``radius`` (px).

    A wall is a capsule of radius 0 (its end points still round the corners),
    a bumper one of length 0. ``restitution`` is the normal restitution ``e``
    of a contact, ``kind`` the ground-truth contact code, ``gain`` a factor
    on the whole velocity after a contact (1: none; the upstream game's
    bumpers return 1.2x, the one place a static contact adds energy).
    """

    ax: float
    ay: float
    bx: float
    by: float
    radius: float = 0.0
    restitution: float = 0.98
    kind: int = CONTACT_WALL
    gain: float = 1.0

    def __post_init__(self):
        if self.radius < 0:
            raise ValueError(f"capsule radius must be >= 0, got {self.radius}")
        if not 0.0 <= self.restitution <= 1.0:
            raise ValueError(f"restitution must be in [0, 1], got {self.restitution}")
        if not self.gain > 0.0:
            raise ValueError(f"a contact's velocity gain must be > 0, got {self.gain}")


def closest_point(px: float, py: float, c: Capsule) -> tuple[float, float]:
    """Point of the capsule's segment closest to ``(px, py)``."""
    dx, dy = c.bx - c.ax, c.by - c.ay
    ll = dx * dx + dy * dy
    if ll == 0.0:
        return c.ax, c.ay
    s = ((px - c.ax) * dx + (py - c.ay) * dy) / ll
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    return c.ax + s * dx, c.ay + s * dy


def _toi_point(px, py, dx, dy, ex, ey, rad):
    """First t in [0, 1] with |p + t d - e| = rad, entering from outside; None if none."""
    fx, fy = px - ex, py - ey
    a = dx * dx + dy * dy
    b = 2.0 * (fx * dx + fy * dy)
    c = fx * fx + fy * fy - rad * rad
    if c < 0.0 or b >= 0.0 or a == 0.0:
        return None
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return None
    t = (-b - math.sqrt(disc)) / (2.0 * a)
    return t if 0.0 <= t <= 1.0 else None


def time_of_impact(px: float, py: float, dx: float, dy: float, c: Capsule, ball_r: float):
    """Swept test of a ball centre moving from ``p`` to ``p + d`` against capsule ``c``.

    Returns ``(t, nx, ny)``: first contact at fraction ``t`` of the move with
    unit normal ``n`` (collider -> ball), ``t = 0`` when the ball already
    touches it and moves inwards, or None.
    """
    rad = ball_r + c.radius
    qx, qy = closest_point(px, py, c)
    ox, oy = px - qx, py - qy
    dist2 = ox * ox + oy * oy
    if dist2 <= rad * rad * (1.0 + 1e-9):
        dist = math.sqrt(dist2)
        if dist == 0.0:
            return None
        nx, ny = ox / dist, oy / dist
        return (0.0, nx, ny) if dx * nx + dy * ny < 0.0 else None
    best = None
    sx, sy = c.bx - c.ax, c.by - c.ay
    sl = math.hypot(sx, sy)
    if sl > 0.0:
        ux, uy = sx / sl, sy / sl
        nx, ny = -uy, ux
        h0 = (px - c.ax) * nx + (py - c.ay) * ny
        hd = dx * nx + dy * ny
        if h0 < 0.0:
            nx, ny, h0, hd = -nx, -ny, -h0, -hd
        if hd < 0.0 and h0 >= rad:
            t = (h0 - rad) / -hd
            if t <= 1.0:
                along = (px + t * dx - c.ax) * ux + (py + t * dy - c.ay) * uy
                if 0.0 <= along <= sl:
                    best = (t, nx, ny)
    if best is None:  # the flat side was not met: the round ends may be
        for ex, ey in ((c.ax, c.ay), (c.bx, c.by)) if sl > 0.0 else ((c.ax, c.ay),):
            t = _toi_point(px, py, dx, dy, ex, ey, rad)
            if t is not None and (best is None or t < best[0]):
                hx, hy = px + t * dx - ex, py + t * dy - ey
                h = math.hypot(hx, hy)
                best = (t, hx / h, hy / h)
    return best


def reflect(vx: float, vy: float, nx: float, ny: float, e: float, ux: float = 0.0, uy: float = 0.0):
    """Velocity after a contact of normal ``n`` with a surface moving at ``u``;
    unchanged when the ball already separates."""
    vn = (vx - ux) * nx + (vy - uy) * ny
    if vn >= 0.0:
        return vx, vy, False
    k = (1.0 + e) * vn
    return vx - k * nx, vy - k * ny, True


def sweep(px: float, py: float, vx: float, vy: float, dt: float, colliders, ball_r: float, max_hits: int = 8):
    """Move the ball for ``dt`` against static colliders with exact TOI.

    Returns ``(x, y, vx, vy, contact_mask)``. Each contact consumes its share
    of the step; at most ``max_hits`` contacts are resolved (a ball wedged in a
    corner then stops for the rest of the step, which only loses energy).
    """
    mask = 0
    remaining = dt
    for _ in range(max_hits):
        dx, dy = vx * remaining, vy * remaining
        first, hit = 1.0, None
        # broad phase: the swept ball's box against each capsule's box
        x0, x1 = (px, px + dx) if dx >= 0 else (px + dx, px)
        y0, y1 = (py, py + dy) if dy >= 0 else (py + dy, py)
        x0, x1, y0, y1 = x0 - ball_r, x1 + ball_r, y0 - ball_r, y1 + ball_r
        for c in colliders:
            r = c.radius
            if ((c.ax if c.ax > c.bx else c.bx) + r < x0 or (c.ax if c.ax < c.bx else c.bx) - r > x1
                    or (c.ay if c.ay > c.by else c.by) + r < y0 or (c.ay if c.ay < c.by else c.by) - r > y1):
                continue
            r = time_of_impact(px, py, dx, dy, c, ball_r)
            if r is not None and r[0] < first:
                first, hit = r[0], (r[1], r[2], c)
        if hit is None:
            return px + dx, py + dy, vx, vy, mask
        px, py = px + first * dx, py + first * dy
        nx, ny, c = hit
        vx, vy, _ = reflect(vx, vy, nx, ny, c.restitution)
        if c.gain != 1.0:
            vx, vy = vx * c.gain, vy * c.gain
        mask |= c.kind
        remaining *= 1.0 - first
        if remaining <= 0.0:
            break
    return px, py, vx, vy, mask


def push_out(px: float, py: float, vx: float, vy: float, c: Capsule, ball_r: float, ux_fn=None):
    """Resolve an overlap of the ball with a (moving) capsule.

    ``ux_fn(qx, qy) -> (ux, uy)`` gives the surface velocity at the contact
    point. Returns ``(x, y, vx, vy, touched, impulse, ny)``: ``touched`` when
    they overlap, ``impulse`` when the response changed the velocity, ``ny``
    the normal's y (negative: the ball is on the upper side).
    """
    rad = ball_r + c.radius
    qx, qy = closest_point(px, py, c)
    ox, oy = px - qx, py - qy
    d = math.hypot(ox, oy)
    if d >= rad:
        return px, py, vx, vy, False, False, 0.0
    if d == 0.0:  # centre on the segment: leave along the segment's upper normal
        sx, sy = c.bx - c.ax, c.by - c.ay
        sl = math.hypot(sx, sy) or 1.0
        nx, ny = (sy / sl, -sx / sl) if sx >= 0 else (-sy / sl, sx / sl)
    else:
        nx, ny = ox / d, oy / d
    px, py = qx + nx * rad, qy + ny * rad
    ux, uy = ux_fn(qx, qy) if ux_fn is not None else (0.0, 0.0)
    vx, vy, imp = reflect(vx, vy, nx, ny, c.restitution, ux, uy)
    return px, py, vx, vy, True, imp, ny
