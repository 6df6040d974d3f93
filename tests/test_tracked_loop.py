"""The tracked loop (beyond the paper): the decoder's least-squares track, the policy's re-arming, the named
loop settings and their search (closed_loop.decoder, closed_loop.policy, closed_loop.loop.LOOPS,
experiments.loop_tune)."""

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from closed_loop import decoder as dec_mod
from closed_loop.decoder import LoopDecoder, track_velocity
from closed_loop.loop import LOOPS, ClosedLoop, loop_settings
from closed_loop.policy import BallState, Capsule, StrikePolicy, Triangle
from sim.table import upstream_table

TABLE = upstream_table()
DOCS = Path(__file__).resolve().parents[1] / "docs" / "tuning"


def test_track_velocity_is_the_least_squares_slope_and_the_displacement_for_two_points():
    t = np.array([0.0, 0.016, 0.035, 0.05, 0.067])
    pts = [(10 + 300 * s, 50 - 800 * s, s) for s in t]
    assert track_velocity(pts) == pytest.approx((300.0, -800.0))
    (x0, y0, t0), (x1, y1, t1) = pts[1], pts[3]
    assert track_velocity([pts[1], pts[3]]) == ((x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0))
    # one outlier moves a 5-point fit less than the two-point displacement it ends
    bad = pts[:-1] + [(pts[-1][0] + 6.0, pts[-1][1], pts[-1][2])]
    two = track_velocity(bad[-2:])
    five = track_velocity(bad)
    assert abs(five[0] - 300.0) < abs(two[0] - 300.0) / 2


class _Positions(LoopDecoder):
    """A decoder fed positions (game px) directly: the network's recording is not needed to test the track."""

    def __init__(self, **kw):
        super().__init__(view=None, **kw)
        self.queue = []

    def _position(self, rec, n_steps):
        return self.queue.pop(0)


@pytest.fixture
def fed(monkeypatch):
    monkeypatch.setattr(dec_mod, "input_to_game", lambda view, x, y: (x, y))
    monkeypatch.setattr(dec_mod, "coarse_direction", lambda rec: 0)  # a readout saying "right" throughout
    monkeypatch.setattr(dec_mod, "fine_angle", lambda rec: 0.0)

    class Rec:
        n_steps = 17

    def play(decoder, positions, t0=0.0, dt=0.0167):
        out = []
        for i, (x, y) in enumerate(positions):
            decoder.queue.append((x, y, 1.0))  # frac 1: the state refers to the package's end
            out.append(decoder.decode(Rec(), t0 + i * dt, t0 + (i + 1) * dt))
        return out

    return play


def test_track_decoder_takes_speed_and_direction_from_the_last_positions(fed):
    rng = np.random.default_rng(0)
    true = [(100.0 + 16.7 * i, 200.0 + 8.35 * i) for i in range(12)]  # 1000 x 500 px/s: down-right
    noisy = [(x + rng.normal(0, 3), y + rng.normal(0, 3)) for x, y in true]
    truth_phi = math.degrees(math.atan2(-500.0, 1000.0)) % 360
    track = fed(_Positions(phi_source="track", track_n=5), noisy)
    paper = fed(_Positions(phi_source="readout"), noisy)
    assert track[0].v == 0.0  # one position: no motion yet
    err = lambda s: math.hypot(s.vx - 1000.0, s.vy - 500.0)  # noqa: E731
    # the readout (stubbed at 0 deg) sets the paper decoder's direction; the track ignores it
    assert all(s.phi_deg == 0.0 for s in paper[1:])
    assert abs((track[-1].phi_deg - truth_phi + 180) % 360 - 180) < 10
    assert np.mean([err(s) for s in track[5:]]) < 0.5 * np.mean([err(s) for s in paper[5:]])


def test_track_restarts_after_a_gap(fed):
    d = _Positions(phi_source="track", track_n=5)
    fed(d, [(0.0, 0.0), (10.0, 0.0), (20.0, 0.0)])
    assert len(d._track) == 3
    # 0.2 s later (> max_gap_s), moving the other way: the old positions are dropped
    s = fed(d, [(500.0, 0.0), (490.0, 0.0)], t0=0.25)
    assert len(d._track) == 2 and s[-1].vx < 0 and s[0].v == 0.0


def test_bad_track_length():
    with pytest.raises(ValueError, match="track_n"):
        LoopDecoder(None, phi_source="track", track_n=1)
    with pytest.raises(ValueError, match="phi_source"):
        LoopDecoder(None, phi_source="kalman")


def test_rearm_gives_one_strike_per_approach():
    g = TABLE.left
    inside = (g.pivot[0] + g.length / 2, g.pivot[1] - 5.0)
    near = (inside[0], inside[1] - TABLE.ball_radius - 10.0)  # just outside the region
    far = (inside[0], inside[1] - TABLE.ball_radius - 60.0)
    states = [inside, near, inside, far, inside]

    def fired(rearm):
        pol = StrikePolicy("binary", table=TABLE, rearm_px=rearm)
        assert not pol.regions[0].contains(*near) and pol.regions[0].outside(*near) < 20.0
        return [pol.act(BallState(x, y, 0.0, 0.0), 0.0167)[0] for x, y in states]

    assert fired(0.0) == [True, False, True, False, True]  # the paper's: every entry
    assert fired(20.0) == [True, False, False, False, True]  # re-armed only by the far position
    with pytest.raises(ValueError, match="rearm_px"):
        StrikePolicy("binary", table=TABLE, rearm_px=-1.0)


def test_region_outside_distances():
    cap = Capsule((0.0, 0.0), (10.0, 0.0), 2.0)
    assert cap.outside(5.0, 5.0) == pytest.approx(3.0) and cap.outside(5.0, 1.0) < 0
    tri = Triangle((0.0, 0.0), (10.0, 0.0), (0.0, 10.0))
    assert tri.outside(1.0, 1.0) == 0.0
    assert tri.outside(-3.0, 5.0) == pytest.approx(3.0) and tri.outside(5.0, -4.0) == pytest.approx(4.0)


def test_loop_settings_are_closedloop_keywords_and_unknown_names_are_refused():
    for name in LOOPS:
        loop = ClosedLoop(decoder="oracle", n_episodes=1, **loop_settings(name))
        assert loop.policy.rearm_px == LOOPS[name]["rearm_px"] and loop.decoder.phi_source == LOOPS[name][
            "phi_source"]
    assert LOOPS["paper"] == {"phi_source": "readout", "track_n": 4, "rearm_px": 0.0, "size": 5,
                              "horizon": "paper"}
    with pytest.raises(ValueError, match="unknown loop 'fast'"):
        loop_settings("fast")


def test_tracked_preset_is_the_documented_search_winner():
    """LOOPS['tracked'] is what snn-pinball tune --stage loop chose (docs/tuning/result_loop.json), not a
    hand-edited set of numbers."""
    res = json.loads((DOCS / "result_loop.json").read_text())
    assert res["winner"] == LOOPS["tracked"]
    rows = res["rows"]
    best = max((r for r in rows if r["feasible"]), key=lambda r: (r["hit_rate_pct"], r["hits_per_episode"]))
    assert {k: best[k] for k in LOOPS["tracked"]} == LOOPS["tracked"]


def test_loop_search_quick_runs_scores_and_validates(tmp_path):
    pytest.importorskip("numba")
    from experiments import loop_tune

    res = loop_tune.run_loop_search(tmp_path, quick=True, workers=1, progress=False)
    assert len(res["rows"]) == 1 + len(loop_tune.candidates(loop_tune.LOOP_GRID_QUICK)) - 1
    assert res["rows"][0]["phi_source"] == "readout"  # the paper's loop, scored first
    assert res["winner"] == {k: loop_tune.winner(res["rows"])[k] for k in loop_tune.LOOP_GRID}
    v = res["validation"]["totals"]
    assert v["runs"] == 1 and v["episodes"] == 2 and v["actions"] > 0
    for f in ("loop.csv", "loop.md", "loop_validation.md", "result_loop.json"):
        assert (tmp_path / f).stat().st_size > 0


def test_winner_prefers_feasible_rows():
    from experiments.loop_tune import winner

    rows = [{"hit_rate_pct": 90.0, "hits_per_episode": 0.5, "feasible": False},
            {"hit_rate_pct": 70.0, "hits_per_episode": 2.0, "feasible": True},
            {"hit_rate_pct": 70.0, "hits_per_episode": 3.0, "feasible": True}]
    assert winner(rows) is rows[2]
    assert winner(rows[:1]) is rows[0]  # none feasible: the best hit rate


def test_cli_loop_takes_a_named_loop_and_single_overrides(tmp_path, capsys, monkeypatch):
    from snn_compile import loop_command

    seen = {}
    real = loop_command.ClosedLoop

    def spy(*a, **kw):
        seen.update(kw)
        return real(*a, **kw)

    monkeypatch.setattr(loop_command, "ClosedLoop", spy)
    ap = argparse.ArgumentParser()
    loop_command.add_subcommands(ap.add_subparsers(dest="cmd"))
    args = ap.parse_args(["loop", "--decoder", "oracle", "--loop", "tracked", "--rearm-px", "35", "--episodes", "1",
                          "--max-episode-s", "3", "--quiet", "--out", str(tmp_path)])
    assert args.func(args) == 0
    assert seen["phi_source"] == "track" and seen["rearm_px"] == 35.0 and seen["size"] == LOOPS["tracked"]["size"]
    assert "tracked loop" in capsys.readouterr().out
