"""The ``upstream`` table preset: the authors' game (PinBallSimulator), the paper's table.

Geometry and rules are checked against the constants of the upstream game
(``sim.table.UPSTREAM``): the flat floor either side of the 128 px centre
gap, the drain through it, the x55.5 hit boost capped at 1000 px/s, the
bumpers' 1.2x return, the launch and the relaunch of a ball at rest.
"""

from __future__ import annotations

import math

import pytest

from sim.physics import closest_point
from sim.pinball import PinballSim
from sim.table import TABLES, UPSTREAM, make_table, pinballsim_table, upstream_table


def _place(sim, x, y, vx=0.0, vy=0.0):
    sim.x, sim.y, sim.vx, sim.vy = float(x), float(y), float(vx), float(vy)


def test_upstream_geometry_is_the_authors_game():
    t = upstream_table()
    assert t.name == "upstream" and t.width == 256 and t.ball_radius == 15.0
    yf = 406 - 406 // 5
    assert yf == 325 and t.left.pivot == (64.0, 325.0) and t.right.pivot == (192.0, 325.0)
    assert t.right.pivot[0] - t.left.pivot[0] == 128  # the centre gap
    floor = [w for w in t.walls if w[1] == w[3] == yf]
    assert sorted(floor) == [(0.0, 325.0, 64.0, 325.0), (192.0, 325.0, 256.0, 325.0)]
    length = 256 // 4 - (5 * 15) // 4  # 46
    assert t.left.length == pytest.approx(1.1 * length)  # the upstream hit box
    assert t.drain_y == pytest.approx(yf + length - 15)
    x0, y0, s = t.fov  # the camera sees both flippers and the drain line
    assert (x0, s) == (0.0, 256.0) and y0 + s == pytest.approx(yf + length)
    assert t.hit_boost == UPSTREAM["hit_boost"] == 55.5
    assert [b.gain for b in t.bumpers] == [1.2] * 3 and len(t.leds) == 10
    assert set(TABLES) == {"upstream", "pinballsim"} and make_table("upstream") == t
    with pytest.raises(ValueError, match="unknown table 'flat'.*upstream, pinballsim"):
        make_table("flat")


def test_a_ball_drains_through_the_gap_and_bounces_on_the_floor():
    sim = PinballSim("binary", seed=0, table="upstream")
    _place(sim, 128.0, 250.0)  # above the gap, no flipper raised: falls through
    ends = []
    for _ in range(120):
        info = sim.step()
        if info.drained:
            ends = [e.end for e in sim.episodes]
            break
    assert ends == ["drain"]

    sim = PinballSim("binary", seed=0, table="upstream")
    _place(sim, 30.0, 250.0)  # above the floor left of the gap
    lowest = 0.0
    for _ in range(240):
        sim.step()
        lowest = max(lowest, sim.y)
    assert not sim.episodes  # still the first ball
    assert lowest <= 325.0 - 15.0 + 0.5  # it rests on the floor, never below it

    old = PinballSim("binary", seed=0, table="pinballsim")  # our own table: nothing stops it at y 325
    _place(old, 30.0, 250.0)
    for _ in range(60):
        old.step()
    assert old.y > 340.0 or old.episodes


def _struck(table: str, offset: float):
    """A ball falling at 300 px/s onto the left flipper ``offset`` px from its pivot,
    the flipper triggered in each frame in turn until one hits; state after the hit."""
    for k in range(40):
        sim = PinballSim("binary", seed=0, table=table)
        g = sim.table.left
        _place(sim, g.pivot[0] + offset, g.pivot[1] - 80.0, 0.0, 300.0)
        for f in range(60):
            info = sim.step(left=(f == k))
            if info.hit_left:
                q = closest_point(sim.x, sim.y, g.capsule(g.active_deg))
                return sim, math.hypot(sim.vx, sim.vy), math.hypot(sim.x - q[0], sim.y - q[1])
            if info.drained:
                break
    raise AssertionError(f"no trigger frame hits the ball on {table}")


def test_a_struck_ball_leaves_at_the_speed_cap():
    # near the pivot the flipper's own surface is slow: only the boost makes the ball fast
    sim, speed, clear = _struck("upstream", 6.0)
    assert speed > 0.99 * sim.physics.max_speed and sim.vy < 0
    assert clear >= sim.table.ball_radius + 0.9 * UPSTREAM["hit_clearance"]  # moved 20 px clear
    assert sim.stats.hits == 1 and sim.stats.actions == 1 and sim.stats.misses == 0
    _, speed_old, clear_old = _struck("pinballsim", 6.0)
    assert speed_old < 0.6 * sim.physics.max_speed and clear_old < sim.table.ball_radius + 10.0


def test_bumpers_return_more_than_they_receive():
    sim = PinballSim("binary", seed=0, table="upstream")
    b = sim.table.bumpers[0]
    _place(sim, b.x, b.y + b.radius + 15.0 + 30.0, 0.0, -400.0)  # straight up into the centre bumper
    before = 400.0
    for _ in range(10):
        if sim.vy < 0:
            before = math.hypot(sim.vx, sim.vy)
        sim.step()
        if sim.vy > 0:
            break
    assert sim.vy > 0 and math.hypot(sim.vx, sim.vy) > 1.15 * before  # x1.2, less a frame of gravity


def test_launch_and_relaunch_follow_the_upstream_rules():
    sim = PinballSim("binary", seed=3, table="upstream")
    seen = set()
    for _ in range(40):
        sim._new_ball()
        assert (sim.x, sim.y) == (128.0, 203.0)
        assert sim.vx % 60.0 == 0 and sim.vy % 60.0 == 0 and 180 <= sim.vx <= 600 and 180 <= sim.vy <= 600
        seen.add((sim.vx, sim.vy))
    assert len(seen) > 10  # drawn, not fixed
    sim = PinballSim("binary", seed=3, table="upstream")
    _place(sim, 30.0, 325.0 - 15.0)  # at rest on the floor
    sim.step()
    assert sim.stats.relaunches == 1 and not sim.episodes and (sim.x, sim.y) == (128.0, 203.0)
    assert PinballSim("binary", table=pinballsim_table()).table.relaunch_below is None
