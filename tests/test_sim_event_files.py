"""Event-camera files: real recordings, round trips, broken files, input fitting."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from events.files import (FORMATS, blob_trajectory, describe, detect_format, fit_to_input, read_event_arrays,
                             read_events, spinning_dot_input, write_events)
from snn_graph import make_events
from snn_graph.errors import InputError
from snn_graph.program import EVENT_DTYPE

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
EVT2 = DATA / "prophesee_gen3_spinning_dot_evt2.raw"
EVT3 = DATA / "prophesee_evk3_street_evt3.raw"
SEA = DATA / "dvs128_sea_surface.npy"


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real recording {path.name} not found in {DATA} (the shared test-data folder is absent)")
    return path


def assert_input_error(exc_info, path, *words):
    """An InputError that names the file, has a fix, and says what went wrong."""
    msg = str(exc_info.value)
    assert str(path) in msg, msg
    assert "Fix:" in msg, msg
    for w in words:
        assert w.lower() in msg.lower(), msg


def assert_valid(ev, size):
    assert ev.dtype == EVENT_DTYPE
    assert (np.diff(ev["t"]) >= 0).all()
    assert ev["x"].min() >= 0 and ev["x"].max() < size[0]
    assert ev["y"].min() >= 0 and ev["y"].max() < size[1]
    assert set(np.unique(ev["p"]).tolist()) == {0, 1}


def sample_events(n=500, size=(64, 48), span_us=20_000, seed=0):
    rng = np.random.default_rng(seed)
    return make_events(rng.integers(0, size[0], n), rng.integers(0, size[1], n),
                       np.sort(rng.integers(1000, 1000 + span_us, n)), rng.integers(0, 2, n))


# ----------------------------------------------------------------------------- real recordings

def test_evt2_spinning_dot_counts_duration_geometry():
    ev = read_events(need(EVT2))
    assert len(ev) == 539_481
    assert_valid(ev, (640, 480))
    assert ev["t"][-1] - ev["t"][0] == 50_000  # µs: the README's 50 ms
    on = (ev["p"] == 1).mean()
    assert 0.55 < on < 0.8  # 367,855 ON: the blob's trailing edge covers more pixels than its leading edge
    info = describe(EVT2)
    assert info.format == "evt2" and info.sensor_size == (640, 480) and info.n_events == len(ev)
    assert info.duration_ms == pytest.approx(50.0)


def test_evt2_matches_expelliarmus_exactly():
    expelliarmus = pytest.importorskip("expelliarmus")
    ours = read_events(need(EVT2))
    ref = expelliarmus.Wizard(encoding="evt2").read(str(EVT2))
    ref = ref[np.argsort(ref["t"], kind="stable")]
    for f in "xytp":
        assert np.array_equal(ours[f], ref[f].astype(ours[f].dtype)), f


def test_spinning_dot_polarity_off_leads_on_trails():
    """A dark blob: pixels it enters darken (OFF), pixels it leaves brighten (ON).
    So OFF events must lie ahead of ON events along the direction of rotation,
    which a reader that swapped polarity (or shuffled time) would fail."""
    ev = read_events(need(EVT2))
    traj = blob_trajectory(ev)
    cx, cy = traj.centre
    leads = []
    for t0 in range(int(ev["t"][0]), int(ev["t"][-1]) - 500, 500):
        w = ev[(ev["t"] >= t0) & (ev["t"] < t0 + 500)]
        on, off = w[w["p"] == 1], w[w["p"] == 0]
        if len(on) < 20 or len(off) < 20:
            continue
        a_on = np.arctan2(-(np.median(on["y"]) - cy), np.median(on["x"]) - cx)
        a_off = np.arctan2(-(np.median(off["y"]) - cy), np.median(off["x"]) - cx)
        leads.append(np.angle(np.exp(1j * (a_off - a_on))) * np.sign(traj.omega_rad_s))
    leads = np.array(leads)
    assert len(leads) > 50
    assert (leads > 0).mean() > 0.9


def test_spinning_dot_circle_is_the_readmes():
    traj = blob_trajectory(read_events(need(EVT2)))
    assert traj.radius == pytest.approx(107, abs=4)  # README: radius about 107 px
    assert traj.rev_per_s == pytest.approx(20, abs=1.5)  # about 20 rev/s
    assert 11_000 < traj.speed_px_s < 15_000  # about 13,000 px/s
    assert traj.fit_rms_px < 3  # the path really is a circle


def evt3_payload(path):
    """The 16-bit words after the header: (type = bits 15..12, value = bits 11..0)."""
    data = path.read_bytes()
    start = data.index(b"% system_ID 48\n") + len(b"% system_ID 48\n")  # the header's last line
    w = np.frombuffer(data[start:], "<u2").astype(np.int64)
    return w >> 12, w & 0xFFF


def evt3_spec_walk(typ, val):
    """Straight from the EVT 3.0 spec, independent of events.files: CD events per word
    (ADDR_X 0x2: one; VECT_12 0x4 / VECT_8 0x5: one per set bit of 12 / 8), ON events
    (polarity bit 11 of ADDR_X, or of the last VECT_BASE_X 0x3), and per word how many
    TIME_HIGH (0x8) changes and TIME_LOW (0x6) back-steps (time below the previous
    TIME_LOW's) came before it."""
    bits12 = np.unpackbits(val.astype(">u2").view(np.uint8)).reshape(-1, 16).sum(1).astype(np.int64)
    bits8 = np.unpackbits((val & 0xFF).astype(np.uint8)[:, None], axis=1).sum(1).astype(np.int64)
    n = np.where(typ == 0x2, 1, 0) + np.where(typ == 0x4, bits12, 0) + np.where(typ == 0x5, bits8, 0)
    last_base = np.maximum.accumulate(np.where(typ == 0x3, np.arange(len(typ)), 0))
    base_p = np.where(typ[last_base] == 0x3, (val[last_base] >> 11) & 1, 0)
    n_vec = np.where(np.isin(typ, (0x4, 0x5)), n, 0)
    n_on = int(np.where(typ == 0x2, (val >> 11) & 1, 0).sum() + (n_vec * base_p).sum())
    steps = np.zeros(len(typ), np.int64)
    th = prev = None
    for k in np.flatnonzero((typ == 0x8) | (typ == 0x6)):
        if typ[k] == 0x8:
            steps[k] = th is not None and val[k] != th
            th = int(val[k])
        else:
            t = (th << 12) | int(val[k])
            steps[k] = prev is not None and t < prev
            prev = t
    return n, n_on, np.cumsum(steps)


def test_evt3_street_duration_is_the_time_high_span():
    """The right duration is 8.8 ms, not 53.9 ms: every event time must lie in the
    span of the file's TIME_HIGH words (bits 23..12 of the 24-bit time base)."""
    ev = read_events(need(EVT3))
    typ, val = evt3_payload(EVT3)
    # the file holds only these word types (no EM 0x1, trigger 0xA, other 0xE), so the spec walk counts all CD events
    assert set(np.unique(typ).tolist()) <= {0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8}
    n, n_on, _ = evt3_spec_walk(typ, val)
    assert len(ev) == n.sum() == 219_596  # the README's count, derived from the payload words
    assert_valid(ev, (1280, 720))
    assert 8.7 < (ev["t"][-1] - ev["t"][0]) / 1000 < 8.9
    th = val[typ == 0x8]
    # TIME_HIGH only ever steps by +1 (no gap, no 24-bit wrap) and takes 3 values (2861..2863 in this file),
    # so the whole file spans less than 3 x 4096 us = 12.3 ms: 53.9 ms cannot be its duration
    assert set(np.diff(th).tolist()) <= {0, 1} and th.max() - th.min() + 1 == 3
    assert ev["t"].min() >= th.min() << 12 and ev["t"].max() < (th.max() + 1) << 12
    assert ev["t"][0] >> 12 == th[0] and ev["t"][-1] >> 12 == th[-1]  # first and last events: first and last bases
    info = describe(EVT3)
    assert info.format == "evt3" and info.sensor_size == (1280, 720)
    assert info.n_events == len(ev) and info.n_on == n_on == (ev["p"] == 1).sum()  # 115,532 ON from the words


def test_evt3_differs_from_expelliarmus_only_by_spurious_4096us_overflows():
    expelliarmus = pytest.importorskip("expelliarmus")
    ours = read_events(need(EVT3))
    ref = expelliarmus.Wizard(encoding="evt3").read(str(EVT3))
    assert len(ref) == len(ours)
    # our decode has no disorder in this file, so file order = time order for both
    for f in "xyp":
        assert np.array_equal(ours[f], ref[f].astype(ours[f].dtype)), f
    extra = ref["t"].astype(np.int64) - ours["t"]
    # expelliarmus adds 4096 us (one TIME_HIGH unit) at every TIME_HIGH change and at every TIME_LOW back-step.
    # The spec walk counts both per word (2 changes 2861 -> 2863 and 9 back-steps: 11 in all); spread over
    # each word's events, that gives its whole offset array, event by event
    n, _, steps = evt3_spec_walk(*evt3_payload(EVT3))
    assert np.array_equal(extra, np.repeat(steps, n) * 4096)
    assert extra[-1] == steps[-1] * 4096 == 11 * 4096
    # hence its 53.9 ms duration = our 8.801 ms + 11 x 4.096 ms = 53.857 ms, to the microsecond
    span = int(ref["t"][-1]) - int(ref["t"][0])
    assert span == int(ours["t"][-1] - ours["t"][0]) + 11 * 4096 == 53_857


def test_dvs128_sea_surface_table():
    ev = read_events(need(SEA))
    assert len(ev) == 205_833
    assert_valid(ev, (128, 128))
    assert (ev["t"][-1] - ev["t"][0]) / 1e6 == pytest.approx(83.7, abs=0.05)
    assert 0.3 < (ev["p"] == 1).mean() < 0.6
    assert describe(SEA).sensor_size == (128, 128)


# ----------------------------------------------------------------------------- round trips

@pytest.mark.parametrize("suffix", [".npy", ".npz", ".h5"])
def test_write_read_round_trip(tmp_path, suffix):
    ev = sample_events()
    path = write_events(tmp_path / f"ev{suffix}", ev)
    back = read_events(path)
    assert np.array_equal(back, ev)
    assert detect_format(path) == suffix[1:]


def test_npz_keeps_ground_truth(tmp_path):
    ev = sample_events()
    truth = np.column_stack([np.linspace(0, 1, 10), np.linspace(1, 2, 10)])
    path = write_events(tmp_path / "run.npz", ev, ball_xy=truth, angle_deg=np.float64(45.0))
    arrays = read_event_arrays(path)
    assert np.array_equal(arrays["events"], ev)
    assert np.array_equal(arrays["ball_xy"], truth) and float(arrays["angle_deg"]) == 45.0
    assert np.array_equal(read_events(path), ev)


def test_h5_has_the_dsec_layout(tmp_path):
    h5py = pytest.importorskip("h5py")
    ev = read_events(need(SEA))[:20_000]
    path = write_events(tmp_path / "events.h5", ev, note=np.arange(3))
    with h5py.File(path) as f:
        assert set(f["events"].keys()) == {"x", "y", "t", "p"}
        t = f["events/t"][:].astype(np.int64)
        assert int(f["t_offset"][()]) == ev["t"][0]
        ms_to_idx = f["ms_to_idx"][:]
    # DSEC's index: the first event at or after each millisecond
    for ms in (0, 1, 500, len(ms_to_idx) - 1):
        k = ms_to_idx[ms]
        assert t[k] >= ms * 1000 and (k == 0 or t[k - 1] < ms * 1000)
    assert np.array_equal(read_events(path), ev)
    arrays = read_event_arrays(path)
    assert np.array_equal(arrays["note"], np.arange(3)) and "ms_to_idx" in arrays


def test_npy_table_of_four_columns(tmp_path):
    table = np.array([[3, 4, 200, 1], [1, 2, 100, 0], [5, 6, 300, -1]], dtype=np.int32)
    np.save(tmp_path / "table.npy", table)
    ev = read_events(tmp_path / "table.npy")
    assert ev["t"].tolist() == [100, 200, 300] and ev["x"].tolist() == [1, 3, 5]
    assert ev["p"].tolist() == [0, 1, 0]  # -1 for OFF becomes 0


# ----------------------------------------------------------------------------- formats without a real sample

def evt21_bytes(ev, legacy=False, header=True):
    """EVT 2.1 words (one per (t, y, p, x // 32) group) of sorted events."""
    words = []
    last_high = -1
    keys = np.stack([ev["t"], ev["y"], ev["p"], ev["x"] // 32], 1).astype(np.int64)
    groups, inv = np.unique(keys, axis=0, return_inverse=True)
    masks = np.zeros(len(groups), np.int64)
    np.bitwise_or.at(masks, inv.ravel(), 1 << (ev["x"].astype(np.int64) % 32))
    for (t, y, p, xb), m in zip(groups.tolist(), masks.tolist()):
        if t >> 6 != last_high:
            last_high = t >> 6
            words.append((0x8 << 60) | ((t >> 6) << 32))
        words.append((int(p) << 60) | ((t & 0x3F) << 54) | ((xb * 32) << 43) | (y << 32) | int(m))
    w = np.array(words, dtype=np.uint64)
    if legacy:  # upper 32-bit half first
        w = (w << np.uint64(32)) | (w >> np.uint64(32))
    text = f"% format EVT21;{'endianness=legacy;' if legacy else ''}height=480;width=640\n% end\n"
    return (text.encode() if header else b"") + w.tobytes()


@pytest.mark.parametrize("legacy", [False, True])
def test_evt21_decodes_vectors_in_both_layouts(tmp_path, legacy):
    ev = sample_events(2000, size=(640, 480))
    path = tmp_path / "v.raw"
    path.write_bytes(evt21_bytes(ev, legacy))
    back = read_events(path)
    key = lambda e: np.lexsort((e["x"], e["y"], e["p"], e["t"]))  # noqa: E731  (one order for both)
    assert np.array_equal(back[key(back)], ev[key(ev)])
    assert describe(path).sensor_size == (640, 480) and describe(path).format == "evt21"


def evt3_words():
    """A hand-written EVT 3.0 stream across the 24-bit wrap, with vectors, a
    TIME_LOW that jumps ahead and back, and a non-CD (type 1) row."""
    TH, TL, Y, X, BASE, V12, V8, EM = 0x8, 0x6, 0x0, 0x2, 0x3, 0x4, 0x5, 0x1
    w = lambda typ, v: (typ << 12) | v  # noqa: E731
    words = [w(TH, 0xFFF), w(TL, 0xFF0), w(Y, 5), w(X, (1 << 11) | 10),           # t = 2^24 - 16
             w(TH, 0x000), w(TL, 0x002), w(Y, 6), w(BASE, 100), w(V12, 0b101), w(V8, 0b10000001),  # 2^24 + 2
             w(TL, 0x00E), w(TL, 0x003), w(X, (1 << 11) | 7),                       # glitch: 2^24 + 3
             w(EM, 9), w(X, 50),                                                     # exposure row: no CD event
             w(Y, 7), w(X, 8)]
    expect = [(10, 5, 2 ** 24 - 16, 1), (100, 6, 2 ** 24 + 2, 0), (102, 6, 2 ** 24 + 2, 0),
              (112, 6, 2 ** 24 + 2, 0), (119, 6, 2 ** 24 + 2, 0), (7, 6, 2 ** 24 + 3, 1), (8, 7, 2 ** 24 + 3, 0)]
    return np.array(words, "<u2").tobytes(), expect


def test_evt3_wrap_vectors_and_time_low_glitch(tmp_path):
    payload, expect = evt3_words()
    path = tmp_path / "hand.raw"
    path.write_bytes(b"% evt 3.0\n% geometry 1280x720\n" + payload)
    ev = read_events(path)
    assert [tuple(int(v) for v in e) for e in ev[["x", "y", "t", "p"]]] == expect
    assert describe(path).sensor_size == (1280, 720)


def test_dat_matches_expelliarmus(tmp_path):
    rng = np.random.default_rng(3)
    n = 300
    t = np.sort(rng.integers(0, 10**6, n)).astype(np.uint32)
    x, y, p = rng.integers(0, 304, n), rng.integers(0, 240, n), rng.integers(0, 2, n)
    body = np.empty(2 * n, np.uint32)
    body[0::2], body[1::2] = t, (x | (y << 14) | (p << 28)).astype(np.uint32)
    path = tmp_path / "cd.dat"
    path.write_bytes(b"% Data file containing CD events.\n% Version 2\n% Width 304\n% Height 240\n"
                     + bytes([0, 8]) + body.tobytes())
    ev = read_events(path)
    assert ev["t"].tolist() == t.tolist() and ev["x"].tolist() == x.tolist() and ev["p"].tolist() == p.tolist()
    assert describe(path).sensor_size == (304, 240)
    expelliarmus = pytest.importorskip("expelliarmus")
    ref = expelliarmus.Wizard(encoding="dat").read(str(path))
    assert np.array_equal(ref["y"].astype(np.int16), ev["y"])


def test_aedat4_through_aedat(tmp_path):
    pytest.importorskip("aedat")
    dv = pytest.importorskip("dv_processing")
    ev = sample_events(400, size=(128, 96))
    path = tmp_path / "rec.aedat4"
    writer = dv.io.MonoCameraWriter(str(path), dv.io.MonoCameraWriter.EventOnlyConfig("DVXplorer", (128, 96)))
    store = dv.EventStore()
    for e in ev:
        store.push_back(int(e["t"]), int(e["x"]), int(e["y"]), bool(e["p"]))
    writer.writeEvents(store)
    del writer  # closes the file
    back = read_events(path)
    assert np.array_equal(back, ev)
    info = describe(path)
    assert info.format == "aedat4" and info.sensor_size == (128, 96)


# ----------------------------------------------------------------------------- broken files

@pytest.mark.parametrize("suffix", [".raw", ".dat", ".npy", ".npz", ".h5", ".aedat4"])
def test_empty_file(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    path.write_bytes(b"")
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "empty")


def test_truncated_raw(tmp_path):
    data = need(EVT2).read_bytes()
    path = tmp_path / "cut.raw"
    path.write_bytes(data[:len(data) // 2 + 3])  # cut inside a 32-bit word
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "truncated", "partial")
    ev = read_events(path, allow_truncated=True)
    assert 0.45 * 539_481 < len(ev) < 0.55 * 539_481
    assert any("partial" in n for n in describe(path, allow_truncated=True).notes)
    header_only = tmp_path / "header.raw"
    header_only.write_bytes(data[:data.index(b"% evt 2.0\n") + 10])
    with pytest.raises(InputError) as e:
        read_events(header_only)
    assert_input_error(e, header_only, "no event data")


def test_garbage_after_header(tmp_path):
    rng = np.random.default_rng(0)
    for enc in ("2.0", "3.0"):
        path = tmp_path / f"garbage{enc}.raw"
        path.write_bytes(f"% evt {enc}\n% geometry 640x480\n".encode() + rng.bytes(40_000))
        with pytest.raises(InputError) as e:
            read_events(path)
        assert_input_error(e, path, "type", "corrupt")


def test_header_lying_about_the_format(tmp_path):
    data = need(EVT2).read_bytes()
    path = tmp_path / "lies.raw"
    path.write_bytes(data.replace(b"% evt 2.0", b"% evt 3.0", 1))
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "evt3")
    data3 = need(EVT3).read_bytes()
    path3 = tmp_path / "lies3.raw"
    path3.write_bytes(data3.replace(b"% evt 3.0", b"% evt 2.0", 1))
    with pytest.raises(InputError) as e:
        read_events(path3)
    assert_input_error(e, path3, "evt2")


def test_declared_format_contradicts_the_file(tmp_path):
    with pytest.raises(InputError) as e:
        read_events(need(EVT2), format="evt3")
    assert_input_error(e, EVT2, "declared", "evt2")
    with pytest.raises(InputError) as e:
        read_events(SEA, format="h5")
    assert_input_error(e, SEA, "declared", "npy")
    with pytest.raises(InputError) as e:
        read_events(SEA, format="evt4")
    assert "Known:" in str(e.value) or "known:" in str(e.value)


def test_headerless_raw_needs_a_declared_format(tmp_path):
    data = need(EVT3).read_bytes()
    payload = data[data.index(b"% system_ID 48\n") + 15:]
    path = tmp_path / "bare.raw"
    path.write_bytes(payload)
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "format=")
    ev = read_events(path, format="evt3", sensor_size=(1280, 720))
    assert len(ev) == 219_596
    with pytest.raises(InputError) as e:  # wrong guess: caught by word types
        read_events(path, format="evt2")
    assert_input_error(e, path, "evt2")


def test_unknown_suffix_and_missing_file(tmp_path):
    path = tmp_path / "events.xyz"
    path.write_bytes(b"\x01\x02\x03 not an event file")
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "format")
    for f in FORMATS[:3]:
        assert f in str(e.value)
    with pytest.raises(InputError) as e:
        read_events(tmp_path / "nope.npy")
    assert_input_error(e, tmp_path / "nope.npy", "no such")
    old = tmp_path / "old.aedat"
    old.write_bytes(b"#!AER-DAT3.1\r\n" + b"\0" * 64)
    with pytest.raises(InputError) as e:
        read_events(old)
    assert_input_error(e, old, "AEDAT 2/3")


@pytest.mark.parametrize("suffix", [".npy", ".npz", ".h5"])
def test_truncated_or_garbled_containers(tmp_path, suffix):
    good = write_events(tmp_path / f"good{suffix}", sample_events(5000))
    data = good.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(data[:len(data) // 2])
    with pytest.raises(InputError) as e:
        read_events(cut)
    assert_input_error(e, cut)
    garbled = tmp_path / f"garbled{suffix}"
    garbled.write_bytes(data[:16] + np.random.default_rng(1).bytes(len(data) - 16))
    with pytest.raises(InputError) as e:
        read_events(garbled)
    assert_input_error(e, garbled)


def test_garbage_aedat4(tmp_path):
    pytest.importorskip("aedat")
    path = tmp_path / "bad.aedat4"
    path.write_bytes(b"#!AER-DAT4.0\r\n" + np.random.default_rng(2).bytes(500))
    with pytest.raises(InputError) as e:
        read_events(path)
    assert_input_error(e, path, "AEDAT 4")


def test_writer_refuses_what_it_cannot_keep(tmp_path):
    with pytest.raises(InputError):
        write_events(tmp_path / "a.npy", sample_events(), truth=np.zeros(3))
    with pytest.raises(InputError):
        write_events(tmp_path / "a.raw", sample_events())
    with pytest.raises(InputError):
        write_events(tmp_path / "a.npz", np.zeros((3, 4)))


# ----------------------------------------------------------------------------- fitting to the network

def test_fit_to_input_halves_a_256_crop_and_stretches_time():
    ev = make_events([10, 11, 265, 100, 300], [20, 21, 275, 30, 300], [1000, 1500, 2000, 2500, 3000], [1, 0, 1, 1, 0])
    out = fit_to_input(ev, (640, 480), roi=(10, 20, 256, 256), out_size=128, time_scale=4.0)
    assert out["x"].tolist() == [0, 0, 127, 45]  # (300, 300) lies outside the window
    assert out["y"].tolist() == [0, 0, 127, 5]
    assert out["t"].tolist() == [0, 2000, 4000, 6000]
    with pytest.raises(InputError):
        fit_to_input(ev, (640, 480), roi=(500, 0, 256, 256))


def test_spinning_dot_fits_the_network_input():
    fitted = spinning_dot_input(need(EVT2), speed_px_s=500.0)
    ev = fitted.events
    assert_valid(ev, (128, 128))
    assert ev["t"][0] == 0
    x0, y0, w, h = fitted.roi
    cx, cy = fitted.sensor.centre
    assert (w, h) == (256, 256) and abs(x0 + 128 - cx) <= 1 and abs(y0 + 128 - cy) <= 1
    assert len(ev) > 0.95 * 539_481  # the whole circle and dot lie inside the window
    again = blob_trajectory(ev)  # measured on the fitted events themselves
    assert 0 < again.speed_px_s <= 1000
    assert again.speed_px_s == pytest.approx(500, rel=0.05)
    assert again.radius == pytest.approx(fitted.sensor.radius / 2, rel=0.05)
    assert fitted.duration_ms == pytest.approx(50 * fitted.time_scale, rel=0.02)
    with pytest.raises(InputError):
        spinning_dot_input(EVT2, speed_px_s=5000)


def input_spikes_expected(ev, width=128):
    """The input layer's rule (positive polarity, at most one spike per pixel and 1 ms step),
    applied to the events directly: the number of distinct (step, pixel) of the ON events."""
    on = ev[ev["p"] == 1]
    return len(np.unique((on["t"].astype(np.int64) // 1000) * width * width + on["y"].astype(np.int64) * width
                         + on["x"]))


def test_network_consumes_real_recordings():
    """The sP network on the reference simulator, on real sensor output: the
    input layer takes exactly the recordings' ON events, filter-map cells fire
    only where input fell into their receptive fields (DVS128 sea glints, the
    busiest second: the first one's 532 sparse glints drive no filter cell, measured),
    and on the fitted spinning dot the filter map follows the dot round its circle
    at the angular speed the time stretch asked for."""
    from pinball_model import DIRECTIONS, PINBALL_YAML, ds_name
    from pinball_model.decode import ball_position
    from snn_compile import compile
    from snn_graph import load

    prog = compile(load(PINBALL_YAML), "reference")
    sea = read_events(need(SEA))
    first = sea[sea["t"] < 1_000_000]
    rec = prog.run(first, 1000.0)
    assert rec.counts()["input"] == input_spikes_expected(first)  # 180 of the 532 events
    busiest = int(np.bincount(sea["t"] // 1_000_000).argmax())
    window = sea[(sea["t"] >= busiest * 1_000_000) & (sea["t"] < (busiest + 1) * 1_000_000)].copy()
    window["t"] -= busiest * 1_000_000
    rec = prog.run(window, 1000.0)
    assert rec.counts()["input"] == input_spikes_expected(window)  # 7,261
    # Locality and causality of input -> filter_map (3x3 kernel, stride 2, pad 1, delay 1). One input spike
    # at the kernel's largest weight (1.5 x 0.2725) peaks 4.09 mV above rest (tau_syn 5, tau_m 10, R 40,
    # the models.py update in plain floats); below threshold v responds linearly to its inputs and the gap
    # is 10 mV, so a filter spike at step t needs >= 3 input spikes in its receptive field before t.
    # Measured: 69 filter spikes, each with >= 5; with x and y swapped in the mapping 60 of them have < 3.
    ft, fi = rec.times("filter_map"), rec.indices("filter_map")
    it, ii = rec.times("input"), rec.indices("input")
    assert len(ft) > 0
    for t, i in zip(ft.tolist(), fi.tolist()):
        in_rf = (np.abs(ii % 128 - 2 * (i % 64)) <= 1) & (np.abs(ii // 128 - 2 * (i // 64)) <= 1) & (it < t)
        assert in_rf.sum() >= 3, (t, i % 64, i // 64)

    fitted = spinning_dot_input(need(EVT2), speed_px_s=500.0)
    rec = prog.run(fitted.events, fitted.duration_ms)
    counts = rec.counts()
    assert counts["input"] == input_spikes_expected(fitted.events)  # 147,696
    # The filter-map centroid per 20 ms window on the dot's circle (mapped to the input: ROI origin off,
    # x 128/256). Expected: radius R = sensor radius / 2 (53.3 px), and, the stretch making the dot move at
    # 500 px/s, 500 / R rad/s = 10.75 deg per window, in the sense of the sensor's rotation (clockwise).
    x0, y0, w, _ = fitted.roi
    scale = 128 / w
    cx, cy = (fitted.sensor.centre[0] - x0) * scale, (fitted.sensor.centre[1] - y0) * scale
    R = fitted.sensor.radius * scale
    n_win = int(fitted.duration_ms // 20)  # 32 windows: 650 ms, one revolution
    pos = [ball_position(rec, window=(20 * k, 20 * (k + 1))) for k in range(n_win)]
    assert all(p is not None for p in pos)
    pos = np.array(pos)
    # radius: measured within 1.0 px of R; bound one filter-cell spacing (2 input px)
    assert np.abs(np.hypot(pos[:, 0] - cx, pos[:, 1] - cy) - R).max() < 2.0
    ang = np.degrees(np.unwrap(np.arctan2(-(pos[:, 1] - cy), pos[:, 0] - cx)))  # y up, as blob_trajectory
    step = np.degrees(500.0 / R * 0.020) * np.sign(fitted.sensor.omega_rad_s)
    # per window: within 20 % (two centroids each off by <= 1 px move the angle by <= 2 / R rad = 2.15 deg);
    # measured 9.6 .. 11.4 deg. A wrong time stretch, a mirrored or transposed input fails it
    assert np.all(np.abs(np.diff(ang) - step) < 0.2 * abs(step)), np.diff(ang)
    # the whole revolution: the lag cancels; within 3 deg (the end points' 2.15 deg plus margin); measured 0.8
    assert ang[-1] - ang[0] == pytest.approx(step * (n_win - 1), abs=3.0)
    # one turn passes every direction: all 8 DS populations take part
    assert all(counts[ds_name(a)] > 0 for a in DIRECTIONS), counts


def test_a_region_keeps_exactly_its_pixels_and_scales_them_by_hand():
    """fit_to_input with a 4 x 6 region at (10, 20) of a 64 x 64 sensor, to an 8 x 8 input: pixels 10..13
    and 20..25 are kept (the region's far edges 14 and 26 are not), x maps to floor((x - 10) * 8 / 4),
    y to floor((y - 20) * 8 / 6), and times start at the first event kept, scaled."""
    xs = [9, 10, 13, 14, 11, 12, 10]
    ys = [22, 21, 25, 22, 19, 26, 20]
    ev = make_events(xs, ys, [100, 200, 300, 400, 500, 600, 700], [1, 0, 1, 1, 1, 1, 0])
    out = fit_to_input(ev, (64, 64), roi=(10, 20, 4, 6), out_size=8, time_scale=2.0)
    assert out["x"].tolist() == [0, 6, 0] and out["y"].tolist() == [1, 6, 0]
    assert out["t"].tolist() == [0, 200, 1000] and out["p"].tolist() == [0, 1, 0]


@pytest.mark.parametrize("t0_us, time_scale", [(None, 1.0), (0, 1.0), (5_000, 0.5), (None, 2.5)])
@pytest.mark.parametrize("order", ["in time", "shuffled"])
def test_the_compiled_crop_gives_the_numpy_path_s_events(monkeypatch, t0_us, time_scale, order):
    """fit_to_input's one compiled pass (integer fields: every chunk of the live loop) and its numpy
    operations give the same array: the region's events, coordinates floored, times rounded half to even
    (odd differences times 0.5 and 2.5 land on halves) and those before t0 left out, in time order."""
    import events.files as files

    rng = np.random.default_rng(len(order) + int(time_scale * 10))
    n = 20_000
    ev = np.zeros(n, EVENT_DTYPE)
    ev["x"], ev["y"] = rng.integers(0, 640, n), rng.integers(0, 480, n)
    ev["t"], ev["p"] = np.sort(rng.integers(1_000, 60_000, n)), rng.integers(0, 2, n)
    if order == "shuffled":
        ev = ev[rng.permutation(n)]
    fast = fit_to_input(ev, (640, 480), roi=(100, 50, 300, 200), out_size=128, time_scale=time_scale, t0_us=t0_us)
    monkeypatch.setattr(files, "_fit_pass", None)
    slow = fit_to_input(ev, (640, 480), roi=(100, 50, 300, 200), out_size=128, time_scale=time_scale, t0_us=t0_us)
    assert fast.dtype == slow.dtype and len(fast) == len(slow) > n // 10
    for f in ("x", "y", "t", "p"):
        assert (fast[f] == slow[f]).all(), f
    if t0_us == 5_000:
        assert len(slow) < int(((ev["x"] >= 100) & (ev["x"] < 400) & (ev["y"] >= 50) & (ev["y"] < 250)).sum())
