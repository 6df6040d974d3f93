"""The characterisation experiments: registration, one tiny cell each, reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import EXPERIMENTS
from experiments.angle_readout import FLOOR_DISPLAYS, display_floor, displayed_direction, run_angle_cell
from experiments.direction_accuracy import run_direction_cell
from experiments.metrics import ang_diff, shortest_delay_ms
from experiments.network_tables import out_degrees, run_network_cell
from experiments.speed_estimation import run_speed_cell
from pinball_model.speed import SpeedModel

TINY = {"step": 500.0, "top": 1000.0, "hold_s": 0.4, "cycles": 1}  # 0, 500, 1000, 500 px/s: 1.6 s
NAMES = ("direction_accuracy", "speed_estimation", "angle_readout", "network_tables")


@pytest.fixture(autouse=True)
def _no_disk_cache(monkeypatch):
    monkeypatch.setenv("SNN_PINBALL_CACHE", "off")


def line_cell(direction=0, rf=3):
    return {"direction": direction, "rf": rf, "dt_ms": 16.7, "profile": TINY, "backend": "torch", "seed": 0}


@pytest.fixture(scope="module")
def rows():
    import os

    os.environ["SNN_PINBALL_CACHE"] = "off"
    out = {
        "direction_accuracy": [run_direction_cell(line_cell(0)), run_direction_cell(line_cell(90))],
        "speed_estimation": [run_speed_cell(line_cell(0)), run_speed_cell(line_cell(90))],
        "angle_readout": [run_angle_cell({"rf": 3, "sigma": 30.0, "rotation": r, "speed": 1000.0,
                                            "duration_s": 0.8, "dt_ms": 16.7, "backend": "torch", "seed": 0})
                          for r in ("cw", "ccw")],
        "network_tables": [run_network_cell({"rf": 3, "direction": 90, "dt_ms": 16.7, "profile": TINY,
                                               "backend": "torch", "seed": 0})],
    }
    os.environ.pop("SNN_PINBALL_CACHE", None)
    return out


def test_registered_with_json_cells():
    for name in NAMES:
        exp = EXPERIMENTS[name]
        quick, full = exp.cells(True, "torch"), exp.cells(False, "torch")
        assert quick and len(quick) < len(full)
        json.dumps(quick), json.dumps(full)
        assert all(c["backend"] == "torch" for c in quick)
        assert exp.cells(True, "reference")[0]["backend"] == "reference"
    full = EXPERIMENTS["direction_accuracy"].cells(False, "torch")
    assert {c["network"] for c in full} == {"paper", "lowlatency"}  # the full grid on both networks
    assert {c["network"] for c in EXPERIMENTS["direction_accuracy"].cells(True, "torch")} == {"paper"}
    full = [c for c in full if c["network"] == "paper"]
    assert len(full) == 8 * 5 * 3 and {c["dt_ms"] for c in full} == {16.7, 40.0, 100.0}
    assert {c["rf"] for c in full} == {3, 5, 7, 9, 11} and all(c["profile"] is None for c in full)
    ang = EXPERIMENTS["angle_readout"].cells(False, "torch")
    shown = [c for c in ang if "refresh_hz" in c]  # the same circle on other displays, RF 3 / σ 30 only
    assert {(c["refresh_hz"], c["rf"], c["sigma"], c["rotation"], c["network"]) for c in shown} == {
        (hz, 3, 30.0, r, n) for hz in FLOOR_DISPLAYS for r in ("cw", "ccw") for n in ("paper", "lowlatency")}
    assert None in FLOOR_DISPLAYS and not any("refresh_hz" in c for c in EXPERIMENTS["angle_readout"].cells(
        True, "torch"))
    ang = [c for c in ang if "refresh_hz" not in c]
    assert {(c["sigma"], c["rf"], c["rotation"], c["network"]) for c in ang} == {
        (s, rf, r, n) for s in (10.0, 30.0, 50.0, 150.0) for rf in (3, 5) for r in ("cw", "ccw")
        for n in ("paper", "lowlatency")}
    ang = [c for c in ang if c["network"] == "paper"]
    assert {(c["sigma"], c["rf"], c["rotation"]) for c in ang} == {
        (s, rf, r) for s in (10.0, 30.0, 50.0, 150.0) for rf in (3, 5) for r in ("cw", "ccw")}


def test_direction_cell(rows):
    for r, d in zip(rows["direction_accuracy"], (0, 90)):
        json.dumps(r)
        for k in ("accuracy", "accuracy_decided", "accuracy_ds", "silent", "n_scored", "per_speed", "confusion",
                  "position_error_px", "window_ms", "events_per_package"):
            assert k in r
        assert r["direction"] == d and r["n_scored"] > 50
        assert 0 <= r["silent"] <= 100
        # the network sees these directions well: a wrong decoder (or ground truth) would fail this
        assert r["accuracy"] > 60
        assert sum(n for n, _ in r["per_speed"].values()) == r["n_scored"]
        assert sum(r["confusion"].values()) == r["n_scored"]
        assert r["confusion"][str(d)] == sum(c for _, c in r["per_speed"].values())
        assert set(r["per_speed"]) <= {"0", "500", "1000"}  # binned to the profile's levels
        assert r["per_speed"].get("0", [0])[0] < 5  # speed-0 windows are not scored (only ramps)
        assert r["position_error_px"] < 8
        assert 0 < r["window_ms"] <= 16.7 + 1


def test_speed_cell(rows):
    for r in rows["speed_estimation"]:
        json.dumps(r)
        assert r["n"] == len(r["speed"]) == len(r["mfr"]) > 50
        # MFR grows with speed. Measured r 0.77 (dir 0) and 0.75 (dir 90), n 90/91; the committed speed
        # calibration has r 0.79 over 27k windows. Without a relation r would be ~N(0, 1/sqrt(n) = 0.105),
        # so 0.5 is ~5 sigma above chance (a shuffled pairing measures 0.13 and 0.16).
        assert r["r"] > 0.5
        # Recompute the metrics independently from the scored windows the row stores (mfr rounded to 3
        # decimals, hence abs=1e-3): Pearson r by hand, then the OLS of z(speed) on z(mfr), whose slope is
        # r and intercept 0, so residual e = z(v) - r z(x). A wrong pairing of windows, metrics computed on
        # other windows, or errors left in raw units (px/s instead of z units) fail these.
        x, v = np.asarray(r["mfr"], float), np.asarray(r["speed"], float)
        dx, dv = x - x.mean(), v - v.mean()
        r_ind = (dx * dv).sum() / np.sqrt((dx ** 2).sum() * (dv ** 2).sum())
        zx, zv = dx / np.sqrt((dx ** 2).mean()), dv / np.sqrt((dv ** 2).mean())
        e = zv - r_ind * zx
        assert r["r"] == pytest.approx(r_ind, abs=1e-3)
        assert r["r2"] == pytest.approx(1.0 - (e ** 2).mean(), abs=1e-3)  # var(z(v)) = 1
        assert r["rmse"] == pytest.approx(np.sqrt((e ** 2).mean()), abs=1e-3)
        assert r["mae"] == pytest.approx(np.abs(e).mean(), abs=1e-3)  # not a function of r alone
        # per speed: [mean z-MFR, std z-MFR, mean MFR, n] of the same windows
        assert set(r["per_speed"]) == {f"{s:g}" for s in np.unique(v)} == {"0", "500", "1000"}
        for s, (mz, sz, mm, n) in r["per_speed"].items():
            sel = v == float(s)
            assert n == sel.sum() and mm == pytest.approx(x[sel].mean(), abs=1e-3)
            assert mz == pytest.approx(zx[sel].mean(), abs=1e-3) and sz == pytest.approx(zx[sel].std(), abs=1e-3)
        means = [r["per_speed"][s][2] for s in ("0", "500", "1000")]
        assert means[0] < means[1] < means[2]
        # the MFR is in the speed calibration's units (spikes/neuron/s of the winning DS population, same
        # rf 3 / 16.7 ms): each level's mean lies within one std of the committed calibration's windows
        # at that speed (stored 13.2 +- 3.5 @ 500 and 20.4 +- 7.2 @ 1000 sim px/s; measured 12.5/12.1 and
        # 18.6/17.8). A rate per ms, or per population instead of per neuron, is off by 1000x or ~450x (the DS sizes).
        cal = SpeedModel.load().quality["per_speed_sim_px_s"]
        for s in ("500", "1000"):
            assert abs(r["per_speed"][s][2] - cal[s]["mfr_mean"]) < cal[s]["mfr_std"], s
    up = rows["speed_estimation"][1]
    assert len(up["mfr_series"]) == 8 and len(up["mfr_series"][0]) == len(up["series_speed"])
    assert "mfr_series" not in rows["speed_estimation"][0]


def test_angle_cell(rows):
    for r in rows["angle_readout"]:
        json.dumps(r)
        for k in ("mae_deg", "median_deg", "silent", "coarse_mae_deg", "lag_ms", "mae_at_lag_deg",
                  "lag_fine_ms", "mae_at_lag_fine_deg", "floor_mae_deg", "active_neurons", "raster", "gt_dir"):
            assert k in r
        assert 0 <= r["mae_deg"] <= 180 and r["mae_at_lag_deg"] <= r["mae_deg"]
        # 1 ms steps include the 5 ms ones: never a worse minimum, and a lag within a step of the coarse one
        assert r["mae_at_lag_fine_deg"] <= r["mae_at_lag_deg"] and abs(r["lag_fine_ms"] - r["lag_ms"]) < 5
        # the ideal estimator through the same 60 Hz display (4 ms path) errs less than the network, and far
        # more than nothing: the monitor's hold alone costs degrees at 1000 px/s
        assert r["display"] == "60 Hz" and r["path_ms"] == 4.0 and 5.0 < r["floor_mae_deg"] < r["mae_deg"]
        assert r["mae_at_lag_deg"] < 30  # the readout tracks the turning direction (with a lag)
        assert 0 <= r["lag_ms"] <= 200 and 1 <= r["active_neurons"] <= 36
        assert len(r["raster"]) > 10 and all(0 <= i < 36 for _, i in r["raster"])


def test_network_cell(rows):
    r = rows["network_tables"][0]
    json.dumps(r)
    assert r["total_neurons"] == 24620 and r["neurons"]["segment_map"] == 484
    # configuration checks (the summed delays of the network, and ΔT + that sum), not measurements
    assert r["latency_ms"] == 5.0 and r["reaction_ms"] == pytest.approx(21.7)
    # the measurement: package release -> first ds_wta spike (after >= 50 ms of WTA silence), in spikes.
    # No spike can arrive before the summed delays (5 steps = 5 ms); a backend that dropped a delay
    # would answer earlier.
    # And it answers within one package window (ΔT 16.7 ms) plus the delays, i.e. before the package after
    # next is due. Measured: 14.0 ms (median of 5 onsets).
    print("measured onset", r["measured_wta_delay_ms"], "ms over", r["n_onsets"], "onsets")
    assert r["n_onsets"] >= 3 and r["latency_ms"] <= r["measured_wta_delay_ms"] <= r["reaction_ms"]
    assert r["latency_path"][0] == "input" and r["latency_path"][-1] in ("ds_wta", "angle_readout")
    d = {x["connection"]: x["delay_ms"] for x in r["delays"]}
    assert d["segment_map->ds:facilitation"] == "2" and d["segment_map->ds:trigger"] == "1"
    # synaptic events = spikes x out-degree: every segment cell feeds at most 8 x 2 TDE synapses
    s, e = r["spikes"]["segment_map"], r["syn_events"]["segment_map"]
    assert 0 < s and s * 8 <= e <= s * 16
    assert r["syn_events"]["filter_map"] == r["spikes"]["filter_map"]  # one segment cell each
    assert r["syn_events"]["angle_readout"] == r["spikes"]["angle_readout"] * 35  # lateral inhibition


def test_out_degrees_match_expansion():
    from pinball_model import build_pinball

    g = build_pinball()
    deg = out_degrees(g)
    total = sum(len(g.expand(p)) for p in g.projections)
    assert sum(int(v.sum()) for v in deg.values()) == total
    assert int(deg["ds_90"].max()) == 1 + 36  # its WTA unit and the 36 readout neurons


def test_reports_write_files(rows, tmp_path):
    for name in NAMES:
        exp = EXPERIMENTS[name]
        out = tmp_path / name
        md = exp.report(rows[name], out)
        assert md.startswith("###") and len(md) > 200
        pngs, csvs, mds = list(out.glob("*.png")), list(out.glob("*.csv")), list(out.glob("*.md"))
        assert csvs and mds and all(f.stat().st_size > 0 for f in csvs + mds)
        if name != "network_tables":
            assert pngs and all(f.stat().st_size > 1000 for f in pngs)
    text = (tmp_path / "direction_accuracy" / "direction_accuracy.md").read_text()
    assert "68.5" in text  # the paper's number beside ours
    assert "0.873" in (tmp_path / "speed_estimation" / "speed_estimation.md").read_text()
    assert "148" in (tmp_path / "network_tables" / "dynamic_power.md").read_text()
    assert "24620" in (tmp_path / "network_tables" / "neuron_count.md").read_text()


def test_angle_report_states_the_raw_error_first_and_labels_the_lag_correction(rows, tmp_path):
    rs = rows["angle_readout"]
    md = EXPERIMENTS["angle_readout"].report(rs, tmp_path)
    raw = [r["mae_deg"] for r in rs]
    assert f"**Raw error (no lag correction): {min(raw):.0f}–{max(raw):.0f}°**" in md
    assert md.index("Raw error") < md.index("Lag-corrected") and "chosen per cell on the same windows" in md
    header = (tmp_path / "angle_readout.md").read_text().splitlines()[0]
    cols = [c.strip() for c in header.strip("|").split("|")]
    assert cols.index("mae_raw_deg") < cols.index("lag_ms") < cols.index("mae_lag_corrected_deg")
    assert "mae_deg" not in cols  # no unlabelled error column


def test_network_report_labels_configured_latency(rows, tmp_path):
    EXPERIMENTS["network_tables"].report(rows["network_tables"], tmp_path)
    lines = (tmp_path / "latency.md").read_text().splitlines()[2:]
    assert lines[0].startswith("| measured:")  # the measurement first
    assert all(("configured" in x) for x in lines if "latency" in x and "measured" not in x)


def test_displayed_direction_is_the_held_chord():
    """On a straight line every chord is the direction; on a circle the screen shows the chord between the
    last two refreshes, which points along the tangent at their mid-time, whatever the time asked."""
    t = np.arange(400, dtype=np.float64)
    x, y = 10.0 + 0.6 * t, 50.0 - 0.8 * t  # y down: 53.13° of motion, y up
    for period in (16.667, 8.333, 0.5):
        d = displayed_direction(x, y, np.array([40.0, 123.4, 250.0]), period)
        assert np.allclose(d, np.rad2deg(np.arctan2(0.8, 0.6)))
    w = 2 * np.pi / 360.0  # one turn in 360 ms, counter-clockwise on screen
    x, y = 60.0 + 40.0 * np.cos(w * t), 60.0 - 40.0 * np.sin(w * t)
    period = 1000.0 / 60.0
    for tq in (100.0, 108.0, 116.0):  # the same frame is on screen from 100.0 to 116.67 ms
        last = np.floor(tq / period) * period
        mid = last - period / 2.0
        tangent = (np.rad2deg(w * mid) + 90.0) % 360.0
        got = displayed_direction(x, y, np.array([tq]), period)[0]
        assert ang_diff(got, tangent) < 0.05  # the interpolation of the 1 ms rows
    # the held chord is the same for every time of one frame, and trails the true direction by up to a frame
    assert np.ptp(displayed_direction(x, y, np.array([100.5, 108.0, 116.0]), period)) < 1e-9
    true_116 = (np.rad2deg(w * 116.0) + 90.0) % 360.0
    assert ang_diff(displayed_direction(x, y, np.array([116.0]), period)[0], true_116) > 20.0


def test_display_floor_scores_the_windows_like_the_readout():
    t = np.arange(1000, dtype=np.float64)
    w_rad = 2 * np.pi / 500.0
    x, y = 60.0 + 40.0 * np.cos(w_rad * t), 60.0 - 40.0 * np.sin(w_rad * t)
    gt = (np.rad2deg(w_rad * t) + 90.0) % 360.0
    edges = np.arange(0, 1001, 4)
    p0, p1 = edges[:-1].astype(float), edges[1:].astype(float)
    win = {"w0": edges[1:-1], "w1": edges[2:], "p0": p0[:-1], "p1": p1[:-1],
           "gt_dir": gt[((p0[:-1] + p1[:-1]) / 2).astype(int)], "gt_x_ms": x, "gt_y_ms": y}
    per_ms = np.rad2deg(w_rad)  # 0.72° per ms, the 1000 px/s circle's turn rate
    # ideal display, no extra delay allowed: the chord ending at the window's last step (interpolated in the
    # 1 ms rows: the chord of that step's millisecond) points 4.5 ms past the package's mid-point (the truth)
    fine, d = display_floor(win, 0.5, 0.0, max_extra_ms=0)
    assert abs(fine - 4.5 * per_ms) < 0.01 and d == 0
    # with a delay to choose, the best fixed one lands the chord on the truth: 4 or 5 ms, half a step off
    best, d = display_floor(win, 0.5, 0.0)
    assert d in (4, 5) and abs(best - 0.5 * per_ms) < 0.01
    # the path is a floor on the delay: 4 ms lands the chord 0.5 ms past the truth; 6 ms is the best allowed
    assert abs(display_floor(win, 0.5, 4.0, max_extra_ms=0)[0] - 0.5 * per_ms) < 0.01
    late, d_late = display_floor(win, 0.5, 6.0)
    assert d_late == 6 and abs(late - 1.5 * per_ms) < 0.01
    held, d_held = display_floor(win, 1000.0 / 60.0, 0.0)
    slow, d_slow = display_floor(win, 1000.0 / 60.0, 4.0)
    assert 6 * per_ms < held <= slow and d_slow >= 4  # the monitor's hold costs more; the path can only add
    assert np.isnan(display_floor({**win, "p0": win["p0"] * 0.0}, 0.5, 0.0)[0])  # all in the transient


def test_shortest_delay_to_the_readout_follows_the_trigger_path():
    from dataclasses import replace

    from pinball_model import PAPER, build_pinball

    assert shortest_delay_ms(build_pinball(PAPER, rf_size=3)) == 4.0  # filter, segment, trigger, readout
    assert shortest_delay_ms(build_pinball(replace(PAPER, delay_trigger=3.0), rf_size=3)) == 5.0  # facilitation
    assert shortest_delay_ms(build_pinball(replace(PAPER, delay_readout=2.0), rf_size=3)) == 5.0
