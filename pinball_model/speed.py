"""Ball speed from the mean firing rate (MFR) of the winning DS population.

The paper reads the speed v off the MFR of the winning DS population, which
grows monotonically with the ball's speed (Section "Direction selectivity
and speed estimation"). The mapping is not a constant of the code: it is
*calibrated* on the minimal simulator (line trajectories in the 8
directions over a speed profile, through the 60 Hz display and the event
camera, AECP packaging) and stored as JSON (``speed_calibration.json`` next
to this file), with the RF size / ΔT / N_evt it holds for and the quality
of the fit::

    snn-pinball calibrate-speed [--rf 3] [--dt 16.7] [--hold 0.5] [--cycles 1] [-o FILE]
    model = SpeedModel.load()          # the committed calibration
    v = model.predict(mfr)             # input px/s (the 128 x 128 input's pixels)
    v_sim = model.predict(mfr, units="sim")   # simulator px/s (the paper's 0-1000 px/s)

MFR: spikes of the winning DS population (most active ``ds_wta`` neuron,
else most active DS population) in one package's decision window, per
neuron of that population, per second of the window (spikes/neuron/s); the
window is the network's activity from a package's release to the next one's
(see :mod:`sim.experiments.characterisation_common`). Windows with a silent
DS layer carry no speed (``decode_state`` gives ``v = None``) and are left
out of the fit.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_PATH = Path(__file__).with_name("speed_calibration.json")


@dataclass
class SpeedModel:
    """speed = polyval(coef, clip(mfr, 0, mfr_max)) (input px/s), floored at 0.

    ``coef``: highest power first (``numpy.polyval``); ``mfr_max``: the
    largest MFR of the calibration data (the fit is not extrapolated);
    ``sim_px_per_input_px``: the camera's scale (2: the 256 px field on the
    128 px ROI), so ``units="sim"`` gives the simulator's px/s.
    """

    coef: list[float]
    mfr_max: float
    rf_size: int = 3
    dt_max_ms: float = 16.7
    n_evt: int = 500
    sigma_deg: float = 30.0
    sim_px_per_input_px: float = 2.0
    quality: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def predict(self, mfr, units: str = "input"):
        """Speed for ``mfr`` (scalar or array): input px/s, or ``units="sim"``."""
        if units not in ("input", "sim"):
            raise ValueError(f"units must be 'input' or 'sim', got {units!r}")
        m = np.clip(np.asarray(mfr, dtype=np.float64), 0.0, self.mfr_max)
        v = np.maximum(np.polyval(np.asarray(self.coef, np.float64), m), 0.0)
        if units == "sim":
            v = v * self.sim_px_per_input_px
        return float(v) if np.ndim(v) == 0 else v

    def is_monotone(self, n: int = 200) -> bool:
        m = np.linspace(0.0, self.mfr_max, n)
        return bool(np.all(np.diff(np.polyval(self.coef, m)) >= -1e-9))

    def to_dict(self) -> dict:
        return {"model": "polynomial speed(mfr), input px/s", **asdict(self)}

    def save(self, path=DEFAULT_PATH) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path=None) -> "SpeedModel":
        path = Path(path) if path is not None else DEFAULT_PATH
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"no speed calibration at {path}; run `snn-pinball calibrate-speed`") from None
        d.pop("model", None)
        return cls(**d)


def fit(mfr: np.ndarray, speed: np.ndarray, degree: int = 2) -> tuple[list[float], int]:
    """Least-squares polynomial speed(mfr); falls back to a lower degree
    when the fit is not monotone increasing over the data's MFR range."""
    mfr = np.asarray(mfr, np.float64)
    speed = np.asarray(speed, np.float64)
    for deg in range(int(degree), 0, -1):
        coef = np.polyfit(mfr, speed, deg)
        m = np.linspace(0.0, mfr.max(), 200)
        if np.all(np.diff(np.polyval(coef, m)) >= -1e-9):
            return [float(c) for c in coef], deg
    raise ValueError("speed does not increase with the MFR: no monotone calibration exists for these data")


def quality(model: SpeedModel, mfr: np.ndarray, speed: np.ndarray) -> dict:
    """Fit quality on the calibration data: Pearson r (MFR vs speed), and R²,
    MAE, RMSE of the predicted speed (input px/s and relative to the speed range)."""
    pred = model.predict(mfr)
    res = speed - pred
    ss = ((speed - speed.mean()) ** 2).sum()
    per_speed = {}
    for s in np.unique(speed):
        sel = speed == s
        per_speed[f"{s * model.sim_px_per_input_px:g}"] = {
            "n": int(sel.sum()), "mfr_mean": float(mfr[sel].mean()), "mfr_std": float(mfr[sel].std()),
            "pred_mean_sim": float(pred[sel].mean() * model.sim_px_per_input_px)}
    return {"n_windows": int(len(speed)), "pearson_r": float(np.corrcoef(mfr, speed)[0, 1]),
            "r2": float(1.0 - (res ** 2).sum() / ss), "mae_input_px_s": float(np.abs(res).mean()),
            "rmse_input_px_s": float(np.sqrt((res ** 2).mean())),
            "speed_range_input_px_s": [float(speed.min()), float(speed.max())],
            "monotone": model.is_monotone(), "per_speed_sim_px_s": per_speed}


def calibration_data(rf_size: int = 3, dt_max_ms: float = 16.7, n_evt: int = 500, sigma_deg: float = 30.0,
                     directions=(0, 45, 90, 135, 180, 225, 270, 315), profile: dict | None = None,
                     backend: str = "torch", seed: int = 0, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """(mfr, speed in input px/s) of every usable package window: line
    trajectories in ``directions`` over the speed ``profile`` (minimal sim ->
    60 Hz display -> camera -> AECP), ball inside the field, speed constant
    over the package, DS layer not silent."""
    from sim.experiments.characterisation_common import SCALE, decoded_direction, simulate_windows, winner_mfr

    ms, vs = [], []
    for k, d in enumerate(directions):
        traj = {"trajectory": "line", "direction_deg": float(d), "profile": profile}
        w = simulate_windows(traj, rf_size, dt_max_ms, backend, sigma_deg, n_evt, seed + k)
        dec = decoded_direction(w["wta"], w["ds"])
        m = winner_mfr(w["wta"], w["ds"], w["ds_sizes"], w["w0"], w["w1"])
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
    from sim.experiments.characterisation_common import SCALE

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


def main(args) -> int:
    model = calibrate(args.rf, args.dt, args.n_evt, args.sigma, hold_s=args.hold, cycles=args.cycles,
                      degree=args.degree, backend=args.backend, seed=args.seed, out=args.output)
    q = model.quality
    print(f"speed(mfr) = polyval({[round(c, 5) for c in model.coef]}, mfr)  [input px/s], "
          f"mfr <= {model.mfr_max:.2f} spikes/neuron/s")
    print(f"fit on {q['n_windows']} windows: r = {q['pearson_r']:.3f}, R² = {q['r2']:.3f}, "
          f"MAE = {q['mae_input_px_s']:.1f} px/s, RMSE = {q['rmse_input_px_s']:.1f} px/s (input px), "
          f"monotone: {q['monotone']}")
    return 0


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register ``calibrate-speed`` on an argparse ``subparsers`` object."""
    p = subparsers.add_parser("calibrate-speed", help="calibrate the DS-MFR -> ball speed model on the minimal "
                                                      "simulator and write its JSON",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--rf", type=int, default=3, choices=(3, 5, 7, 9, 11), help="RF size (default 3)")
    p.add_argument("--dt", type=float, default=16.7, help="AECP ΔT_max in ms (default 16.7)")
    p.add_argument("--n-evt", type=int, default=500, help="AECP N_evt (default 500)")
    p.add_argument("--sigma", type=float, default=30.0, help="angular tuning width (default 30)")
    p.add_argument("--hold", type=float, default=0.5, help="seconds per speed step (paper: 1)")
    p.add_argument("--cycles", type=int, default=1, help="speed-profile cycles (paper: 3)")
    p.add_argument("--degree", type=int, default=2, help="polynomial degree (default 2; lowered if not monotone)")
    p.add_argument("--backend", default="torch", help="snn-compile target (default torch)")
    p.add_argument("--seed", type=int, default=0, help="camera noise seed")
    p.add_argument("-o", "--output", type=Path, default=DEFAULT_PATH, help=f"JSON to write (default {DEFAULT_PATH})")
    p.set_defaults(func=main)
    return p


if __name__ == "__main__":  # python -m pinball_model.speed
    ap = argparse.ArgumentParser(prog="python -m pinball_model.speed")
    sub = ap.add_subparsers(dest="cmd", required=True)
    add_subcommand(sub)
    a = ap.parse_args()
    raise SystemExit(a.func(a))
