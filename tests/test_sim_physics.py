"""Interactive PinballSim: contacts, energy, flipper regimes, cooldown, determinism."""

import math

import numpy as np
import pytest

from sim.physics import CONTACT_LEFT, CONTACT_WALL
from sim.pinball import CONTACT_HIT, PinballSim


def place(sim, x, y, vx, vy):
    sim.x, sim.y, sim.vx, sim.vy = float(x), float(y), float(vx), float(vy)


def side_violations(gt, geom, angle_col, r_ball):
    """Rows where the ball centre is closer to the flipper's segment than
    ball radius + flipper radius, or on the far side of it (while level with it)."""
    px, py = geom.pivot
    bad = 0
    first_side = None
    for row in gt:
        a = math.radians(float(row[angle_col]))
        ux, uy = math.cos(a), math.sin(a)
        rx, ry = row["x"] - px, row["y"] - py
        along = rx * ux + ry * uy
        h = -rx * uy + ry * ux  # signed distance from the segment's line
        if 0.0 <= along <= geom.length:
            side = h > 0
            first_side = side if first_side is None else first_side
            if side != first_side or abs(h) < r_ball + geom.radius - 0.5:
                bad += 1
    return bad


@pytest.mark.parametrize("regime", ["solid", "binary"])
@pytest.mark.parametrize("angle", [0.0, 15.0, 30.0, 45.0])
def test_no_tunnelling_through_a_flipper_at_1000_px_s(regime, angle):
    """A 1000 px/s ball aimed at points along the flipper never crosses it, at rest
    at any angle (solid) or while it swings (both regimes, triggered on arrival)."""
    for frac in (0.2, 0.5, 0.9):
        for incidence in (90.0, 60.0, 120.0):
            sim = PinballSim(regime, seed=0, cooldown_frames=1)
            f = sim.flippers[0]
            g = f.g
            f.angle = angle
            a = math.radians(angle)
            tx, ty = g.pivot[0] + frac * g.length * math.cos(a), g.pivot[1] + frac * g.length * math.sin(a)
            inc = math.radians(incidence)
            dx, dy = math.cos(inc), math.sin(inc)  # mostly downwards
            place(sim, tx - 60 * dx, ty - 60 * dy, 1000 * dx, 1000 * dy)
            sim._gt.clear()
            sim._gt_t.clear()
            for k in range(12):
                sim.step(left=(regime == "binary" or k == 2) and k in (1, 2), right=False)
            gt = sim.ground_truth()
            gt = gt[gt["episode"] == 0]
            if regime == "solid":
                assert side_violations(gt, g, "left_angle", 15.0) == 0
            else:  # the gate is a collider only in its frames: check those rows
                assert side_violations(gt[gt["left_active"]], g, "left_angle", 15.0) == 0
            assert gt["speed"].max() <= 1000.0 + 1e-9


@pytest.mark.parametrize("heading", [0.0, 30.0, 60.0, 150.0, 180.0, 210.0, 300.0, 330.0])
def test_no_tunnelling_through_walls_at_1000_px_s(heading):
    sim = PinballSim("binary", seed=0, physics=None)
    sim.g = 0.0  # no gravity: the ball keeps its speed until friction and walls slow it
    a = math.radians(heading)
    place(sim, 128, 200, 1000 * math.cos(a), -1000 * math.sin(a))
    for _ in range(120):
        sim.step()
    gt = sim.ground_truth()
    gt = gt[gt["episode"] == 0]
    above_lanes = gt["y"] < 330
    assert (gt["x"][above_lanes] >= 15.0 - 1e-6).all() and (gt["x"][above_lanes] <= 256 - 15.0 + 1e-6).all()
    assert (gt["y"] >= 15.0 - 1e-6).all()
    assert (gt["contact"] & CONTACT_WALL).any()


@pytest.mark.parametrize("regime", ["solid", "binary"])
def test_energy_never_grows_without_flipper_hits(regime):
    """E = v^2/2 - g y (y down) never increases between physics steps when no
    flipper is triggered: walls, passive bumpers and resting flippers only lose energy."""
    sim = PinballSim(regime, seed=4)
    for _ in range(60 * 40):
        sim.step()
    gt = sim.ground_truth()
    assert len(sim.episodes) >= 2
    g = sim.g
    for ep in np.unique(gt["episode"]):
        r = gt[gt["episode"] == ep]
        e = 0.5 * r["speed"] ** 2 - g * r["y"]
        assert np.diff(e).max() <= 1e-6 * max(1.0, np.abs(e).max()), f"energy grew in episode {ep}"
    assert (gt["contact"] & CONTACT_WALL).any()


def drop_on_left_flipper(regime, trigger_frame=None):
    sim = PinballSim(regime, seed=0)
    g = sim.table.left
    x = g.pivot[0] + 0.6 * g.length * math.cos(math.radians(g.idle_deg))
    place(sim, x, g.pivot[1] - 80, 0.0, 300.0)
    infos = [sim.step(left=(k == trigger_frame)) for k in range(40)]
    return sim, infos, x


def test_binary_gate_ignores_the_ball_when_not_triggered():
    sim, infos, _ = drop_on_left_flipper("binary")
    gt = sim.ground_truth()
    first = gt[gt["episode"] == 0]
    assert not (first["contact"] & CONTACT_LEFT).any()
    assert sim.episodes and sim.episodes[0].end == "drain"  # it fell through the flipper area


def test_solid_flipper_deflects_the_ball_when_not_triggered():
    sim, infos, x = drop_on_left_flipper("solid")
    gt = sim.ground_truth()
    assert (gt["contact"] & CONTACT_LEFT).any()
    assert not sim.episodes  # still in play after 40 frames
    assert sim.stats.bounces >= 1 and sim.stats.hits == 0


def _frame_of_contact(regime):
    sim, _, _ = drop_on_left_flipper("solid")
    gt = sim.ground_truth()
    t = gt["t_ms"][np.flatnonzero(gt["contact"] & CONTACT_LEFT)[0]]
    return int(t / 1000 * 60)


@pytest.mark.parametrize("regime", ["binary", "solid"])
def test_triggered_flipper_strikes_the_ball_up(regime):
    k = _frame_of_contact(regime)
    sim, infos, _ = drop_on_left_flipper(regime, trigger_frame=k - (1 if regime == "solid" else 0))
    assert any(i.hit_left for i in infos)
    gt = sim.ground_truth()
    assert (gt["contact"] & CONTACT_HIT).any()
    after = gt[np.flatnonzero(gt["contact"] & CONTACT_HIT)[-1] + 1:][:5]
    assert (after["vy"] < -200).all()  # sent back up the table
    sim2, infos2, _ = drop_on_left_flipper(regime, trigger_frame=0)  # far too early: a miss
    if regime == "binary":
        assert sim2.episodes[0].misses == 1 and sim2.episodes[0].hits == 0


@pytest.mark.parametrize("regime,cooldown", [("solid", 10), ("binary", 10), ("binary", 1)])
def test_cooldown_is_honoured(regime, cooldown):
    sim = PinballSim(regime, seed=0, cooldown_frames=cooldown if regime == "binary" else None)
    for _ in range(50):
        sim.step(left=True, right=True)
    expected = math.ceil(50 / cooldown)
    assert sim.stats.actions + sum(e.actions for e in sim.episodes) == 2 * expected
    assert sim.stats.rejected + sum(e.rejected for e in sim.episodes) == 2 * (50 - expected)


def test_same_seed_same_game_and_new_ball_per_episode():
    def run(seed):
        sim = PinballSim("solid", seed=seed)
        rng = np.random.default_rng(9)
        for _ in range(1200):
            sim.step(bool(rng.random() < 0.05), bool(rng.random() < 0.05))
        return sim

    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a.ground_truth(), b.ground_truth())
    assert not np.array_equal(a.ground_truth()[:100], c.ground_truth()[:100])
    m = a.metrics()
    assert m["episodes"] == len(a.episodes) and m["actions"] > 0
    assert m["hits"] + m["misses"] <= m["actions"]
    assert a.ground_truth()["speed"].max() <= 1000.0 + 1e-9


def test_the_scene_of_the_recent_past_is_the_logged_ground_truths():
    """Without the ground truth logged, ``scene(t)`` still looks back over the last ``GT_KEPT`` physics
    sub-steps (the display's refresh times lie there) and gives what the full log gives; further back it
    gives the oldest kept row."""
    from sim.pinball import GT_KEPT

    full, kept = PinballSim("binary", seed=2), PinballSim("binary", seed=2, log_ground_truth=False)
    for k in range(40):
        full.step(left=k % 9 == 0)
        kept.step(left=k % 9 == 0)
    gt = full.ground_truth()
    assert len(gt) > 2 * GT_KEPT
    recent = gt["t_ms"][-GT_KEPT:] / 1000.0
    for t in list(recent[::7]) + [float(recent[-1]) + 1e-4]:
        assert kept.scene(float(t)) == full.scene(float(t))
    oldest = float(recent[0])
    assert kept.scene(oldest - 0.05).ball == full.scene(oldest).ball != full.scene(oldest - 0.05).ball
    assert len(kept.ground_truth()) == GT_KEPT
