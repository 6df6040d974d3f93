"""Display + event camera: the v2e pixel model, display jumps, AECP, and the
sP network driven by the camera's events."""

import numpy as np
import pytest

from sim.camera import EventCamera, lin_log
from sim.display import Display
from experiments.frames import bursts, connected_clusters, display_clusters, pseudo_frame
from sim.minimal import MinimalSim
from events.packaging import AECP, CTI, delivered, package
from sim.pipeline import record


def step_response(params="evk4", lo=0.1, hi=1.0, seed=0, **kw):
    cam = EventCamera(params, shape=(8, 8), seed=seed, **kw)
    cam.set_frame(np.full((8, 8), lo), 0.0)
    cam.advance(0.010)
    cam.set_frame(np.full((8, 8), hi), 0.010)
    return cam, cam.advance(0.050)


def test_ideal_pixel_counts_log_contrast_steps():
    cam, ev = step_response("ideal")
    contrast = float(lin_log(255.0) - lin_log(25.5))
    per_pixel = np.bincount(ev["y"].astype(int) * 8 + ev["x"], minlength=64)
    assert (ev["p"] == 1).all() and (ev["t"] == 10_000).all()  # no low-pass: all at the step
    assert np.all(np.abs(per_pixel - contrast / 0.25) <= 1.0)


def test_low_pass_and_refractory_shape_event_timing():
    _, fast = step_response("evk4", cutoff_hz=1000.0, refractory_s=0.0, shot_noise_hz=0.0, leak_rate_hz=0.0)
    _, slow = step_response("evk4", cutoff_hz=100.0, refractory_s=0.0, shot_noise_hz=0.0, leak_rate_hz=0.0)
    assert np.median(fast["t"]) > 10_000 + 100 and np.median(slow["t"]) > np.median(fast["t"]) + 500
    _, refr = step_response("evk4", cutoff_hz=1000.0, refractory_s=1e-3, shot_noise_hz=0.0, leak_rate_hz=0.0)
    for pix in np.unique(refr["y"].astype(int) * 8 + refr["x"]):
        t = np.sort(refr["t"][(refr["y"].astype(int) * 8 + refr["x"]) == pix])
        assert np.diff(t).min() >= 1000 - 1  # us
    # the OFF step back is slower: darker pixels have a longer time constant (v2e)
    cam, _ = step_response("evk4", shot_noise_hz=0.0, leak_rate_hz=0.0)
    cam.set_frame(np.full((8, 8), 0.1), 0.050)
    off = cam.advance(0.100)
    assert (off["p"] == 0).all() and np.median(off["t"]) - 50_000 > np.median(_["t"]) - 10_000


def test_static_scene_gives_only_leak_and_shot_noise():
    cam = EventCamera("davis346", shape=(64, 64), seed=1)
    cam.set_frame(np.full((64, 64), 0.3), 0.0)
    ev = np.concatenate([cam.advance(k * 0.1) for k in range(1, 51)])  # 5 s
    p = cam.params
    expected = 64 * 64 * 5.0 * (p.leak_rate_hz + p.shot_noise_hz)
    assert 0.7 * expected < len(ev) < 1.3 * expected


def test_same_seed_identical_events():
    def run(seed):
        return record(MinimalSim("line", 135.0, speed=700.0, duration_s=0.3), 0.3,
                      camera=EventCamera("evk4", seed=seed))[0]

    a, b, c = run(5), run(5), run(6)
    assert len(a) > 1000 and np.array_equal(a, b)
    assert not (len(a) == len(c) and np.array_equal(a, c))
    assert a["x"].max() < 128 and a["y"].max() < 128 and a["x"].min() >= 0


@pytest.fixture(scope="module")
def fast_ball():
    """A 1000 px/s ball crossing the ROI, on a 60 Hz and on an ideal display."""
    out = {}
    for name, disp in (("60", Display(60.0)), ("ideal", Display(None))):
        ev, _ = record(MinimalSim("line", 0.0, speed=1000.0, duration_s=0.5), 0.5, disp)
        out[name] = ev[ev["p"] == 1]
    return out


def test_60hz_display_jumps_give_separate_clusters(fast_ball):
    """CTI (20 ms) pseudo-frames at 1000 px/s: on a 60 Hz display many hold two
    ball positions, one display jump (1000/60 px = 8.3 ROI px) apart; on an
    ideal display every package is one continuous streak."""
    cti = package(fast_ball["60"], CTI(20.0, True))[2:-2]
    n = [display_clusters(p.events) for p in cti]
    assert np.mean(np.array(n) >= 2) >= 0.3
    shifts = []
    for p in cti:
        bs = [b for b in bursts(p.events) if len(b) > 100]
        shifts += list(np.diff([b["x"].mean() for b in bs]))
    assert len(shifts) >= 4 and abs(np.median(shifts) - 1000 / 60 / 2) < 2.0
    ideal = package(fast_ball["ideal"], CTI(20.0, True))[2:-2]
    assert all(display_clusters(p.events) == 1 for p in ideal)


def test_aecp_packages_are_compact_and_short_at_high_speed(fast_ball):
    aecp = package(fast_ball["60"], AECP(500, 16.7))[2:-2]
    cti = package(fast_ball["60"], CTI(20.0, True))[2:-2]

    def dominance(p):  # share of a package's events at its main ball position
        return max(len(b) for b in bursts(p.events)) / len(p)

    assert np.mean([p.duration_ms for p in aecp]) < 12.0
    assert np.mean([dominance(p) for p in aecp]) >= 0.8
    assert np.mean([dominance(p) for p in aecp]) > np.mean([dominance(p) for p in cti])
    # the 200 events shown of an AECP package form one blob
    assert np.mean([connected_clusters(pseudo_frame(p.events, n_show=200), min_size=10) == 1 for p in aecp]) >= 0.8


def test_camera_events_drive_the_sp_network_to_the_true_direction():
    """Minimal sim, 500 px/s, 8 directions -> 60 Hz display -> EVK4 -> AECP positive
    events (delivered when each package closes) -> reference simulator."""
    from pinball_model import DIRECTIONS, PINBALL_YAML
    from pinball_model.decode import winning_direction
    from snn_compile import compile
    from snn_graph import load

    prog = compile(load(PINBALL_YAML), "reference")
    right = 0
    for angle in DIRECTIONS:
        ev, _ = record(MinimalSim("line", angle, speed=500.0, duration_s=0.5), 0.5)
        rec = prog.run(delivered(package(ev, AECP(500, 16.7)), "release"), 520.0)
        right += winning_direction(rec) == angle
    assert right >= 7
