"""Decoding of the ball state (x, y, v, phi) and the speed calibration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pinball_model import build_pinball
from experiments.speed_calibration import calibrate
from pinball_model.decode import (ball_position, coarse_direction, decode_state, ds_mfr, ds_sizes_for, fine_angle,
                                  window_steps, winning_mfr, wta_counts)
from pinball_model.speed import DEFAULT_PATH, SpeedModel, fit
from pinball_model.state import BallState, DecodedState, input_to_game
from snn_graph import Recording

POPS = ["input", "filter_map", "segment_map", "ds_0", "ds_45", "ds_90", "ds_135", "ds_180", "ds_225", "ds_270",
        "ds_315", "ds_wta", "angle_readout"]


def make_rec(spikes: dict, n_steps: int = 20, start: int = 0) -> Recording:
    e = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    sp = {p: e for p in POPS}
    for k, (t, i) in spikes.items():
        order = np.lexsort((np.asarray(i), np.asarray(t)))
        sp[k] = (np.asarray(t, np.int64)[order], np.asarray(i, np.int64)[order])
    return Recording(1.0, start, n_steps, sp)


@pytest.fixture(scope="module")
def program():
    from snn_compile import compile

    return compile(build_pinball(), "torch")


def test_ball_position_centroid_maps_cells_to_input_pixels():
    # filter-map cells (ox, oy) = (20, 30) x3 and (22, 30) x1 -> centroid (20.5, 30) -> input (41, 60)
    idx = [30 * 64 + 20] * 3 + [30 * 64 + 22]
    rec = make_rec({"filter_map": ([1, 2, 3, 4], idx)})
    assert ball_position(rec) == pytest.approx((41.0, 60.0))
    assert ball_position(make_rec({})) is None
    # the window restricts the spikes used
    assert ball_position(rec, window=(4, 5)) == pytest.approx((44.0, 60.0))
    assert ball_position(rec, window=(10, 12)) is None


def test_coarse_direction_is_wta_argmax_with_ds_fallback():
    rec = make_rec({"ds_wta": ([1, 2, 3, 4], [2, 2, 1, 7])})
    assert list(wta_counts(rec)) == [0, 1, 2, 0, 0, 0, 0, 1]
    assert coarse_direction(rec) == 90
    # WTA silent: the most active DS population
    rec = make_rec({"ds_225": ([1, 2], [3, 4]), "ds_0": ([1], [0])})
    assert coarse_direction(rec) == 225
    assert coarse_direction(rec, fallback_ds=False) is None
    assert coarse_direction(make_rec({})) is None


def test_mfr_is_spikes_per_neuron_per_second():
    sizes = ds_sizes_for(3)
    assert sum(sizes.values()) == 3612 and sizes[0] == 22 * 21 and sizes[45] == 21 * 21
    rec = make_rec({"ds_90": (np.arange(10), np.zeros(10)), "ds_wta": ([1], [2])}, n_steps=20)
    m = ds_mfr(rec, sizes)
    assert m[90] == pytest.approx(10 / sizes[90] / 0.020)
    assert m[0] == 0.0
    assert winning_mfr(rec, sizes) == pytest.approx(m[90])
    assert winning_mfr(make_rec({}), sizes) == 0.0


def test_window_steps():
    assert window_steps((16_700, 33_400)) == (16, 34)
    assert window_steps(None) is None

    class Pk:
        t_start_us, t_end_us = 0, 500

    assert window_steps(Pk()) == (0, 1)


def test_readout_angle_population_vector():
    # neurons 35 (350 deg) and 1 (10 deg) equally: 0 deg
    rec = make_rec({"angle_readout": ([1, 2], [35, 1])})
    assert fine_angle(rec) % 360 == pytest.approx(0.0, abs=1e-6) or fine_angle(rec) == pytest.approx(360.0)
    assert fine_angle(make_rec({})) is None


def test_speed_model_committed_file():
    m = SpeedModel.load(DEFAULT_PATH)
    d = json.loads(DEFAULT_PATH.read_text())
    for k in ("coef", "mfr_max", "rf_size", "dt_max_ms", "n_evt", "quality", "meta"):
        assert k in d
    assert m.rf_size == 3 and m.dt_max_ms == pytest.approx(16.7) and m.n_evt == 500
    q = m.quality
    assert q["monotone"] and m.is_monotone()
    assert q["n_windows"] > 500
    assert q["pearson_r"] > 0.6 and q["r2"] > 0.4  # the fit quality is recorded, and not poor
    grid = np.linspace(0, m.mfr_max, 50)
    v = m.predict(grid)
    assert np.all(np.diff(v) >= 0) and v[-1] > v[0] + 200  # increasing over a useful range
    assert m.predict(m.mfr_max * 3) == pytest.approx(m.predict(m.mfr_max))  # no extrapolation
    assert m.predict(5.0, units="sim") == pytest.approx(2.0 * m.predict(5.0))
    assert m.predict(-1.0) >= 0.0
    # calibrated on sim speeds up to 1000 sim px/s = 500 input px/s: mean predictions track them.
    per = q["per_speed_sim_px_s"]
    speeds = range(100, 1000, 100)
    pred = {s: per[str(s)]["pred_mean_sim"] for s in (*speeds, 1000)}
    # stored: 222 290 382 489 604 682 704 732 755 @ 100..900, 757 @ 1000 (sim px/s)
    assert all(pred[a] < pred[b] for a, b in zip(speeds, speeds[1:]))  # faster ball -> larger estimate
    # each within [0.5, 1.5] x the truth over 200..900 (stored ratios 1.45 .. 0.84). A units slip between
    # input and sim px (a factor 2) fails it: x2 gives 2.9 @ 200, /2 gives 0.46 @ 800. Left out: 100 (the
    # MFR floor: the intercept alone is 2 * coef[-1] = 137 sim px/s, ratio 2.2) and 1000 (saturated, 0.76).
    assert all(0.5 * s <= pred[s] <= 1.5 * s for s in range(200, 1000, 100)), pred
    # pred_mean_sim is the mean of 2 * polyval(coef, mfr) over that speed's windows. For a quadratic
    # p(m) = a m^2 + b m + c, E[p(m)] = p(E m) + a Var(m) exactly (no clipping: mfr_max is the data's
    # largest MFR; no floor: p(0) > 0 and p increases), so the stored per-speed MFR mean/std, the stored
    # coefficients and the sim/input scale must reproduce it: a stale quality block or a units slip fails.
    assert len(m.coef) <= 3 and m.predict(0.0) > 0
    a2 = m.coef[-3] if len(m.coef) == 3 else 0.0
    for s, p in per.items():
        expect = m.sim_px_per_input_px * (np.polyval(m.coef, p["mfr_mean"]) + a2 * p["mfr_std"] ** 2)
        assert p["pred_mean_sim"] == pytest.approx(expect, rel=1e-9), s


def test_fit_recovers_and_refuses():
    mfr = np.linspace(0, 10, 50)
    coef, deg = fit(mfr, 3.0 + 40.0 * mfr, degree=2)
    assert deg in (1, 2) and np.polyval(coef, 5.0) == pytest.approx(203.0, rel=1e-6)
    with pytest.raises(ValueError):
        fit(mfr, 500.0 - 40.0 * mfr, degree=2)


def test_calibrate_writes_json(tmp_path):
    out = tmp_path / "cal.json"
    m = calibrate(rf_size=3, dt_max_ms=16.7, directions=(0,), step=500.0, top=1000.0, hold_s=0.4, cycles=1,
                  degree=1, out=out, progress=None)
    d = json.loads(out.read_text())
    assert d["rf_size"] == 3 and d["meta"]["degree"] == 1 and len(d["coef"]) == 2
    assert d["coef"][0] > 0  # faster ball -> higher MFR -> larger speed
    assert SpeedModel.load(out).predict(1.0) == pytest.approx(m.predict(1.0))


def test_decode_state_on_network_output(program):
    """A disc of radius 7.5 input px (the 15 px ball as the 128 px ROI of the
    256 px field sees it) moving up at 250 input px/s, packaged by AECP, one
    step per package: the decoded state follows the ball."""
    from events.packaging import AECP, package
    from events.synthetic import moving_disc, unit_vector

    v_true, ang = 250.0, 90
    ev, dur = moving_disc(ang, v_true, radius=7.5)
    model = SpeedModel.load()
    ux, uy = unit_vector(ang)
    half = 128 / np.sqrt(2.0) + 7.5 + 2.0
    program.reset()
    states, errs = [], []
    for p in package(ev, AECP(500, 16.7)):
        e = p.events.copy()
        e["t"] = p.t_end_us
        stop = int(np.ceil((p.t_end_us + 1) / 1000.0))
        rec = program.step(e, stop - program.t)
        st = decode_state(rec, speed_model=model)
        assert isinstance(st, DecodedState) and len(st.as_tuple()) == 5
        assert st.t_ms == pytest.approx(rec.start_step + rec.n_steps)
        # true centre at the middle of the package's events (lead-in 5 ms)
        t_mid = (0.5 * (p.t_start_us + p.t_end_us) - 5000.0) / 1e6
        cx, cy = 63.5 + (-half + v_true * t_mid) * ux, 63.5 + (-half + v_true * t_mid) * uy
        if st.x is not None and 20 < cy < 108:
            errs.append((st.x - cx, st.y - cy))
            states.append(st)
    assert len(states) >= 10
    errs = np.array(errs)
    assert np.abs(errs[:, 0]).max() < 2.0  # across the motion: on the ball's centre line
    assert np.abs(np.median(errs[:, 1])) < 5.0  # along it: within a few px (ON events lead the centre)
    assert errs[:, 1].std() < 2.0
    moving = [s for s in states if s.coarse_dir is not None]
    assert sum(s.coarse_dir in (45, 90, 135) for s in moving) >= 0.8 * len(moving)
    phis = [s.phi for s in states if s.phi is not None]
    assert np.median([abs((p - ang + 180) % 360 - 180) for p in phis]) < 20
    vs = [s.v for s in states if s.v is not None]
    # 250 input px/s = 500 sim px/s. Derived band: the calibration's own windows at 500 sim px/s had
    # MFR mean 13.2, std 3.5; their +-2 std MFR range, through the model, is [192, 391] input px/s (the
    # calibration's RMSE, 84.5 input px/s, would give the looser 250 +- 169). Measured: median 211
    # (21 windows, 195..224). A factor-2 units slip (422 or 105) falls outside.
    cal = model.quality["per_speed_sim_px_s"]["500"]
    lo, hi = model.predict([cal["mfr_mean"] - 2 * cal["mfr_std"], cal["mfr_mean"] + 2 * cal["mfr_std"]])
    assert lo < np.median(vs) < hi, (lo, np.median(vs), hi)
    # one constant speed: the window-to-window scatter stays below the model's RMSE (measured std 6.1)
    assert np.std(vs) < model.quality["rmse_input_px_s"]
    vx, vy = states[-1].velocity()
    assert vy < 0 and abs(vx) < abs(vy)  # up = -y in image coordinates
    # without a speed model: no speed, the rest decoded
    st = decode_state(rec)
    assert st.v is None and st.mfr >= 0.0


def test_decoded_state_converts_to_the_game_frame():
    from types import SimpleNamespace

    view = SimpleNamespace(x0=0.0, y0=69.0, scale=0.5)  # 256 game px seen on 128 input px
    assert input_to_game(view, 0, 0) == (1.0, 70.0) and input_to_game(view, 127, 127) == (255.0, 324.0)
    moving = DecodedState(10.0, 20.0, 100.0, 90.0, 45, 3.0, 50.0).in_game(view)
    assert isinstance(moving, BallState)
    assert (moving.x, moving.y, moving.v, moving.phi_deg, moving.t_s) == (21.0, 110.0, 200.0, 90.0, 0.05)
    assert moving.vx == pytest.approx(0.0, abs=1e-9) and moving.vy == pytest.approx(-200.0)  # up: -y
    coarse = DecodedState(10.0, 20.0, 100.0, None, 45, 3.0, 50.0).in_game(view, t_s=1.5)
    assert coarse.phi_deg == 45.0 and coarse.t_s == 1.5  # the readout is silent: the WTA direction
    still = DecodedState(10.0, 20.0, None, 90.0, 90, 0.0, 50.0).in_game(view)
    assert still.v == 0.0 and still.predict(0.1) == (21.0, 110.0)  # no speed: predict no motion
    assert DecodedState(None, None, None, None, None, 0.0, 50.0).in_game(view) is None
