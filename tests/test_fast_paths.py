"""The compiled fast paths of the world and of a program's step (issue 14) against what they replace:
the camera's pixel pass against the closed form of one pixel and across resumed buffers, the radix
sorts against numpy's stable sort and unique, the numba drawing against the coverage formula, the spike keys
of a source against the numpy path, and the engine's split of spikes by population."""

import math

import numpy as np
import pytest

import sim.camera as camera
import snn_graph.program as program
from backends.torch.engine import split_by_population
from sim.camera import EventCamera, lin_log
from sim.minimal import MinimalSim
from sim.pipeline import record
from sim.render import draw_capsule, draw_disc
from snn_graph import Population, SpikeSource, make_events
from snn_graph.radix import sorted_unique, stable_order


def test_one_pixel_crossings_follow_the_closed_form_with_refractory_pushback():
    tau_s, refr, theta = None, 2e-3, 0.25
    cam = EventCamera("evk4", shape=(1, 1), seed=0, sigma_thres=0.0, shot_noise_hz=0.0, leak_rate_hz=0.0,
                      refractory_s=refr, cutoff_hz=300.0)
    cam.set_frame(np.full((1, 1), 0.1), 0.0)
    cam.advance(0.01)
    m0, l0 = float(cam.M[0]), float(cam.L[0])
    cam.set_frame(np.full((1, 1), 1.0), 0.01)
    ev = np.concatenate([cam.advance(0.01 + 0.004 * (k + 1)) for k in range(10)])  # split across calls
    y = float(lin_log(255.0))
    tau_s = 1.0 / (2.0 * math.pi * 300.0) / min((255.0 + 20.0) / 275.0, 1.0)
    want, prev = [], -1.0
    for k in range(1, int((y - m0) / theta) + 1):
        level = m0 + k * theta
        t = 0.01 + (tau_s * math.log((l0 - y) / (level - y)) if level > l0 else 0.0)
        prev = max(t, prev + refr) if prev >= 0 else t
        want.append(prev)
    assert (ev["p"] == 1).all() and len(ev) == len(want) >= 8
    np.testing.assert_allclose(ev["t"], np.round(np.array(want) * 1e6), atol=1)
    assert np.diff(ev["t"]).min() >= refr * 1e6 - 1  # the refractory period pushed the later ones back


def test_pixel_pass_resumes_with_grown_buffers_to_the_same_events():
    def run(shrink):
        cam = EventCamera("davis346", shape=(128, 128), seed=4)
        if shrink:  # buffers too small for one pixel: every call grows them and resumes
            cam._ev_pix, cam._ev_t = cam._ev_pix[:, :1].copy(), cam._ev_t[:, :1].copy()
        ev, _ = record(MinimalSim("line", 30, speed=1500, duration_s=0.5), 0.5, camera=cam)
        return ev, cam
    a, _ = run(False)
    b, cam = run(True)
    assert cam._ev_pix.shape[1] > camera._PER_PIXEL and len(a) > 10_000
    assert len(a) == len(b) and (a == b).all()  # the leak drift is applied once, not again on resume


@pytest.mark.parametrize("n, span", [(0, 1), (1, 1), (7, 1), (20, 4), (32, 10_000), (33, 10_000), (500, 300),
                                     (3000, 17_000), (1000, 2 ** 40)])
def test_radix_sorts_are_numpys_stable_sort_and_unique(n, span):
    rng = np.random.default_rng(n)
    keys = rng.integers(0, span, n) + 10 ** 9
    keys[: n // 3] = keys[0] if n else 0  # many ties: stability matters
    assert (stable_order(keys) == np.argsort(keys, kind="stable")).all()
    assert (sorted_unique(keys) == np.unique(keys)).all()


def test_drawn_shapes_follow_the_coverage_formula():
    img = np.zeros((40, 50), np.float32)
    draw_disc(img, 20.3, 17.8, 6.2, 0.8)
    draw_capsule(img, 5.0, 30.0, 41.5, 36.0, 2.5, 0.5)
    yy, xx = np.mgrid[0:40, 0:50] + 0.5
    disc = np.clip(6.2 + 0.5 - np.hypot(xx - 20.3, yy - 17.8), 0, 1) * 0.8
    dx, dy = 36.5, 6.0
    s = np.clip(((xx - 5.0) * dx + (yy - 30.0) * dy) / (dx * dx + dy * dy), 0, 1)
    cov = np.clip(2.5 + 0.5 - np.hypot(xx - 5.0 - s * dx, yy - 30.0 - s * dy), 0, 1)
    want = disc + cov * (0.5 - disc)
    np.testing.assert_allclose(img, want, atol=1e-6)
    draw_disc(img, -50.0, -50.0, 3.0, 1.0)  # off the image: nothing drawn, no error
    np.testing.assert_allclose(img, want, atol=1e-6)


def test_changed_pixels_get_the_log_level_and_time_constant_of_set_frame():
    cam = EventCamera("evk4", shape=(4, 4), seed=0)
    cam.set_frame(np.full((4, 4), 0.1, np.float32), 0.0)
    cam.advance(0.001)
    img = np.linspace(0.0, 1.0, 16, dtype=np.float32).reshape(4, 4)
    cam.set_frame(img, 0.001)
    dn = np.clip(img.ravel(), 0.0, None) * 255.0
    np.testing.assert_array_equal(cam.Y, lin_log(dn))
    np.testing.assert_array_equal(cam.tau, 1.0 / (2.0 * math.pi * 300.0) / np.clip((dn + 20.0) / 275.0, 1e-3, 1.0))


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8])
@pytest.mark.parametrize("first", [True, False])
def test_set_frame_levels_are_the_clipped_luminance_of_any_image_in_its_precision(dtype, first):
    """``dn = clip(img, 0, None) * white``, as numpy computes it on the image (float32 stays float32, an
    integer image becomes float64), then v2e's log level and time constant; negative light is dark, NaN stays
    NaN. On the first image every pixel is set; on a later one the changed ones are."""
    cam = EventCamera("evk4", shape=(4, 4), seed=0, white_dn=200.0)
    if not first:
        cam.set_frame(np.full((4, 4), 0.3, np.float32), 0.0)
        cam.advance(0.001)
    if dtype is np.uint8:
        img = np.arange(16, dtype=np.uint8).reshape(4, 4) % 3
    else:
        img = np.linspace(-0.5, 1.2, 16).astype(dtype).reshape(4, 4)
        img[3, 3] = np.nan
    cam.set_frame(img, 0.001 if not first else 0.0)
    dn = np.clip(img.ravel(), 0.0, None) * 200.0
    assert dn.dtype == (np.float64 if dtype is np.uint8 else dtype)
    np.testing.assert_array_equal(cam.Y, lin_log(dn))
    np.testing.assert_array_equal(cam.tau, 1.0 / (2.0 * math.pi * 300.0) / np.clip((dn + 20.0) / 275.0, 1e-3, 1.0))


def test_shot_noise_events_reset_their_pixels_memorised_level():
    """A shot-noise event moves its pixel's memorised level M by its threshold: up for ON, down for OFF.
    On a still image with no leak, one call's events are all shot noise."""
    cam = EventCamera("evk4", shape=(16, 16), seed=3, shot_noise_hz=20.0, leak_rate_hz=0.0)
    cam.set_frame(np.full((16, 16), 0.4), 0.0)
    m0 = cam.M.copy()
    ev = cam.advance(0.01)
    assert 20 < len(ev) < 200 and 0 < (ev["p"] == 1).sum() < len(ev)
    pix = ev["y"].astype(np.int64) * 16 + ev["x"]
    want = m0.copy()
    np.add.at(want, pix, np.where(ev["p"] == 1, cam.theta_on[pix], -cam.theta_off[pix]))
    np.testing.assert_allclose(cam.M, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("polarity, shape", [("both", (128, 128)), ("both", (100,)), ("positive", (64, 64)),
                                             ("negative", (64, 64)), ("channels", (2, 32, 32))])
@pytest.mark.parametrize("dt", [1.0, 0.1, 0.3])
def test_compiled_spike_keys_match_the_numpy_path(monkeypatch, polarity, shape, dt):
    rng = np.random.default_rng(1)
    pop = Population("in", shape, SpikeSource(polarity=polarity))
    h, w = (1, shape[0]) if len(shape) == 1 else shape[-2:]
    ev = make_events(rng.integers(0, w, 4000), rng.integers(0, h, 4000), rng.integers(0, 30_000, 4000),
                     rng.integers(0, 2, 4000))
    fast = program.source_spikes(ev, pop, dt)
    monkeypatch.setattr(program, "_spike_keys", None)
    slow = program.source_spikes(ev, pop, dt)
    assert len(fast[0]) > 1000
    for a, b in zip(fast, slow):
        assert a.dtype == b.dtype and (a == b).all()


@pytest.mark.parametrize("order", ["in time", "reversed", "one event late"])
@pytest.mark.parametrize("n_events", [400, 4000, 200_000])
def test_compiled_spike_keys_match_numpy_in_and_out_of_time_order(monkeypatch, order, n_events):
    """The compiled pass deduplicates events in time order as they come and orders each step on its own
    (by sorting a sparse step, by marks for a dense one); out of time order it sorts every key. Each way
    gives numpy's sorted unique (step, neuron) pairs."""
    rng = np.random.default_rng(n_events)
    pop = Population("in", (64, 64), SpikeSource(polarity="positive"))
    ev = make_events(rng.integers(0, 64, n_events), rng.integers(0, 64, n_events),
                     rng.integers(0, 50_000, n_events), rng.integers(0, 2, n_events))
    if order == "reversed":
        ev = ev[::-1].copy()
    elif order == "one event late":
        k = n_events // 2
        ev[[k, k + n_events // 4]] = ev[[k + n_events // 4, k]]
    fast = program.source_spikes(ev, pop, 1.0)
    monkeypatch.setattr(program, "_spike_keys", None)
    slow = program.source_spikes(ev, pop, 1.0)
    assert len(fast[0]) > n_events // 4
    for a, b in zip(fast, slow):
        assert a.dtype == b.dtype and (a == b).all()


def test_an_event_outside_the_source_is_named_by_both_paths(monkeypatch):
    pop = Population("in", (16, 16), SpikeSource())
    ev = make_events([1, 3, 40], [2, 2, 3], [0, 5, 9], [1, 0, 1])
    with pytest.raises(program.InputError, match=r"event 2 at \(x=40, y=3\) lies outside population 'in'"):
        program.source_spikes(ev, pop, 1.0)
    monkeypatch.setattr(program, "_spike_keys", None)
    with pytest.raises(program.InputError, match=r"event 2 at \(x=40, y=3\) lies outside population 'in'"):
        program.source_spikes(ev, pop, 1.0)


def test_a_negative_timestamp_is_refused_by_both_paths(monkeypatch):
    pop = Population("in", (16, 16), SpikeSource(polarity="positive"))
    ev = make_events([1, 3, 4], [2, 2, 3], [0, 5, 9], [1, 0, 1])
    ev["t"][1] = -5  # on an event the polarity drops: still refused, as check_events refuses it
    for keys in (program._spike_keys, None):
        monkeypatch.setattr(program, "_spike_keys", keys)
        with pytest.raises(program.InputError, match="negative timestamps"):
            program.source_spikes(ev, pop, 1.0)


def test_split_by_population_keeps_each_populations_order():
    rng = np.random.default_rng(2)
    pop_off = np.array([0, 10, 10, 35, 60])  # an empty population among them
    times = np.sort(rng.integers(0, 50, 400))
    gidx = rng.integers(0, 60, 400)
    order = np.lexsort((gidx, times))
    times, gidx = times[order], gidx[order]
    t, i, cuts = split_by_population(times, gidx, np.repeat(np.arange(4), np.diff(pop_off)), pop_off,
                                     np.empty(450, np.int64), np.empty(450, np.int64))
    for k in range(4):
        sel = (gidx >= pop_off[k]) & (gidx < pop_off[k + 1])
        assert (t[cuts[k]:cuts[k + 1]] == times[sel]).all()
        assert (i[cuts[k]:cuts[k + 1]] == gidx[sel] - pop_off[k]).all()
    assert cuts[-1] == 400 and cuts[2] == cuts[1]


@pytest.mark.parametrize("seed", range(4))
def test_densest_cluster_is_the_neighbour_count_argmax(seed):
    from pinball_model.decode import _densest_cluster

    rng = np.random.default_rng(seed)
    ox = np.concatenate([rng.integers(20, 26, 40), rng.integers(0, 64, 30)]).astype(np.float64)
    oy = np.concatenate([rng.integers(30, 36, 40), rng.integers(0, 64, 30)]).astype(np.float64)
    near = (ox[:, None] - ox[None, :]) ** 2 + (oy[:, None] - oy[None, :]) ** 2 <= 25.0
    want = near[int(np.argmax(near.sum(axis=1)))]
    got = _densest_cluster(ox, oy, 25.0)
    assert (got == want).all() and got[:40].mean() > 0.9 and got[40:].mean() < 0.5


@pytest.mark.parametrize("dt", [1.0, 0.1, 0.3])
def test_compiled_retime_matches_the_numpy_path(monkeypatch, dt):
    from closed_loop import loop

    rng = np.random.default_rng(4)
    for _ in range(40):
        n = int(rng.integers(1, 600))
        ts = int(rng.integers(0, 10**9))
        te = ts + int(rng.integers(0, 40_000))
        ev = make_events(rng.integers(0, 128, n), rng.integers(0, 128, n), np.sort(rng.integers(ts, te + 1, n)),
                         rng.integers(0, 2, n))
        step0, d = int(rng.integers(0, 10**6)), int(rng.integers(1, 30))
        fast = loop.retime(ev, ts, te, step0, d, dt)
        with monkeypatch.context() as m:
            m.setattr(loop, "_retimed", None)
            slow = loop.retime(ev, ts, te, step0, d, dt)
        assert fast.dtype == slow.dtype and (fast == slow).all()
        lo = step0 * dt * 1000.0
        assert (fast["t"] >= np.floor(lo)).all() and (fast["t"] <= lo + d * dt * 1000.0 - 1).all()


def test_events_the_polarity_leaves_out_may_lie_off_the_population(monkeypatch):
    """An OFF event outside an ON-only source is not an error (it is left out before its place matters),
    and the compiled pass must not touch memory for it: far-off coordinates among ON events give the
    numpy path's spikes."""
    pop = Population("in", (16, 16), SpikeSource(polarity="positive"))
    ev = make_events([1, 3000, 5, 30000, 2], [2, 2, 3, 30000, 2], [0, 5, 9, 12, 2000], [1, 0, 1, 0, 1])
    fast = program.source_spikes(ev, pop, 1.0)
    monkeypatch.setattr(program, "_spike_keys", None)
    slow = program.source_spikes(ev, pop, 1.0)
    assert fast[0].tolist() == slow[0].tolist() == [0, 0, 2] and fast[1].tolist() == slow[1].tolist() == [33, 53, 34]


@pytest.mark.parametrize("target", ["reference", "torch"])
def test_events_past_the_run_are_left_out_with_a_warning_at_the_callers_line(target):
    """``run`` crops what lies at or after its end, and says so where the user called it (not inside a target)."""
    from backends import compile
    from backends.conformance import every_connector

    g = every_connector()
    ev = make_events([1, 2, 3], [0, 1, 2], [1000, 5000, 9000], [1, 1, 1])
    prog = compile(g, target)
    with pytest.warns(UserWarning, match="1 events at or after 8 ms are outside the run") as w:
        rec = prog.run(ev, 8.0)
    assert w[0].filename == __file__
    assert rec.n_steps == 8
