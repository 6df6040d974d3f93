"""Event camera watching the display: the v2e pixel model, in numpy.

Each pixel (Hu, Delbruck et al., v2e) sees the display's luminance ``I``
(digital numbers, white = ``white_dn``) and keeps:

    Y = linlog(I)                      log intensity, linear below ``lin_log_dn``
    tau dL/dt = Y - L                  photoreceptor low-pass, tau = tau0 / i01,
                                       tau0 = 1 / (2 pi cutoff_hz), i01 = (I + 20) / 275
    L - M >= theta_on   ->  ON event,  M += theta_on
    M - L >= theta_off  ->  OFF event, M -= theta_off
    dM/dt = -leak_rate * theta_on      leak events (ON), per-pixel rate
    shot noise: Poisson, rate per pixel, random polarity, resets M

with per-pixel thresholds ``theta ~ N(mean, sigma)`` (mismatch) and a
refractory period after each event. ``M`` is the memorised brightness.

Why no fixed sub-steps: a display holds its image between refreshes, so ``Y``
is constant there and the low-pass has the closed form
``L(t) = Y + (L0 - Y) exp(-t / tau)``. The camera therefore solves each
threshold crossing time exactly (``t_k = tau ln((L0 - Y) / (M + k theta - Y))``),
pushes later events back by the refractory period, and works only on the
pixels that still change (the ball's, a flipper's, an LED's); static pixels
cost only their leak and shot-noise events. Event timing is then as fine as
the model, not a sub-step grid. Output: tonic-style events, ``t`` in us.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from snn_graph.program import make_events


@dataclass(frozen=True)
class PixelParams:
    """Parameters of the v2e pixel model (log units for thresholds).

    ``cutoff_hz`` None: no photoreceptor low-pass (an ideal, infinitely fast
    pixel). ``refractory_s``: dead time after an event. ``leak_rate_hz``:
    leak events per pixel per second, spread by ``sigma_leak`` (relative).
    ``shot_noise_hz``: noise events per pixel per second.
    """

    pos_thres: float = 0.25
    neg_thres: float = 0.25
    sigma_thres: float = 0.03
    cutoff_hz: float | None = 300.0
    refractory_s: float = 0.5e-3
    leak_rate_hz: float = 0.1
    sigma_leak: float = 0.1
    shot_noise_hz: float = 0.05
    lin_log_dn: float = 20.0
    white_dn: float = 255.0

    def __post_init__(self):
        if self.pos_thres <= 0 or self.neg_thres <= 0:
            raise ValueError(f"thresholds must be > 0, got {self.pos_thres}, {self.neg_thres}")
        if self.sigma_thres < 0 or self.refractory_s < 0 or self.leak_rate_hz < 0 or self.shot_noise_hz < 0:
            raise ValueError("sigma, refractory period, leak and shot-noise rates must be >= 0")
        if self.cutoff_hz is not None and self.cutoff_hz <= 0:
            raise ValueError(f"cutoff_hz must be > 0 or None, got {self.cutoff_hz}")
        if self.lin_log_dn <= 0 or self.white_dn <= 0:
            raise ValueError("lin_log_dn and white_dn must be > 0")

    def to_dict(self) -> dict:
        return asdict(self)


#: Presets. Values are typical for each sensor class (v2e's guidance and the
#: vendors' bias ranges), not calibrated against the paper's cameras.
PRESETS: dict[str, PixelParams] = {
    # Prophesee EVK4-HD (IMX636) ROI: fast pixel, low noise
    "evk4": PixelParams(pos_thres=0.25, neg_thres=0.25, sigma_thres=0.03, cutoff_hz=300.0,
                        refractory_s=0.5e-3, leak_rate_hz=0.1, shot_noise_hz=0.05),
    # iniVation DAVIS346: slower front end, more mismatch and noise
    "davis346": PixelParams(pos_thres=0.3, neg_thres=0.3, sigma_thres=0.05, cutoff_hz=150.0,
                            refractory_s=1.0e-3, leak_rate_hz=0.2, shot_noise_hz=0.5),
    # an ideal pixel: no low-pass, no mismatch, no refractory period, no noise
    "ideal": PixelParams(pos_thres=0.25, neg_thres=0.25, sigma_thres=0.0, cutoff_hz=None,
                         refractory_s=0.0, leak_rate_hz=0.0, shot_noise_hz=0.0),
}


def lin_log(dn: np.ndarray, threshold: float = 20.0) -> np.ndarray:
    """v2e's log mapping: linear (matched in value and slope) below ``threshold`` DN."""
    dn = np.asarray(dn, dtype=np.float64)
    lt = math.log(threshold)
    return np.where(dn < threshold, dn * (lt / threshold), np.log(np.maximum(dn, threshold)))


def _ragged_k(counts: np.ndarray):
    """For segments of lengths ``counts``: segment index and 1-based rank of each element."""
    seg = np.repeat(np.arange(len(counts)), counts)
    starts = np.cumsum(counts) - counts
    k = np.arange(len(seg)) - starts[seg] + 1
    return seg, k


class EventCamera:
    """A ``shape`` (rows, cols) DVS region of interest, seeded.

    ``set_frame(img, t)`` shows a new display image (relative luminance in
    [0, 1], the ROI's pixels) from time ``t`` (s); ``advance(t)`` returns the
    events up to ``t``. The first frame initialises the pixels at rest.
    """

    def __init__(self, params: PixelParams | str = "evk4", shape=(128, 128), seed: int = 0, **overrides):
        if isinstance(params, str):
            if params not in PRESETS:
                raise ValueError(f"unknown camera preset {params!r}; known: {', '.join(PRESETS)}")
            params = PRESETS[params]
        self.params = replace(params, **overrides) if overrides else params
        self.shape = tuple(shape)
        self.seed = seed
        self.reset()

    def reset(self):
        p, n = self.params, self.shape[0] * self.shape[1]
        self.rng = np.random.default_rng(self.seed)
        self.theta_on = np.maximum(self.rng.normal(p.pos_thres, p.sigma_thres, n), 0.01)
        self.theta_off = np.maximum(self.rng.normal(p.neg_thres, p.sigma_thres, n), 0.01)
        self.leak = p.leak_rate_hz * np.maximum(self.rng.normal(1.0, p.sigma_leak, n), 0.0) * self.theta_on
        self._two_on, self._minus_off = 2.0 * self.theta_on, -self.theta_off
        self._phase = self.rng.uniform(0.0, 1.0, n)  # leak phases, spread so leaks are not synchronous
        self.L = None
        self.t = None

    # -- input -------------------------------------------------------------
    def set_frame(self, img: np.ndarray, t_s: float) -> None:
        p = self.params
        img = np.asarray(img)
        if img.shape != self.shape:
            raise ValueError(f"display image has shape {img.shape}, the camera ROI is {self.shape}")
        dn = np.clip(img.ravel(), 0.0, None) * p.white_dn
        if self.L is None:  # at rest on the first image; memorised level a random fraction below
            self.Y = lin_log(dn, p.lin_log_dn)
            self.L = self.Y.copy()
            self.M = self.L - self._phase * self.theta_on
            self.last = np.full(self.L.shape, -1.0)
            self.t = float(t_s)
            self._set_tau(dn, np.arange(len(dn)))
            return
        if t_s > self.t + 1e-12:
            raise ValueError("set_frame: advance the camera to the frame's time first")
        changed = np.flatnonzero(dn != self._dn)
        if len(changed):
            self.Y[changed] = lin_log(dn[changed], p.lin_log_dn)
            self._set_tau(dn, changed)

    def _set_tau(self, dn, idx):
        p = self.params
        if not hasattr(self, "tau"):
            self.tau = np.zeros(len(dn))
            self._dn = dn.copy()
        self._dn[idx] = dn[idx]
        if p.cutoff_hz is None:
            return
        i01 = np.clip((dn[idx] + 20.0) / 275.0, 1e-3, 1.0)  # v2e: darker pixels are slower
        self.tau[idx] = 1.0 / (2.0 * math.pi * p.cutoff_hz) / i01

    # -- events ------------------------------------------------------------
    def advance(self, t_s: float) -> np.ndarray:
        """Events in ``[self.t, t_s)`` with the current image held; time moves to ``t_s``."""
        if self.L is None:
            raise ValueError("EventCamera.advance: show a frame first (set_frame)")
        t0, t1 = self.t, float(t_s)
        dt = t1 - t0
        if dt <= 0:
            return make_events([], [], [], [])
        p = self.params
        if p.leak_rate_hz > 0:
            self.M -= self.leak * dt  # leak drift of the memorised level (ON leak events)
        parts = []
        # pixels still moving, or holding events the refractory period delayed
        d = self.L - self.M
        moving = np.abs(self.Y - self.L) > 1e-6
        moving |= d >= self._two_on
        moving |= d <= self._minus_off
        act = np.flatnonzero(moving)
        # static pixels: leak crossings, at their exact time (before _crossings changes M)
        idle = d >= self.theta_on
        idle &= ~moving
        idle_on = np.flatnonzero(idle)
        if len(act):
            parts += self._crossings(act, t0, dt)
        if len(idle_on):
            excess = self.L[idle_on] - self.M[idle_on] - self.theta_on[idle_on]
            rate = np.maximum(self.leak[idle_on], 1e-12)
            te = np.maximum(np.maximum(t1 - excess / rate, t0), self.last[idle_on] + p.refractory_s)
            ok = te < t1
            idx, te = idle_on[ok], te[ok]
            self.M[idx] += self.theta_on[idx]
            self.last[idx] = te
            parts.append((idx, te, np.ones(len(idx), np.int8)))
        if p.shot_noise_hz > 0:
            n = self.rng.poisson(p.shot_noise_hz * self.L.size * dt)
            if n:
                idx = self.rng.integers(0, self.L.size, n)
                tn = t0 + self.rng.random(n) * dt
                pol = (self.rng.random(n) < 0.5).astype(np.int8)
                np.add.at(self.M, idx, np.where(pol == 1, self.theta_on[idx], -self.theta_off[idx]))
                parts.append((idx, tn, pol))
        self.t = t1
        if not parts:
            return make_events([], [], [], [])
        idx = np.concatenate([q[0] for q in parts])
        tt = np.concatenate([q[1] for q in parts])
        pol = np.concatenate([q[2] for q in parts])
        cols = self.shape[1]
        return make_events(idx % cols, idx // cols, np.round(tt * 1e6).astype(np.int64), pol)

    def _crossings(self, act, t0, dt):
        """Threshold crossings of the pixels ``act`` whose low-pass still moves."""
        p = self.params
        Y, L0, M, tau = self.Y[act], self.L[act], self.M[act], self.tau[act]
        if p.cutoff_hz is None:
            L1 = Y.copy()
        else:
            L1 = Y + (L0 - Y) * np.exp(-dt / tau)
        self.L[act] = L1
        out = []
        for sign, theta in ((1, self.theta_on[act]), (-1, self.theta_off[act])):
            n = np.floor(sign * (L1 - M) / theta).astype(np.int64)
            sel = np.flatnonzero(n > 0)
            if not len(sel):
                continue
            n = np.minimum(n[sel], 10_000)
            seg, k = _ragged_k(n)
            pix = sel[seg]
            level = M[pix] + sign * k * theta[pix]
            y, l0 = Y[pix], L0[pix]
            if p.cutoff_hz is None:
                tk = np.zeros(len(pix))
            else:
                # crossing time of the exponential approach; 0 when the level was already passed
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = (l0 - y) / (level - y)
                    tk = np.where(sign * (level - l0) <= 0, 0.0, tau[pix] * np.log(np.maximum(r, 1.0)))
            tk = np.minimum(tk, dt)
            refr = p.refractory_s
            if refr > 0:  # t'_k = max(t_k, t'_{k-1} + refr): cumulative max of t_k - k refr per pixel
                last_rel = np.maximum(self.last[act[pix]] - t0, -1.0)
                s = tk - k * refr
                first = k == 1
                s[first] = np.maximum(s[first], last_rel[first])
                big = 10.0 + dt + 10_000 * refr
                s = np.maximum.accumulate(s + seg * big) - seg * big
                tk = s + k * refr
            keep = tk < dt
            emitted = np.bincount(seg[keep], minlength=len(sel))
            gi = act[sel]
            self.M[gi] += sign * emitted * theta[sel]
            M[sel] += sign * emitted * theta[sel]
            if keep.any():
                tl = np.full(len(sel), -np.inf)
                np.maximum.at(tl, seg[keep], tk[keep])
                fired = emitted > 0
                self.last[gi[fired]] = t0 + tl[fired]
            out.append((act[pix[keep]], t0 + tk[keep], np.full(int(keep.sum()), 1 if sign > 0 else 0, np.int8)))
        return out
