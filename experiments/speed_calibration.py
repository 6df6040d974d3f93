"""Calibrate the DS-MFR -> ball speed model on the minimal simulator.

``calibrate()`` drives line trajectories in the 8 directions over a speed
profile (minimal sim -> 60 Hz display -> event camera -> AECP) through the
sP network, fits ``pinball_model.speed.SpeedModel`` to the (MFR, speed) of
every usable package window and writes its JSON (``snn-pinball calibrate-speed``).
"""

from __future__ import annotations

import datetime as _dt
import time

import numpy as np

from pinball_model.decode import coarse_directions, winning_mfrs
from pinball_model.speed import DEFAULT_PATH, SpeedModel, fit, quality

from .package_windows import simulate_windows
from .recording import SCALE


def calibration_data(rf_size: int = 3, dt_max_ms: float = 16.7, n_evt: int = 500, sigma_deg: float = 30.0,
                     directions=(0, 45, 90, 135, 180, 225, 270, 315), profile: dict | None = None,
                     backend: str = "torch", seed: int = 0, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """(mfr, speed in input px/s) of every usable package window: line
    trajectories in ``directions`` over the speed ``profile`` (minimal sim ->
    60 Hz display -> camera -> AECP), ball inside the field, speed constant
    over the package, DS layer not silent."""
    ms, vs = [], []
    for k, d in enumerate(directions):
        traj = {"trajectory": "line", "direction_deg": float(d), "profile": profile}
        w = simulate_windows(traj, rf_size, dt_max_ms, backend, sigma_deg=sigma_deg, n_evt=n_evt, seed=seed + k)
        dec = coarse_directions(w["wta"], w["ds"])
        m = winning_mfrs(w["wta"], w["ds"], w["ds_sizes"], w["w0"], w["w1"])
        ok = w["in_view"] & w["speed_const"] & (w["speed"] > 0) & (dec >= 0) & (w["w1"] > w["w0"])
        ms.append(m[ok])
        vs.append(w["speed"][ok] * SCALE)
        if progress:
            progress(f"direction {d:g}: {int(ok.sum())} windows")
    return np.concatenate(ms), np.concatenate(vs)


def calibrate(rf_size: int = 3, dt_max_ms: float = 16.7, n_evt: int = 500, sigma_deg: float = 30.0,
              directions=(0, 45, 90, 135, 180, 225, 270, 315), hold_s: float = 0.5, cycles: int = 1,
              step: float = 100.0, top: float = 1000.0, degree: int = 2, backend: str = "torch", seed: int = 0,
              out=DEFAULT_PATH, progress=print) -> SpeedModel:
    """Calibrate the MFR -> speed mapping on the minimal simulator and write
    it to ``out`` (None: do not write). The paper's full profile is
    ``hold_s=1, cycles=3``; the committed file says which was used."""
    t0 = time.perf_counter()
    profile = {"step": float(step), "top": float(top), "hold_s": float(hold_s), "cycles": int(cycles)}
    mfr, speed = calibration_data(rf_size, dt_max_ms, n_evt, sigma_deg, directions, profile, backend, seed,
                                  progress)
    if len(mfr) < 10:
        raise RuntimeError(f"only {len(mfr)} usable windows: the network is silent; cannot calibrate")
    coef, deg = fit(mfr, speed, degree)
    model = SpeedModel(coef, float(mfr.max()), int(rf_size), float(dt_max_ms), int(n_evt), float(sigma_deg),
                       float(1.0 / SCALE))
    model.quality = quality(model, mfr, speed)
    model.meta = {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": f"snn-pinball calibrate-speed --rf {rf_size} --dt {dt_max_ms:g} --n-evt {n_evt} "
                   f"--sigma {sigma_deg:g} --hold {hold_s:g} --cycles {cycles} --degree {degree} "
                   f"--backend {backend} --seed {seed}",
        "degree": deg, "backend": backend, "directions_deg": [float(d) for d in directions],
        "speed_profile_sim_px_s": profile, "stimulus": "MinimalSim line, 60 Hz display, EVK4-preset camera, "
                                                       "128x128 ROI of the 256 px field, AECP positive events",
        "mfr": "spikes/neuron/s of the winning DS population over a package's decision window "
               "(release of the package to release of the next)",
        "wall_s": round(time.perf_counter() - t0, 1)}
    if out is not None:
        model.save(out)
        if progress:
            progress(f"wrote {out}")
    return model
