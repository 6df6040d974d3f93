"""Strike policy geometry (closed_loop.policy): prediction, regions, size scaling, triggering."""

import math

import pytest

from closed_loop.policy import (BallState, Capsule, StrikePolicy, Triangle, parse_size, size_factor, strike_region,
                        swept_triangle)
from sim.table import pinballsim_table

TABLE = pinballsim_table()
R = TABLE.ball_radius


def test_size_parsing_and_factor():
    assert parse_size("s5") == parse_size(5) == parse_size("5") == 5
    assert size_factor(5) == 1.0
    assert size_factor(1) == pytest.approx(0.5) and size_factor(9) == pytest.approx(2.0)
    f = [size_factor(k) for k in range(1, 10)]
    assert all(a < b for a, b in zip(f, f[1:]))
    for bad in ("s0", "s10", 0, "x", 3.5):
        with pytest.raises(ValueError):
            parse_size(bad)


def test_state_conventions_and_prediction():
    up = BallState(100.0, 400.0, 600.0, 90.0)  # 90 deg = up = towards -y
    assert up.vx == pytest.approx(0.0, abs=1e-9) and up.vy == pytest.approx(-600.0)
    x, y = up.predict(0.0217)
    assert x == pytest.approx(100.0) and y == pytest.approx(400.0 - 600.0 * 0.0217)
    s = BallState.from_velocity(10.0, 20.0, 300.0, 400.0)  # moving right and down
    assert s.v == pytest.approx(500.0) and s.phi_deg == pytest.approx(360.0 - math.degrees(math.atan2(4, 3)))
    assert (s.vx, s.vy) == (pytest.approx(300.0), pytest.approx(400.0))


def test_gate_region_is_one_ball_radius_around_the_raised_flipper():
    g = TABLE.left
    reg = strike_region(g, "binary", R)
    assert isinstance(reg, Capsule)
    px, py = g.pivot
    tip = (px + g.length, py)  # raised left flipper is horizontal
    assert reg.b == pytest.approx(tip)
    mid = (px + g.length / 2, py)
    assert reg.contains(mid[0], mid[1] - (R + g.radius) + 0.1)  # touching from above
    assert not reg.contains(mid[0], mid[1] - (R + g.radius) - 0.5)
    assert not reg.contains(128.0, 300.0)
    left, right = StrikePolicy("binary", table=TABLE).regions
    # mirror symmetry about the table's centre line
    assert right.contains(TABLE.width - mid[0], mid[1] - R) and left.contains(mid[0], mid[1] - R)
    assert not right.contains(mid[0], mid[1] - R)


def test_ball_heading_into_the_region_strikes_heading_away_does_not():
    g = TABLE.left
    target = (g.pivot[0] + g.length / 2, g.pivot[1] - 5.0)  # inside the gate region
    start = (target[0], target[1] - 30.0)  # 30 px above it, outside
    assert not StrikePolicy("binary", table=TABLE).regions[0].contains(*start)
    dt = 0.0167 + 0.005
    v = 30.0 / dt
    pol = StrikePolicy("binary", table=TABLE)
    assert pol.act(BallState(*start, v, 270.0), 0.0167) == (True, False)  # 270 deg = down
    pol = StrikePolicy("binary", table=TABLE)
    assert pol.act(BallState(*start, v, 90.0), 0.0167) == (False, False)  # up: away
    # a slow ball heading in does not reach it within the horizon
    pol = StrikePolicy("binary", table=TABLE)
    assert pol.act(BallState(*start, v / 4, 270.0), 0.0167) == (False, False)


def test_trigger_on_entry_only_and_rearm():
    g = TABLE.right
    inside = (g.pivot[0] - g.length / 2, g.pivot[1] - 5.0)
    still = BallState(*inside, 0.0, 0.0)
    pol = StrikePolicy("binary", table=TABLE)
    assert pol.act(still, 0.0167) == (False, True)
    assert pol.act(still, 0.0167) == (False, False)  # still inside: no second trigger
    assert pol.act(None, 0.0167) == (False, False)  # ball lost: re-armed
    assert pol.act(still, 0.0167) == (False, True)
    every = StrikePolicy("binary", table=TABLE, trigger="inside")
    assert every.act(still, 0.0167) == every.act(still, 0.0167) == (False, True)


def test_horizon_is_package_plus_latency():
    pol = StrikePolicy("binary", table=TABLE, latency_s=0.005)
    assert pol.horizon(0.0167) == pytest.approx(0.0217)
    s = BallState(50.0, 300.0, 1000.0, 0.0)
    pol.act(s, 0.0167)
    assert pol.last_prediction == (pytest.approx(50.0 + 21.7), pytest.approx(300.0))
    pol.act(s, 0.0167, horizon_s=0.01)
    assert pol.last_prediction[0] == pytest.approx(60.0)


def test_solid_triangle_membership():
    g = TABLE.left
    tri = swept_triangle(g)
    px, py = g.pivot
    assert tri.a == pytest.approx((px, py))
    assert tri.b == pytest.approx((px + g.length * math.cos(math.radians(45)), py + g.length * math.sin(math.radians(45))))
    assert tri.c == pytest.approx((px + g.length, py))
    assert tri.contains(*tri.centre)
    assert tri.contains(px + 30.0, py + 10.0)  # between rest (45 deg down) and raised (horizontal)
    assert not tri.contains(px + 10.0, py + 30.0)  # below the resting flipper
    assert not tri.contains(px + 30.0, py - 5.0)  # above the raised flipper
    reg = strike_region(g, "solid", R, 5)
    assert isinstance(reg, Triangle) and reg.area == pytest.approx(tri.area)


def test_size_scaling_is_monotone():
    for regime in ("binary", "solid"):
        regs = [strike_region(TABLE.left, regime, R, k) for k in range(1, 10)]
        areas = [r.area for r in regs]
        assert all(a < b for a, b in zip(areas, areas[1:])), regime
        grid = [(x, y) for x in range(0, 140, 2) for y in range(360, 480, 2)]
        counts = [sum(r.contains(x, y) for x, y in grid) for r in regs]
        assert all(a < b for a, b in zip(counts, counts[1:])), (regime, counts)
        # nested: every point of a smaller region is in the larger ones
        for small, big in zip(regs, regs[1:]):
            assert all(big.contains(x, y) for x, y in grid if small.contains(x, y)), regime
    tri = swept_triangle(TABLE.left)
    assert tri.scaled(2.0).area == pytest.approx(4.0 * tri.area)


def test_bad_arguments():
    with pytest.raises(ValueError):
        StrikePolicy("rubber", table=TABLE)
    with pytest.raises(ValueError):
        StrikePolicy("binary", table=TABLE, trigger="sometimes")
    with pytest.raises(ValueError):
        StrikePolicy("binary", table=TABLE, latency_s=-1)
