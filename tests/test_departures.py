"""The ``departures`` experiment: quick cells, the report, and what the measurements must show."""

from __future__ import annotations

import numpy as np
import pytest

import experiments.departures as D
from experiments import EXPERIMENTS


@pytest.fixture(scope="module")
def rows():
    return [{**c, **D.run_cell(c)} for c in D.cells(True, "torch")]


def _speed(rows, dt):
    return next(r for r in rows if r["kind"] == "speed" and r["dt_ms"] == dt)


def test_registered_and_cells_are_json():
    import json

    from experiments.runner import available

    assert "departures" in available() and EXPERIMENTS["departures"].run_cell is D.run_cell
    for quick in (True, False):
        cs = D.cells(quick, "torch")
        assert cs and all(c["backend"] == "torch" for c in cs)
        json.dumps(cs)
    assert len(D.cells(True, "torch")) < len(D.cells(False, "torch"))


def test_cap_binds_at_high_speed_from_real_packages(rows):
    """At 1000 px/s the 500-event cap closes packages well before ΔT = 100 ms; at rest ΔT closes them. Checked
    against packages cut here from the same recording."""
    from events.packaging import AECP, package
    from experiments.recording import record_events

    r = _speed(rows, 100.0)
    top, rest = r["per_speed"]["1000"], r["per_speed"]["0"]
    assert top["count_closed"] > 0.9 and top["pk_ms"] < 0.3 * 100.0
    assert rest["count_closed"] == 0 and abs(rest["pk_ms"] - 100.0) < 1.0
    ev, gt, dur = record_events({"trajectory": "line", "direction_deg": 0.0, "profile": D.QUICK_PROFILE}, 0)
    pk = [p for p in package(ev, AECP(500, 100.0), 0, int(dur * 1e6)) if p.t_end_us <= dur * 1e6]
    t = gt["t_ms"]
    inside = (gt["x"] >= 0) & (gt["x"] <= 256) & (gt["y"] >= 0) & (gt["y"] <= 256)

    def sel(p):
        m = (t >= p.t_start_us / 1000) & (t < p.t_end_us / 1000)
        return m.any() and np.all(gt["speed"][m] == 1000.0) and np.all(inside[m])

    at_top = [p.duration_ms for p in pk if sel(p)]
    assert at_top and len(at_top) >= top["n_pk"]  # the cell keeps only the in-view ones
    assert abs(np.mean(at_top) - top["pk_ms"]) < 1.5


def test_window_definition_flips_the_trend(rows):
    """Package windows: r falls from ΔT 16.7 to 100 ms; fixed ΔT bins of the same output: it rises."""
    a, b = _speed(rows, 16.7)["variants"], _speed(rows, 100.0)["variants"]
    assert b["package"]["r"] < a["package"]["r"]
    assert b["fixed_dt"]["r"] > a["fixed_dt"]["r"]
    assert b["fixed_dt"]["r"] > b["package"]["r"] + 0.1


def test_rf5_misses_go_perpendicular(rows):
    rf = {(r["rf"], r["offset_px"], r["segment_weight"]): r for r in rows if r["kind"] == "rf"}
    r3, r5 = rf[(3, 0, D.PAPER_SEGMENT_WEIGHT)], rf[(5, 0, D.PAPER_SEGMENT_WEIGHT)]
    assert r5["accuracy"] < r3["accuracy"]
    assert r5["perpendicular"] > r3["perpendicular"] + 5.0
    # the perpendicular share accounts for most of the RF 5 misses
    assert r5["perpendicular"] > 0.5 * (100.0 - r5["accuracy"])
    # the centre track's drive is larger in the segment row it runs along than in either flank
    p = r5["profile_rows"]
    assert p["filter_main"] > max(p["filter_minus"], p["filter_plus"])


def test_report(rows, tmp_path):
    md = D.report(rows, tmp_path)
    assert md.startswith("### Where we depart from the paper, and why")
    assert "**Answer (r vs ΔT).**" in md and "**Answer (RF 5x5).**" in md
    for f in ("r_vs_dt.md", "windows_and_mfr_vs_speed.png", "rf_accuracy_vs_offset.png", "rf_segment_rows.csv"):
        assert (tmp_path / f).exists()
