"""Ball speed from the mean firing rate (MFR) of the winning DS population.

The paper reads the speed v off the MFR of the winning DS population, which
grows monotonically with the ball's speed (Section "Direction selectivity
and speed estimation"). The mapping is not a constant of the code: it is
*calibrated* on the minimal simulator (line trajectories in the 8
directions over a speed profile, through the 60 Hz display and the event
camera, AECP packaging) and stored as JSON (``speed_calibration.json`` next
to this file), with the RF size / ΔT / N_evt it holds for and the quality
of the fit. The calibration itself runs simulations, so it lives with the
experiments (``experiments.speed_calibration``, ``snn-pinball calibrate-speed``)::

    model = SpeedModel.load()          # the committed calibration
    v = model.predict(mfr)             # input px/s (the 128 x 128 input's pixels)
    v_sim = model.predict(mfr, units="sim")   # simulator px/s (the paper's 0-1000 px/s)

MFR: spikes of the winning DS population (most active ``ds_wta`` neuron,
else most active DS population) in one package's decision window, per
neuron of that population, per second of the window (spikes/neuron/s); the
window is the network's activity from a package's release to the next one's
(see :mod:`experiments.package_windows`). Windows with a silent
DS layer carry no speed (``decode_state`` gives ``v = None``) and are left
out of the fit.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from snn_graph.atomic import write_text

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
        write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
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
