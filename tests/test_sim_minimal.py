"""Minimal PinballSim: the paper's speed profile, 8 directions and circles."""

import math

import numpy as np
import pytest

from pinball_model import DIRECTIONS
from sim.minimal import MinimalSim, SpeedProfile


def test_speed_profile_is_the_papers():
    p = SpeedProfile()
    v = p.speeds
    assert p.duration_s == len(v) == 60
    assert list(v[:21]) == [0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000, 900, 800, 700, 600, 500, 400,
                            300, 200, 100, 0]
    assert np.array_equal(v[:20], v[20:40]) and np.array_equal(v[:20], v[40:])


@pytest.mark.parametrize("angle", list(DIRECTIONS))
def test_ground_truth_follows_profile_and_direction(angle):
    sim = MinimalSim("line", angle)
    gt = sim.ground_truth(0.0, 20.0)
    t = gt["t_ms"] / 1000.0
    held = SpeedProfile().speed_at(t)
    assert np.allclose(gt["speed"], held)
    # the logged positions move at the logged velocity (away from the wrap-around jumps)
    dx, dy = np.diff(gt["x"]), np.diff(gt["y"])
    step = np.hypot(dx, dy)
    ok = step < 5.0
    dt = np.diff(t)
    assert np.allclose(step[ok] / dt[ok], gt["speed"][:-1][ok], atol=1e-6 * 1000)
    moving = ok & (gt["speed"][:-1] > 0)
    ux, uy = DIRECTIONS[angle]
    n = math.hypot(ux, uy)
    assert np.allclose(dx[moving] / step[moving], ux / n) and np.allclose(dy[moving] / step[moving], uy / n)
    assert np.allclose(gt["vx"][1:][moving] / gt["speed"][1:][moving], ux / n)


def test_ball_wraps_fully_outside_the_field():
    sim = MinimalSim("line", 45.0, speed=1000.0, duration_s=2.0)
    gt = sim.ground_truth()
    jumps = np.flatnonzero(np.hypot(np.diff(gt["x"]), np.diff(gt["y"])) > 5.0)
    assert len(jumps) >= 2
    r = sim.ball_radius
    for j in jumps:
        for k in (j, j + 1):
            x, y = gt["x"][k], gt["y"][k]
            nx, ny = min(max(x, 0.0), sim.field), min(max(y, 0.0), sim.field)
            assert np.hypot(x - nx, y - ny) >= r  # it leaves and re-enters out of sight


@pytest.mark.parametrize("rotation,sign", [("ccw", 1.0), ("cw", -1.0)])
def test_circles_turn_the_right_way(rotation, sign):
    sim = MinimalSim("circle", rotation=rotation, speed=400.0, duration_s=3.0)
    gt = sim.ground_truth()
    # paper convention: angles grow counter-clockwise on screen (90 deg = up = -y)
    phi = np.unwrap(np.arctan2(-(gt["vy"]), gt["vx"]))
    assert np.sign(phi[-1] - phi[0]) == sign
    assert abs(phi[-1] - phi[0]) > 2 * math.pi  # more than a full turn of motion direction
    rad = np.hypot(gt["x"] - 128, gt["y"] - 128)
    assert np.allclose(rad, 80.0)
    assert gt["y"][50] < 128 if rotation == "ccw" else gt["y"][50] > 128  # from the right: up for ccw
