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

from snn_graph.program import EVENT_DTYPE
from snn_graph.radix import stable_order

try:
    from numba import njit
except ImportError:  # the pixel pass then runs as plain Python (slow, same arithmetic)
    njit = None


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
        self._phase = self.rng.uniform(0.0, 1.0, n)  # leak phases, spread so leaks are not synchronous
        self._ev_pix = np.empty((3, 4 * _PER_PIXEL), np.int64)  # event buffers of the pixel pass
        self._ev_t = np.empty((3, 4 * _PER_PIXEL), np.float64)
        self._busy = np.zeros(n, np.bool_)  # its scratch: the pixels that may emit
        self._consts = None  # set_frame's time-constant constants, in the frames' dtype
        self.L = None
        self.t = None

    # -- input -------------------------------------------------------------
    def set_frame(self, img: np.ndarray, t_s: float) -> None:
        img = np.asarray(img)
        if img.shape != self.shape:
            raise ValueError(f"display image has shape {img.shape}, the camera ROI is {self.shape}")
        lum = img.ravel()
        if lum.dtype != np.float32 and lum.dtype != np.float64:  # other images are read as float64
            lum = lum.astype(np.float64)
        if self.L is None:  # at rest on the first image; memorised level a random fraction below
            self.Y, self.tau = np.empty(len(lum)), np.zeros(len(lum))
            self._dn = np.full(len(lum), np.nan, lum.dtype)  # equal to no level: every pixel is set
            self._set_levels(lum)
            self.L = self.Y.copy()
            self.M = self.L - self._phase * self.theta_on
            self.last = np.full(self.L.shape, -1.0)
            self.t = float(t_s)
            return
        if t_s > self.t + 1e-12:
            raise ValueError("set_frame: advance the camera to the frame's time first")
        self._set_levels(lum)

    def _set_levels(self, lum):
        """The pixels whose level ``dn = max(lum, 0) * white_dn`` changed get their log level
        ``lin_log(dn)`` and time constant (v2e: darker pixels are slower), in one compiled pass,
        computed in the frame's precision."""
        p = self.params
        if self._consts is None or self._consts.dtype != lum.dtype:
            tau0 = 1.0 / (2.0 * math.pi * p.cutoff_hz) if p.cutoff_hz else 0.0
            self._consts = np.array([20.0, 275.0, 1e-3, 1.0, tau0, 0.0, p.white_dn], lum.dtype)
        _update_pixels(lum, self._dn, self.Y, self.tau, p.lin_log_dn, math.log(p.lin_log_dn),
                       p.cutoff_hz is not None, self._consts)

    # -- events ------------------------------------------------------------
    def advance(self, t_s: float) -> np.ndarray:
        """Events in ``[self.t, t_s)`` with the current image held; time moves to ``t_s``."""
        if self.L is None:
            raise ValueError("EventCamera.advance: show a frame first (set_frame)")
        t0, t1 = self.t, float(t_s)
        dt = t1 - t0
        if dt <= 0:
            return np.zeros(0, EVENT_DTYPE)
        p = self.params
        # one pass over the pixels: leak drift, then threshold crossings of the pixels whose low-pass
        # still moves (or that hold events the refractory period delayed), or the exact leak crossing
        # of a static one; resumed with larger buffers should the events outgrow them
        count = np.zeros(3, np.int64)
        start = 0
        while True:
            start = _pixel_pass(self.L, self.M, self.Y, self.tau, self.theta_on, self.theta_off, self.leak,
                                self.last, t0, t1, p.refractory_s, p.cutoff_hz is not None, p.leak_rate_hz > 0,
                                start, self._busy, self._ev_pix, self._ev_t, count)
            if start == self.L.size:
                break
            self._ev_pix = np.concatenate([self._ev_pix, np.empty_like(self._ev_pix)], axis=1)
            self._ev_t = np.concatenate([self._ev_t, np.empty_like(self._ev_t)], axis=1)
        if p.shot_noise_hz > 0 and (n := self.rng.poisson(p.shot_noise_hz * self.L.size * dt)):
            nidx = self.rng.integers(0, self.L.size, n)
            tn = t0 + self.rng.random(n) * dt
            npol = (self.rng.random(n) < 0.5).astype(np.int8)
        else:
            nidx, tn, npol = _NO_PIX, _NO_T, _NO_POL
        self.t = t1
        x, y, t_us, pol = _sorted_events(self._ev_pix, self._ev_t, count, nidx, tn, npol, self.shape[1],
                                         self.M, self.theta_on, self.theta_off)
        ev = np.empty(len(t_us), EVENT_DTYPE)
        ev["x"], ev["y"], ev["t"], ev["p"] = x, y, t_us, pol
        return ev


def _update_pixels(lum, dn_old, Y, tau, lin_dn, log_lin_dn, lowpass, c):
    """``_set_levels`` for the pixels whose display level ``dn`` (luminance ``lum`` clipped at 0, NaN
    kept, times white) differs from ``dn_old``; ``c``: the constants 20, 275, 1e-3, 1 and tau0 of the
    time constant, 0 and white, in ``lum``'s type (the precision numpy gives ``(dn + 20) / 275`` on the
    frame)."""
    for i in range(lum.shape[0]):
        x = lum[i]
        d = (c[5] if x < c[5] else x) * c[6]
        if d == dn_old[i]:
            continue
        dn_old[i] = d
        d64 = np.float64(d)
        Y[i] = d64 * (log_lin_dn / lin_dn) if d64 < lin_dn else np.log(max(d64, lin_dn))
        if lowpass:  # v2e: darker pixels are slower
            i01 = min(max((d + c[0]) / c[1], c[2]), c[3])
            tau[i] = c[4] / i01


_NO_PIX, _NO_T, _NO_POL = np.zeros(0, np.int64), np.zeros(0, np.float64), np.zeros(0, np.int8)


def _sorted_events(e_pix, e_t, count, nidx, tn, npol, cols, M, theta_on, theta_off):
    """The pixel pass's events (rows ON, OFF, leak), then the shot-noise events, as (x, y, t µs,
    p) sorted stably by the time rounded to µs (the order ``make_events`` gives; a radix sort).
    Each shot-noise event also resets its pixel's memorised level ``M`` by its threshold, in the
    events' order."""
    n = count[0] + count[1] + count[2] + nidx.shape[0]
    pix = np.empty(n, np.int64)
    t_us = np.empty(n, np.int64)
    pol = np.empty(n, np.int8)
    j = 0
    for c in range(3):
        for q in range(count[c]):
            pix[j] = e_pix[c, q]
            t_us[j] = np.int64(np.rint(e_t[c, q] * 1e6))
            pol[j] = 0 if c == 1 else 1
            j += 1
    for q in range(nidx.shape[0]):
        M[nidx[q]] += theta_on[nidx[q]] if npol[q] == 1 else -theta_off[nidx[q]]
        pix[j] = nidx[q]
        t_us[j] = np.int64(np.rint(tn[q] * 1e6))
        pol[j] = npol[q]
        j += 1
    order = stable_order(t_us)
    x = np.empty(n, np.int16)
    y = np.empty(n, np.int16)
    t_out = np.empty(n, np.int64)
    p_out = np.empty(n, np.int8)
    for k in range(n):
        o = order[k]
        x[k] = pix[o] % cols
        y[k] = pix[o] // cols
        t_out[k] = t_us[o]
        p_out[k] = pol[o]
    return x, y, t_out, p_out


#: most events one pixel can emit in one call: crossings are capped at 10,000 per direction and
#: a pixel that crosses one way cannot cross the other in the same call
_PER_PIXEL = 10_001


def _pixel_pass(L, M, Y, tau, theta_on, theta_off, leak, last, t0, t1, refr, lowpass, leaking,
                start, busy, e_pix, e_t, count):
    """Advance pixels ``start..`` from ``t0`` to ``t1`` with their image held (``busy``: scratch, the
    pixels that may emit; set when ``start`` is 0), appending their
    events to ``e_pix`` / ``e_t`` row 0 (ON crossings), 1 (OFF crossings) and 2 (leak events),
    each in pixel order, ``count`` events per row (``_sorted_events`` then sorts them stably by
    time). Returns the pixel it stopped before: ``len(L)`` when done, earlier when a row might
    overflow (the caller grows the buffers and resumes there).

    A pixel is *moving* while its low-pass has not reached the image (``|Y - L| > 1e-6``) or
    while it holds more than one threshold of change (events the refractory period delayed).
    Its low-pass follows the closed form ``L1 = Y + (L0 - Y) exp(-dt / tau)``; the k-th
    crossing of level ``M + k theta`` happens at ``tau ln((L0 - Y) / (level - Y))`` (0 when
    the level was passed already), pushed back to ``t_{k-1} + refractory``; crossings before
    ``t1`` are events. A static pixel one threshold above ``M`` emits its leak event when the
    drift ``leak * t`` closes the gap. Compiled by numba (no fast-math) when it is installed.
    """
    n_pix = L.shape[0]
    cap = e_pix.shape[1]
    dt = t1 - t0
    if start == 0:  # leak drift of every pixel, and which pixels may emit (a loop the compiler vectorises)
        for i in range(n_pix):
            if leaking:
                M[i] -= leak[i] * dt
            d = L[i] - M[i]
            busy[i] = (abs(Y[i] - L[i]) > 1e-6) | (d >= theta_on[i]) | (d <= -theta_off[i])
    for i in range(start, n_pix):
        if not busy[i]:
            continue
        if count[0] + _PER_PIXEL > cap or count[1] + _PER_PIXEL > cap or count[2] + 1 > cap:
            return i
        d = L[i] - M[i]
        if abs(Y[i] - L[i]) > 1e-6 or d >= 2.0 * theta_on[i] or d <= -theta_off[i]:
            y, l0 = Y[i], L[i]
            l1 = y + (l0 - y) * np.exp(-dt / tau[i]) if lowpass else y
            L[i] = l1
            for c in range(2):
                sign = 1 if c == 0 else -1
                theta = theta_on[i] if c == 0 else theta_off[i]
                n = int(np.floor(sign * (l1 - M[i]) / theta))
                if n <= 0:
                    continue
                n = min(n, 10_000)
                last_rel = max(last[i] - t0, -1.0)
                run_max = -np.inf
                emitted = 0
                t_last = -np.inf
                for k in range(1, n + 1):
                    tk = 0.0
                    if lowpass:
                        level = M[i] + sign * k * theta
                        if sign * (level - l0) > 0:
                            tk = tau[i] * np.log(max((l0 - y) / (level - y), 1.0))
                    tk = min(tk, dt)
                    if refr > 0:  # t'_k = max(t_k, t'_{k-1} + refr), t'_0 = the last event
                        s = tk - k * refr
                        if k == 1:
                            s = max(s, last_rel)
                        run_max = max(run_max, s)
                        tk = run_max + k * refr
                    if tk < dt:
                        e_pix[c, count[c]] = i
                        e_t[c, count[c]] = t0 + tk
                        count[c] += 1
                        emitted += 1
                        t_last = max(t_last, tk)
                M[i] += sign * emitted * theta
                if emitted:
                    last[i] = t0 + t_last
        elif d >= theta_on[i]:
            excess = d - theta_on[i]
            te = max(max(t1 - excess / max(leak[i], 1e-12), t0), last[i] + refr)
            if te < t1:
                M[i] += theta_on[i]
                last[i] = te
                e_pix[2, count[2]] = i
                e_t[2, count[2]] = te
                count[2] += 1
    return n_pix


if njit is not None:
    _sorted_events = njit(cache=True, nogil=True)(_sorted_events)
    _update_pixels = njit(cache=True, nogil=True)(_update_pixels)
    _pixel_pass = njit(cache=True, nogil=True, error_model="numpy")(_pixel_pass)
