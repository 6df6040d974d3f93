"""The interactive PinballSim: a playable table with two flipper regimes.

Per frame (``fps``, 60 by default) the game takes one action, a trigger
request for each flipper, and advances the ball by ``n`` physics sub-steps:

    v <- f^(dt * fps) (v + g dt)        gravity g = 0.1 px/frame^2, friction f = 0.995/frame
    |v| <= v_max = 1000 px/s            the paper's ball-speed limit
    x <- x + v dt                       swept exactly against walls, bumpers, resting flippers

Regimes (the paper's words):

- ``binary`` (binary gate): a flipper is a collider only during the frame in
  which it is triggered, sweeping from idle to active within that frame; a
  mistimed trigger leaves no collider and the ball passes through.
- ``solid``: flippers are persistent colliders; a trigger swings a flipper up
  (``swing_frames``), holds it (``hold_frames``) and lets it fall back; each
  flipper accepts at most one trigger per ``cooldown_frames`` (10).

Counts per episode (one ball): ``actions`` (accepted triggers), ``hits``
(activations whose flipper struck the ball from below), ``misses``
(activations that did not), ``bounces`` (passive flipper contacts, solid
regime), ``wall_contacts``; the episode ends when the ball drains.
"""

from __future__ import annotations

import bisect
import collections
import math
from dataclasses import asdict, dataclass

import numpy as np

from .physics import CONTACT_LEFT, CONTACT_RIGHT, closest_point, push_out, reflect, sweep
from .render import FLIPPER, LED_ON, Renderer, Scene, View
from .table import Table, make_table, pinballsim_table

#: ground truth, one row per physics sub-step
GROUND_TRUTH_DTYPE = np.dtype([
    ("t_ms", "<f8"), ("x", "<f8"), ("y", "<f8"), ("vx", "<f8"), ("vy", "<f8"), ("speed", "<f8"),
    ("left_angle", "<f4"), ("right_angle", "<f4"), ("left_active", "?"), ("right_active", "?"),
    ("contact", "u1"), ("episode", "<i4"),
])
CONTACT_HIT = 16  # a flipper struck the ball during an activation
#: physics sub-steps of the past kept for ``scene(t_s)`` when the ground truth is not logged
GT_KEPT = 65
REGIMES = ("binary", "solid")


@dataclass(frozen=True)
class PhysicsParams:
    """Per-frame constants of the upstream game, converted at ``fps``.

    ``gravity`` px/frame^2, ``friction`` velocity factor per frame,
    ``max_speed`` px/s; ``substeps`` physics steps per frame when no flipper
    moves; ``max_step_px`` the largest relative ball-flipper displacement in
    one step while a flipper rotates (it sets the sub-steps of those frames).
    """

    gravity: float = 0.1
    friction: float = 0.995
    max_speed: float = 1000.0
    substeps: int = 8
    max_step_px: float = 2.0

    def __post_init__(self):
        if not 0.0 < self.friction <= 1.0:
            raise ValueError(f"friction must be in (0, 1], got {self.friction}")
        if self.substeps < 1 or self.max_step_px <= 0 or self.max_speed <= 0:
            raise ValueError("substeps >= 1, max_step_px > 0 and max_speed > 0 are required")


@dataclass
class EpisodeStats:
    """Counts of one ball (episode)."""

    episode: int
    frames: int = 0
    actions: int = 0
    hits: int = 0
    misses: int = 0
    bounces: int = 0
    wall_contacts: int = 0
    rejected: int = 0  # trigger requests refused by the cooldown
    relaunches: int = 0  # balls come to rest on the floor and launched again (upstream table)
    end: str = ""  # "drain" or "timeout"

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class FrameInfo:
    """What one ``step`` returns: the ball's state at the end of the frame."""

    frame: int
    t_s: float
    x: float
    y: float
    vx: float
    vy: float
    left_angle: float
    right_angle: float
    hit_left: bool
    hit_right: bool
    drained: bool
    episode: int


class _Flipper:
    """Kinematic state of one flipper."""

    def __init__(self, geom, regime, fps, swing_frames, hold_frames):
        self.g, self.regime, self.fps = geom, regime, fps
        span = geom.active_deg - geom.idle_deg
        frames = 1 if regime == "binary" else swing_frames
        self.rate = span * fps / frames  # deg/s, signed
        self.hold_frames = hold_frames
        self.angle, self.phase, self.left_in_phase = geom.idle_deg, "idle", 0
        self.window, self.struck, self.last_accept = 0, False, -10**9

    @property
    def collider(self) -> bool:
        """Whether the flipper can touch the ball now."""
        return self.regime == "solid" or self.phase == "up"

    @property
    def rotating(self) -> bool:
        return self.phase in ("up", "down") and self.regime == "solid" or (self.regime == "binary" and self.phase == "up")

    def trigger(self, frame, cooldown) -> bool:
        if frame - self.last_accept < cooldown:
            return False
        self.last_accept = frame
        self.phase = "up"
        if self.regime == "binary":
            self.angle = self.g.idle_deg  # the gate sweeps from idle within this frame
            self.window = 1
        else:
            # the activation lasts while the flipper rises and is held up
            swing_s = abs(self.g.active_deg - self.angle) / abs(self.rate)
            self.window = max(int(math.ceil(swing_s * self.fps - 1e-9)), 1) + self.hold_frames
        self.struck = False
        return True

    def advance(self, dt) -> float:
        """Rotate by one sub-step; returns the signed angular rate used (rad/s)."""
        g = self.g
        if self.phase == "up":
            target, rate = g.active_deg, self.rate
        elif self.phase == "down":
            target, rate = g.idle_deg, -self.rate
        else:
            return 0.0
        new = self.angle + rate * dt
        if (new - target) * rate >= 0:  # reached the target this step
            new = target
            if self.phase == "up" and self.regime == "solid":
                self.phase, self.left_in_phase = "hold", self.hold_frames
            elif self.phase == "down":
                self.phase = "idle"
        used = (new - self.angle) / dt if dt > 0 else 0.0
        self.angle = new
        return math.radians(used)

    def end_frame(self):
        """Frame bookkeeping: hold countdown, binary gate closing."""
        if self.regime == "binary":
            if self.phase == "up":
                self.phase, self.left_in_phase = "shown", 3  # the raised flipper stays visible a few frames
            elif self.phase == "shown":
                self.left_in_phase -= 1
                if self.left_in_phase <= 0:
                    self.phase, self.angle = "idle", self.g.idle_deg
        elif self.phase == "hold":
            self.left_in_phase -= 1
            if self.left_in_phase <= 0:
                self.phase = "down"
        if self.window > 0:
            self.window -= 1
            return self.window == 0  # the activation closed with this frame
        return False


class PinballSim:
    """Interactive PinballSim. ``step(left, right)`` advances one frame.

    ``regime``: "binary" or "solid"; ``seed`` fixes ball launches (the run is
    deterministic for a seed and an action sequence); ``cooldown_frames``
    defaults to 10 in the solid regime (the paper's limit) and 1 in the binary
    one; ``max_episode_s`` ends a ball that never drains. ``table``: a
    ``Table`` or a preset name ("upstream", the authors' game; "pinballsim",
    the default).
    """

    def __init__(self, regime: str = "binary", seed: int = 0, fps: float = 60.0, table: Table | None = None,
                 physics: PhysicsParams | None = None, cooldown_frames: int | None = None,
                 swing_frames: int = 2, hold_frames: int = 4, max_episode_s: float = 60.0,
                 log_ground_truth: bool = True):
        if regime not in REGIMES:
            raise ValueError(f"regime must be one of {REGIMES}, got {regime!r}")
        if fps <= 0 or swing_frames < 1 or hold_frames < 0:
            raise ValueError("fps > 0, swing_frames >= 1 and hold_frames >= 0 are required")
        self.regime, self.seed, self.fps = regime, seed, float(fps)
        self.table = make_table(table) if table is not None else pinballsim_table()
        self.physics = physics or PhysicsParams()
        self.cooldown = (10 if regime == "solid" else 1) if cooldown_frames is None else int(cooldown_frames)
        self.swing_frames, self.hold_frames, self.max_episode_s = swing_frames, hold_frames, max_episode_s
        self.log_ground_truth = log_ground_truth
        p = self.physics
        self.g = p.gravity * self.fps ** 2  # px/s^2
        self.ln_friction = math.log(p.friction) * self.fps  # per second
        self._static = self.table.static_colliders()
        self.reset()

    # -- episode control -------------------------------------------------
    def reset(self) -> FrameInfo:
        """Start over: frame 0, episode 0, a new ball; clears counts and ground truth."""
        self.rng = np.random.default_rng(self.seed)
        self.frame, self.t = 0, 0.0
        self.flippers = [_Flipper(self.table.left, self.regime, self.fps, self.swing_frames, self.hold_frames),
                         _Flipper(self.table.right, self.regime, self.fps, self.swing_frames, self.hold_frames)]
        self.episodes: list[EpisodeStats] = []
        # every sub-step when logging the ground truth, else the last GT_KEPT (what ``scene`` looks back on)
        self._gt = [] if self.log_ground_truth else collections.deque(maxlen=GT_KEPT)
        self._gt_t = [] if self.log_ground_truth else collections.deque(maxlen=GT_KEPT)
        self._touching = [False, False]
        self._new_ball()
        return self._info(False, False, False)

    def _new_ball(self, relaunch: bool = False):
        tb = self.table
        x0, y0, x1, y1 = tb.spawn_box
        self.x, self.y = float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1))
        vx0, vx1, vy0, vy1 = tb.spawn_v
        if tb.spawn_v_step > 0:  # whole multiples, bounds included (upstream: randint px/frame)
            q = tb.spawn_v_step
            self.vx = float(self.rng.integers(round(vx0 / q), round(vx1 / q) + 1)) * q
            self.vy = float(self.rng.integers(round(vy0 / q), round(vy1 / q) + 1)) * q
        else:
            self.vx, self.vy = float(self.rng.uniform(vx0, vx1)), float(self.rng.uniform(vy0, vy1))
        if relaunch:
            self.stats.relaunches += 1
            return
        self.episode_start = self.frame
        self.stats = EpisodeStats(len(self.episodes))
        self._log(0)

    def _close_episode(self, end):
        self.stats.end = end
        self.stats.frames = self.frame - self.episode_start
        for f in self.flippers:  # an activation still open when the ball is gone counts as a miss
            if f.window > 0:
                self.stats.misses += 0 if f.struck else 1
                self.stats.hits += 1 if f.struck else 0
                f.window = 0
        self.episodes.append(self.stats)

    # -- one frame -------------------------------------------------------
    def step(self, left: bool = False, right: bool = False) -> FrameInfo:
        """One frame with trigger requests for the left and right flipper."""
        for f, want in zip(self.flippers, (left, right)):
            if want:
                if f.trigger(self.frame, self.cooldown):
                    self.stats.actions += 1
                else:
                    self.stats.rejected += 1
        p, dt_frame = self.physics, 1.0 / self.fps
        n = p.substeps
        if any(f.rotating for f in self.flippers):
            tip = max(abs(math.radians(f.rate)) * f.g.length for f in self.flippers)
            n = max(n, int(math.ceil((p.max_speed + tip) * dt_frame / p.max_step_px)))
        dt = dt_frame / n
        damp = math.exp(self.ln_friction * dt)
        hit = [False, False]
        drained = False
        for k in range(n):
            moving, static = [], list(self._static)
            for i, f in enumerate(self.flippers):
                if not f.collider:
                    f.advance(dt)
                    continue
                a0 = f.angle
                w = f.advance(dt)
                if w != 0.0 or a0 != f.angle:
                    moving.append((i, f, w))
                else:
                    static.append(f.g.capsule(f.angle))
            vx, vy = self.vx, self.vy + self.g * dt
            vx, vy = vx * damp, vy * damp
            vx, vy = self._cap(vx, vy)
            x, y, vx, vy, mask = sweep(self.x, self.y, vx, vy, dt, static, self.table.ball_radius)
            touch_static = [bool(mask & CONTACT_LEFT), bool(mask & CONTACT_RIGHT)]
            touching = list(touch_static)
            for i, f, w in moving:
                cap = f.g.capsule(f.angle)
                px, py = f.g.pivot
                vin = (vx, vy)
                x, y, vx, vy, touched, imp, ny = push_out(
                    x, y, vx, vy, cap, self.table.ball_radius, lambda qx, qy: (-w * (qy - py), w * (qx - px)))
                touching[i] |= touched
                if imp and ny < 0 and f.window > 0:
                    if not f.struck:
                        hit[i] = True
                        if self.table.hit_boost != 1.0:
                            x, y, vx, vy = self._boost(x, y, vin, (vx, vy), cap)
                    f.struck = True
            vx, vy = self._cap(vx, vy)
            self.x, self.y, self.vx, self.vy = x, y, vx, vy
            self.t = (self.frame + (k + 1) / n) / self.fps
            for i, f in enumerate(self.flippers):
                if touching[i] and not self._touching[i]:
                    if f.window > 0:
                        if touch_static[i]:  # a raised, held flipper met by the ball
                            hit[i] |= not f.struck
                            f.struck = True
                    else:
                        self.stats.bounces += 1
                self._touching[i] = touching[i]
            if mask & 1:
                self.stats.wall_contacts += 1
            self._log(mask | (CONTACT_HIT if any(hit) else 0))
            if self.y > self.table.drain_y:
                drained = True
                break
        self.frame += 1
        self.t = self.frame / self.fps
        for f in self.flippers:
            if f.end_frame():
                if f.struck:
                    self.stats.hits += 1
                else:
                    self.stats.misses += 1
        info = self._info(hit[0], hit[1], drained)
        if not drained and self._stuck():
            self._new_ball(relaunch=True)
        if drained or (self.frame - self.episode_start) / self.fps > self.max_episode_s:
            self._close_episode("drain" if drained else "timeout")
            self._touching = [False, False]
            self._new_ball()
        return info

    def _boost(self, x, y, vin, vout, cap):
        """The upstream hit: the ball's velocity before the contact reflected
        about the contact normal, times ``hit_boost`` (the cap follows), and the
        ball moved ``hit_clearance`` px off the flipper."""
        tb = self.table
        qx, qy = closest_point(x, y, cap)
        d = math.hypot(x - qx, y - qy)
        if d == 0.0:
            return x, y, vout[0], vout[1]
        nx, ny = (x - qx) / d, (y - qy) / d
        vx, vy, moved = reflect(vin[0], vin[1], nx, ny, 1.0)
        if not moved:  # the ball was already leaving: boost the flipper's own response
            vx, vy = vout
        vx, vy = self._cap(vx * tb.hit_boost, vy * tb.hit_boost)
        reach = tb.ball_radius + cap.radius + tb.hit_clearance
        return qx + nx * reach, qy + ny * reach, vx, vy

    def _stuck(self) -> bool:
        tb = self.table
        return (tb.relaunch_below is not None and self.y >= tb.relaunch_below
                and math.hypot(self.vx, self.vy) < tb.stuck_speed)

    def _cap(self, vx, vy):
        s = math.hypot(vx, vy)
        vmax = self.physics.max_speed
        if s > vmax:
            k = vmax / s
            return vx * k, vy * k
        return vx, vy

    def _log(self, contact):
        lf, rf = self.flippers
        self._gt_t.append(self.t)
        self._gt.append((self.t * 1000.0, self.x, self.y, self.vx, self.vy, math.hypot(self.vx, self.vy),
                         lf.angle, rf.angle, lf.window > 0, rf.window > 0, contact, len(self.episodes)))

    def _info(self, hl, hr, drained):
        lf, rf = self.flippers
        return FrameInfo(self.frame, self.t, self.x, self.y, self.vx, self.vy, lf.angle, rf.angle, hl, hr,
                         drained, len(self.episodes))

    # -- outputs ---------------------------------------------------------
    def ground_truth(self) -> np.ndarray:
        """Ground truth, one row per physics sub-step (``GROUND_TRUTH_DTYPE``)."""
        return np.array(list(self._gt), dtype=GROUND_TRUTH_DTYPE)

    def scene(self, t_s: float | None = None) -> Scene:
        """The playfield at time ``t_s`` (default now): the latest physics
        sub-step at or before it, within the logged past."""
        if t_s is None or t_s >= self.t:
            row = self._gt[-1]
        else:
            i = max(bisect.bisect_right(self._gt_t, t_s + 1e-12) - 1, 0)
            row = self._gt[i]
        t = row[0] / 1000.0 if t_s is None else t_s
        _, x, y, *_rest = row
        capsules = []
        for geom, angle in ((self.table.left, row[6]), (self.table.right, row[7])):
            c = geom.capsule(float(angle))
            capsules.append((c.ax, c.ay, c.bx, c.by, c.radius, FLIPPER))
        discs = tuple((led.x, led.y, led.radius, LED_ON) for led in self.table.leds if led.is_on(t))
        return Scene((x, y, self.table.ball_radius), tuple(capsules), discs)

    def view(self, out: int = 128) -> View:
        """The camera's field of view (the flipper zone) drawn on ``out`` px."""
        x0, y0, s = self.table.fov
        return View(x0, y0, s, out)

    def render(self, view: View | None = None, t_s: float | None = None) -> np.ndarray:
        """Grey-level image of the scene (default: the camera's 128 x 128 view)."""
        view = view or self.view()
        key = (view, id(self.table))
        if getattr(self, "_renderer_key", None) != key:
            self._renderer, self._renderer_key = Renderer(view, self.table), key
        return self._renderer.render(self.scene(t_s))

    def metrics(self) -> dict:
        """Totals over finished episodes: the paper's hit rate, miss rate,
        per-episode hits and actions, conversion rate."""
        eps = self.episodes
        n = len(eps)
        tot = {k: sum(getattr(e, k) for e in eps) for k in ("actions", "hits", "misses", "bounces", "wall_contacts",
                                                            "rejected", "relaunches")}
        act = tot["actions"]
        tot.update(episodes=n, drains=sum(e.end == "drain" for e in eps),
                   hit_rate=tot["hits"] / act if act else 0.0, miss_rate=tot["misses"] / act if act else 0.0,
                   hits_per_episode=tot["hits"] / n if n else 0.0, actions_per_episode=act / n if n else 0.0,
                   conversion_rate=(tot["hits"] / (tot["hits"] + tot["bounces"])
                                    if tot["hits"] + tot["bounces"] else 0.0))
        return tot
