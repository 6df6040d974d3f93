"""Event-camera files: real recordings, round trips, broken files, input fitting."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from events.files import (FORMATS, blob_trajectory, describe, detect_format, fit_to_input, read_event_arrays,
                             read_events, read_events_and_info, spinning_dot_input, write_events)
from events.formats import prophesee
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
    assert (info.format, info.sensor_size, info.size_source) == ("aedat4", (128, 96), "AEDAT 4 stream info")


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


# ----------------------------------------------------------------------------- each refusal: what, where, how

def refused(path, *, what, fix, read=read_events, **kw):
    """``read(path)`` refuses with an InputError that names the file, says ``what`` and gives ``fix`` (each
    a phrase of the message, case kept: it is what the user reads)."""
    with pytest.raises(InputError) as e:
        read(path, **kw)
    assert str(path) in str(e.value), str(e.value)
    assert what in e.value.what, e.value.what
    assert fix in (e.value.fix or ""), e.value.fix
    return e.value


def dsec_file(path, **datasets):
    """An HDF5 file in DSEC's layout, written with h5py, each array as given (``events_x=...``)."""
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        for key, (data, kw) in datasets.items():
            f.create_dataset(key.replace("_", "/", 1) if key.startswith("events_") else key, data=data, **kw)
    return path


def test_an_hdf5_file_compressed_with_a_filter_h5py_lacks_names_the_filter_and_the_plugin(tmp_path):
    """A DSEC file is Blosc-compressed; without the plugin, HDF5's own error names only a plugin folder
    ("can't open directory ..."). Here LZF (filter 32000, built into h5py) is taken out of HDF5's registry."""
    h5py = pytest.importorskip("h5py")
    arrays = {f"events_{k}": (np.arange(10, dtype=np.uint16), {"compression": "lzf"}) for k in "xytp"}
    path = dsec_file(tmp_path / "lzf.h5", **arrays)
    assert h5py.h5z.unregister_filter(h5py.h5z.FILTER_LZF)
    try:
        refused(path, what="compressed with lzf (filter 32000), which h5py cannot decode here",
                fix="pip install hdf5plugin")
    finally:
        h5py.h5z._register_lzf()
    assert read_events(path)["x"].tolist() == list(range(10))


def test_an_hdf5_file_without_h5py_asks_for_the_events_extra(tmp_path, monkeypatch):
    path = write_events(tmp_path / "ev.h5", sample_events(10))
    monkeypatch.setitem(sys.modules, "h5py", None)  # `import h5py` raises ImportError
    refused(path, what="needs the h5py package", fix="pip install 'snn-compile[events]'")


def test_hdf5_files_outside_the_dsec_layout_are_refused_with_what_they_hold(tmp_path):
    ten = (np.arange(10, dtype=np.uint16), {})
    refused(dsec_file(tmp_path / "other.h5", frames=ten, imu=ten), what="(top level has frames, imu)",
            fix="write it with write_events(path.h5, events)")
    refused(dsec_file(tmp_path / "part.h5", events_x=ten, events_y=ten, events_t=ten,
                      events_p=(np.zeros(9, np.uint8), {})),
            what="events/x, y, t, p have different lengths {'x': 10, 'y': 10, 't': 10, 'p': 9}",
            fix="written partly")


def test_an_hdf5_index_that_does_not_index_its_events_is_refused(tmp_path):
    """DSEC's ms_to_idx[ms]: the first event at or after ms * 1000 µs (times relative to t_offset)."""
    t = np.array([0, 400, 1500, 2100, 2900], np.uint32)
    arrays = {f"events_{k}": (np.zeros(5, np.uint16) if k != "t" else t, {}) for k in "xytp"}
    good = dsec_file(tmp_path / "good.h5", ms_to_idx=(np.array([0, 2, 3], np.uint64), {}), **arrays)
    assert read_events(good)["t"].tolist() == t.tolist()
    bad = dsec_file(tmp_path / "bad.h5", ms_to_idx=(np.array([0, 1, 3], np.uint64), {}), **arrays)
    refused(bad, what="ms_to_idx does not index the events' times", fix="write it again with write_events()")


def test_a_cut_hdf5_file_is_refused_with_h5py_s_reason(tmp_path):
    data = write_events(tmp_path / "good.h5", sample_events(5000)).read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[:len(data) // 2])
    err = refused(cut, what="cannot read the HDF5 file (OSError: ", fix="truncated or not HDF5")
    assert "truncated file" in err.what  # h5py's own words, kept in the message


def test_the_hdf5_writer_compresses_every_array_and_refuses_what_dsec_cannot_hold(tmp_path):
    h5py = pytest.importorskip("h5py")
    path = write_events(tmp_path / "ev.h5", sample_events(100))
    with h5py.File(path) as f:
        assert {k: f[k].compression for k in ("events/x", "events/y", "events/t", "events/p", "ms_to_idx")} \
            == dict.fromkeys(("events/x", "events/y", "events/t", "events/p", "ms_to_idx"), "gzip")
    span = make_events([0, 1], [0, 1], [5, 5 + 2 ** 32], [0, 1])  # 4295 s: one µs over uint32's range
    refused(tmp_path / "long.h5", read=write_events, events=span,
            what="the events span 4295 s, more than DSEC's uint32 µs times hold (71 min)",
            fix="split the recording into parts shorter than 71 minutes")
    refused(tmp_path / "keys.h5", read=write_events, events=sample_events(3), t_offset=np.int64(7),
            what="'t_offset' is part of the DSEC layout", fix="name the extra array differently")
    assert not (tmp_path / "long.h5").exists() and not (tmp_path / "keys.h5").exists()
    write_events(tmp_path / "at.h5", make_events([0, 1], [0, 1], [5, 4 + 2 ** 32], [0, 1]))  # at it: taken


def test_npz_files_refuse_a_missing_events_key_and_read_a_table_of_four_columns(tmp_path):
    np.savez(tmp_path / "other.npz", frames=np.zeros(3), imu=np.zeros(2))
    refused(tmp_path / "other.npz", read=read_event_arrays, what="no 'events' array (it has frames, imu)",
            fix="store the events under the key 'events'")
    np.savez(tmp_path / "flat.npz", events=np.arange(5))
    refused(tmp_path / "flat.npz", what="expected a structured numpy array with fields x, y, t, p",
            fix="make_events(x, y, t, p)")
    table = np.array([[3, 4, 200, 1], [1, 2, 100, 0]], dtype=np.int32)
    np.savez(tmp_path / "table.npz", events=table)
    ev = read_events(tmp_path / "table.npz")
    assert ev[["x", "y", "t", "p"]].tolist() == [(1, 2, 100, 0), (3, 4, 200, 1)]


def test_the_writer_refuses_a_path_without_suffix(tmp_path):
    with pytest.raises(InputError) as e:
        write_events(tmp_path / "noext", sample_events(3))
    assert (e.value.what, e.value.fix) == ("cannot write events as 'a file without suffix'",
                                           "use a .npy, .npz or .h5 suffix")


def test_an_aedat4_file_without_events_names_the_streams_it_has(tmp_path):
    pytest.importorskip("aedat")
    dv = pytest.importorskip("dv_processing")
    path = tmp_path / "frames.aedat4"
    config = dv.io.MonoCameraWriter.Config("DVXplorer")
    config.addFrameStream((32, 24))
    config.addImuStream()
    writer = dv.io.MonoCameraWriter(str(path), config)
    writer.writeFrame(dv.Frame(1000, np.zeros((24, 32), np.uint8)))
    del writer  # closes the file
    err = refused(path, what="has no event stream (only ", fix="record with the event output enabled")
    assert err.what.split("(only ")[1] in ("frame, imus)", "imus, frame)")  # DV numbers its streams either way


def test_describe_follows_the_declared_format_and_refuses_a_cut_file_unless_allowed(tmp_path):
    data = need(EVT3).read_bytes()
    bare = tmp_path / "bare.raw"
    bare.write_bytes(data[data.index(b"% system_ID 48\n") + 15:])
    assert describe(bare, format="evt3").n_events == 219_596
    cut = tmp_path / "cut.raw"
    cut.write_bytes(data[:-1])
    refused(cut, read=describe, what="not a whole number of 2-byte words", fix="allow_truncated=True")
    assert describe(cut, allow_truncated=True).notes == ["dropped a partial 2-byte word at the end (truncated file)"]


def test_describe_prints_what_a_user_needs_to_know_of_the_file():
    """The spinning dot's header names the Gen3 plugin (640 x 480); its README counts 539,481 events in 50 ms;
    expelliarmus counts the ON events."""
    expelliarmus = pytest.importorskip("expelliarmus")
    n_on = int((expelliarmus.Wizard(encoding="evt2").read(str(need(EVT2)))["p"] == 1).sum())
    lines = str(describe(EVT2)).splitlines()
    assert lines[1:4] == ["  sensor      640x480 (sensor of plugin hal_plugin_gen3_fx3)",
                          f"  events      539,481 ({n_on:,} ON, {539_481 - n_on:,} OFF)", "  duration    50.000 ms"]


# ----------------------------------------------------------------------------- the decoders' own rules, by hand

def dat_bytes(records, ev_type=0x00):
    """A DAT file: header, event type and size (8), then (t, x, y, p) records as Prophesee's DAT spec lays
    them out: uint32 t (µs), uint32 x[13:0] y[27:14] p[31:28]."""
    body = np.array([[t, x | (y << 14) | (p << 28)] for t, x, y, p in records], np.uint32).reshape(-1)
    return b"% Data file containing CD events.\n% Width 304\n% Height 240\n" + bytes([ev_type, 8]) + body.tobytes()


def test_every_decoder_returns_int64_columns():
    """The module's contract: (x, y, t, p) as int64 arrays, whatever the word size of the format."""
    th, cd = (0x8 << 28) | 1, (1 << 28) | (5 << 22) | (7 << 11) | 9
    evt21 = np.array([(0x8 << 60) | (1 << 32), (1 << 60) | (5 << 54) | (7 << 43) | (9 << 32) | 0b11], np.uint64)
    evt3 = np.array([(0x8 << 12) | 1, (0x0 << 12) | 9, (0x2 << 12) | (1 << 11) | 7], "<u2")
    for cols in (prophesee.decode_evt2(np.array([th, cd], "<u4").tobytes()), prophesee.decode_evt21(evt21.tobytes()),
                 prophesee.decode_evt3(evt3.tobytes()), prophesee.decode_dat(dat_bytes([(64, 7, 9, 1)])[-10:])):
        assert [c.dtype for c in cols] == [np.dtype(np.int64)] * 4
        assert cols[0][0] == 7 and cols[1][0] == 9 and cols[3][0] == 1


def test_evt2_and_evt21_time_wraps_after_2_to_the_34_us():
    """TIME_HIGH holds time bits 33..6 (28 bits): after 0x0FFFFFFF comes 0, 2^34 µs later (4 h 46 min)."""
    hi = 0x0FFFFFFF
    evt2 = np.array([(0x8 << 28) | hi, (1 << 28) | (5 << 22) | (3 << 11) | 4,
                     (0x8 << 28) | 0, (0 << 28) | (2 << 22) | (6 << 11) | 8], "<u4")
    x, y, t, p = prophesee.decode_evt2(evt2.tobytes())
    assert t.tolist() == [(hi << 6) + 5, (1 << 34) + 2] and x.tolist() == [3, 6] and p.tolist() == [1, 0]
    evt21 = np.array([(0x8 << 60) | (hi << 32), (1 << 60) | (5 << 54) | (32 << 43) | (4 << 32) | 0b101,
                      (0x8 << 60), (2 << 54) | (64 << 43) | (8 << 32) | (1 << 31)], np.uint64)
    x, y, t, p = prophesee.decode_evt21(evt21.tobytes())
    assert t.tolist() == [(hi << 6) + 5] * 2 + [(1 << 34) + 2] and x.tolist() == [32, 34, 95]
    assert y.tolist() == [4, 4, 8] and p.tolist() == [1, 1, 0]


def test_evt3_keeps_the_low_time_bits_under_a_repeated_time_high_and_clears_them_under_a_new_one():
    """OpenEB's EVT 3.0 decoder: a TIME_HIGH equal to the last keeps TIME_LOW's bits, a different one sets
    them to 0 until the next TIME_LOW."""
    w = lambda typ, v: (typ << 12) | v  # noqa: E731
    words = [w(0x8, 3), w(0x6, 0x100), w(0x0, 2), w(0x2, 1),   # (3 << 12) + 0x100
             w(0x8, 3), w(0x2, 2),                           # the same high: low kept
             w(0x8, 4), w(0x2, 3),                           # a new high: low cleared
             w(0x6, 0x005), w(0x2, 4)]
    x, y, t, p = prophesee.decode_evt3(np.array(words, "<u2").tobytes())
    assert t.tolist() == [(3 << 12) + 0x100, (3 << 12) + 0x100, 4 << 12, (4 << 12) + 5]
    assert x.tolist() == [1, 2, 3, 4] and y.tolist() == [2] * 4


def test_a_partial_word_names_the_format_and_the_file_s_byte():
    with pytest.raises(prophesee.FormatError) as e:
        prophesee.decode_evt3(b"\x00\x80\x05", offset=10)
    assert e.value.what == ("the EVT3 data is 3 bytes, not a whole number of 2-byte words (the last 1 bytes "
                            "after byte 12 are a partial word)")


def test_dat_files_of_no_events_of_type_0x0c_and_cut_ones(tmp_path):
    """Prophesee DAT: CD events have type 0x00 (older files) or 0x0C, 8 bytes each."""
    empty = tmp_path / "empty.dat"
    empty.write_bytes(dat_bytes([]))
    assert len(read_events(empty)) == 0
    newer = tmp_path / "newer.dat"
    newer.write_bytes(dat_bytes([(10, 1, 2, 1), (20, 3, 4, 0)], ev_type=0x0C))
    assert read_events(newer)[["x", "y", "t", "p"]].tolist() == [(1, 2, 10, 1), (3, 4, 20, 0)]
    cut = tmp_path / "cut.dat"
    cut.write_bytes(newer.read_bytes()[:-3])
    refused(cut, what="the DAT data is 13 bytes, not a whole number of 8-byte words", fix="allow_truncated=True")
    assert read_events(cut, allow_truncated=True)[["x", "t"]].tolist() == [(1, 10)]
    assert describe(cut, allow_truncated=True).notes == ["dropped a partial 8-byte event at the end (truncated file)"]
    header_only = tmp_path / "header.dat"
    header_only.write_bytes(dat_bytes([])[:-2])
    refused(header_only, what="the DAT file has a header but no event type/size bytes after it",
            fix="the file is truncated or empty: copy it again from the source")
    bad_p = tmp_path / "p.dat"
    bad_p.write_bytes(dat_bytes([(10, 1, 2, 1), (20, 3, 4, 3)]))  # 59-byte header, 2 bytes, one 8-byte event
    refused(bad_p, what="DAT event 1 (byte 69) has polarity 3", fix="the file is corrupt or holds another event type")


def evt2_words(*words):
    return b"% evt 2.0\n% geometry 64x48\n" + np.array(words, "<u4").tobytes()


def cd2(t_low, x, y, p=1):
    return (p << 28) | (t_low << 22) | (x << 11) | y


@pytest.mark.parametrize("name, data, what, fix", [
    ("open.raw", b"% evt 2.0", "the text header never ends (no newline after a '%' line)",
     "the file is truncated inside its header; copy it again from the source"),
    ("evt4.raw", b"% evt 4.0\n\x00\x00", "the RAW header states encoding 'evt4.0', which is not read",
     "convert the recording to EVT 3.0 or EVT 2.0 with Metavision (metavision_file_to_raw)"),
    ("plain.raw", b"% camera gen3\n\x00\x00\x00\x00", "a RAW file without '% evt' or '% format' header line",
     "pass format='evt2', 'evt21' or 'evt3' (the camera's encoding)"),
    ("bare.raw", b"\x00\x00\x00\x80", "a RAW file without '% evt' or '% format' header line",
     "pass format='evt2', 'evt21' or 'evt3' (the camera's encoding)"),
    # 27-byte header, then words 0 (TIME_HIGH) and 1 (type 0x3, which EVT 2.0 does not define)
    ("type3.raw", evt2_words((0x8 << 28) | 1, 0x3 << 28), "word 1 (byte 31) has type 0x3, which EVT2 does not "
     "define (1 such words of 2)", "the file is corrupt or is not EVT2: check the header's '% evt' / '% format' "
     "line, or pass the right format= (evt2, evt21, evt3)"),
    # 20 events at x = 100 on a 64-px-wide sensor: more than a handful of glitches
    ("outside.raw", evt2_words((0x8 << 28) | 1, *[cd2(k, 100, 5) for k in range(20)]),
     "20 of 20 decoded events lie outside the 64x48 sensor (first: x=100, y=5)",
     "the file is corrupt, or its header states the wrong encoding or geometry: pass the right format= or "
     "sensor_size=(width, height)"),
])
def test_each_refusal_of_a_raw_file_says_what_and_how_to_fix_it(tmp_path, name, data, what, fix):
    path = tmp_path / name
    path.write_bytes(data)
    err = refused(path, what=what, fix=fix)
    assert err.fix == fix


def test_an_evt21_word_of_an_undefined_type_is_named_by_its_byte_in_the_file(tmp_path):
    head = b"% format EVT21;endianness=little;height=480;width=640\n% end\n"
    words = np.array([(0x8 << 60) | (1 << 32), (1 << 60) | (3 << 43) | (4 << 32) | 1, 0x3 << 60], np.uint64)
    path = tmp_path / "bad21.raw"
    path.write_bytes(head + words.tobytes())
    refused(path, what=f"word 2 (byte {len(head) + 2 * 8}) has type 0x3, which EVT21 does not define",
            fix="format= (evt2, evt21, evt3)")


def test_a_few_events_outside_the_sensor_are_dropped_and_said(tmp_path):
    """A handful of glitch words (at most 10, or 1 in 1000): dropped, as Prophesee's decoders do."""
    path = tmp_path / "glitch.raw"
    path.write_bytes(evt2_words((0x8 << 28) | 1, cd2(1, 3, 4), *[cd2(2, 100, 5)] * 10, cd2(3, 6, 7)))
    ev, info = read_events_and_info(path)
    assert ev[["x", "y", "t"]].tolist() == [(3, 4, 65), (6, 7, 67)]
    assert info.notes == ["dropped 10 events outside the sensor"]


def test_evt2_skips_its_trigger_and_other_words():
    """EVT 2.0 types 0xA (EXT_TRIGGER) and 0xE (OTHERS) carry no CD event; 0x2 is not defined."""
    words = np.array([(0x8 << 28) | 1, 0xA << 28, cd2(1, 3, 4), 0xE << 28, cd2(2, 5, 6, 0)], "<u4")
    x, y, t, p = prophesee.decode_evt2(words.tobytes())
    assert (x.tolist(), t.tolist(), p.tolist()) == ([3, 5], [65, 66], [1, 0])


def test_the_header_ends_at_percent_end_even_when_the_data_starts_with_a_percent_sign(tmp_path):
    """OpenEB closes the header with '% end'; the first data byte may then be 0x25 ('%'): here the low byte
    of an event word with y = 0x25."""
    path = tmp_path / "end.raw"
    path.write_bytes(b"% evt 2.0\n% geometry 64x48\n% end\n"
                     + np.array([cd2(0, 1, 0x25), (0x8 << 28) | 2, cd2(7, 2, 0x25)], "<u4").tobytes())
    assert read_events(path)[["x", "y", "t"]].tolist() == [(2, 0x25, 135)]


@pytest.mark.parametrize("options, size, source", [
    ("% format EVT21;height=480;width=640", (640, 480), "header format line"),
    ("% format EVT21\n% geometry 1280X720", (1280, 720), "header geometry line"),
    ("% format EVT21\n% plugin_name hal_plugin_imx636_evk4", (1280, 720), "sensor of plugin hal_plugin_imx636_evk4"),
])
def test_the_sensor_size_comes_from_the_header_and_says_which_line(options, size, source):
    head = prophesee.parse_header(f"{options}\n% end\n".encode())
    assert head.sensor_size() == (size, source)


def test_format_options_split_each_key_at_its_first_equals_sign():
    head = prophesee.parse_header(b"% format EVT21;Endianness=legacy;note=a=b;height=720\n")
    assert head.format_options() == {"endianness": "legacy", "note": "a=b", "height": "720"}


def test_a_dat_file_s_size_comes_from_its_width_and_height_lines(tmp_path):
    path = tmp_path / "cd.dat"
    path.write_bytes(dat_bytes([(10, 1, 2, 1)]))
    assert (describe(path).sensor_size, describe(path).size_source) == ((304, 240), "header width/height lines")


def test_the_file_and_folder_refusals_say_what_and_how(tmp_path):
    refused(tmp_path, what="this is a folder, not an event file", fix="give the path of a file inside it")
    empty = tmp_path / "empty.npy"
    empty.write_bytes(b"")
    refused(empty, what="the event file is empty (0 bytes)", fix="the recording or copy failed; record or copy it "
            "again")
    odd_p = tmp_path / "odd_p.npy"
    np.save(odd_p, np.array([[1, 1, 10, 0], [2, 2, 20, 2]]))
    refused(odd_p, what="polarity values [0, 2] are not ON/OFF", fix="store p as 1 (ON) / 0 (OFF), or -1 for OFF")
    bad_head = tmp_path / "head.npy"
    bad_head.write_bytes(b"\x93NUMPY\x01\x00\x10\x00{'descr': <i8 \n")
    refused(bad_head, what="cannot read the .npy header (", fix="the file is truncated or corrupt; write it again "
            "with write_events()")


def spinning_blob(centre, radius=40.0, rev_per_s=20.0, ms=50, size=(640, 480), jitter=0.0, seed=0):
    """Events of a 3 x 3 px blob going round a circle, 30 events every 100 µs, and two at the corners of a
    ``size`` sensor (so that a file of them has that size); with ``jitter``, the blob's distance from the
    centre alternates radius ± jitter bin by bin (500 µs)."""
    rng = np.random.default_rng(seed)
    t = np.repeat(np.arange(0, ms * 1000, 100), 30)
    r = radius + jitter * np.where((t // 500) % 2 == 0, 1.0, -1.0)
    ang = 2 * np.pi * rev_per_s * t / 1e6
    x = np.round(centre[0] + r * np.cos(ang)) + rng.integers(-1, 2, len(t))
    y = np.round(centre[1] - r * np.sin(ang)) + rng.integers(-1, 2, len(t))
    x, y = np.r_[0, size[0] - 1, x], np.r_[0, size[1] - 1, y]
    return make_events(x.astype(int), y.astype(int), np.r_[0, 0, t], rng.integers(0, 2, len(t) + 2))


def test_blob_trajectory_measures_a_drawn_circle_and_its_misfit():
    """Radius 40 px, 20 rev/s: 5,027 px/s; a path 1 px in and out of the circle, bin by bin, misses it by 1 px."""
    traj = blob_trajectory(spinning_blob((200, 200), jitter=1.0))
    assert traj.radius == pytest.approx(40, abs=0.5) and traj.rev_per_s == pytest.approx(20, rel=0.01)
    assert traj.fit_rms_px == pytest.approx(1.0, abs=0.2)
    with pytest.raises(InputError) as e:
        blob_trajectory(spinning_blob((200, 200))[2:21])
    assert (e.value.what, e.value.fix) == ("only 19 events: too few to find a moving blob",
                                           "give a recording (or window) with a moving object in it")
    with pytest.raises(InputError) as e:
        blob_trajectory(spinning_blob((200, 200), ms=2))  # 4 bins of 500 µs
    assert (e.value.what, e.value.fix) == ("only 4 time bins of 500 µs hold 20+ events: cannot fit a path",
                                           "use a longer recording or a larger bin_us")


@pytest.mark.parametrize("centre, corner", [((60, 240), (0, 112)), ((580, 240), (640 - 256, 112)),
                                            ((320, 240), (320 - 128, 112)), ((320, 60), (192, 0)),
                                            ((320, 420), (192, 480 - 256))])
def test_the_spinning_dot_window_is_centred_on_the_circle_as_far_as_the_sensor_allows(tmp_path, centre, corner):
    path = write_events(tmp_path / "dot.npy", spinning_blob(centre))
    fitted = spinning_dot_input(path, window=256, format="npy")
    assert fitted.roi == (*corner, 256, 256)


def test_the_spinning_dot_window_that_the_refusal_asks_for_is_taken_and_one_less_is_not(tmp_path):
    path = write_events(tmp_path / "dot.npy", spinning_blob((320, 240), radius=100))
    with pytest.raises(InputError) as e:
        spinning_dot_input(path, window=200)
    assert e.value.what == "the circle (radius 100 px) does not fit a 200-px window"
    need_px = int(e.value.fix.removeprefix("use window >= "))
    assert 2 * (100 + 13) <= need_px <= 2 * (100 + 15) + 2  # the radius and the dot, as the docstring says
    spinning_dot_input(path, window=need_px)
    with pytest.raises(InputError):
        spinning_dot_input(path, window=need_px - 2)


def test_a_dat_file_drops_a_few_events_outside_its_sensor_and_refuses_many(tmp_path):
    """The DAT header's 304 x 240 bounds the decoding, as a RAW header's does."""
    few = tmp_path / "few.dat"
    few.write_bytes(dat_bytes([(10, 1, 2, 1), (20, 400, 2, 1), (30, 3, 4, 0)]))
    ev, info = read_events_and_info(few)
    assert ev[["x", "t"]].tolist() == [(1, 10), (3, 30)] and info.notes == ["dropped 1 events outside the sensor"]
    many = tmp_path / "many.dat"
    many.write_bytes(dat_bytes([(10 * k, 1, 300, 1) for k in range(11)]))
    refused(many, what="11 of 11 decoded events lie outside the 304x240 sensor (first: x=1, y=300)",
            fix="pass the right format= or sensor_size=(width, height)")
    assert len(read_events(many, sensor_size=(304, 301))) == 11


def test_a_time_scale_that_is_not_positive_is_refused_with_an_example():
    for bad in (0.0, -2.0):
        with pytest.raises(InputError) as e:
            fit_to_input(sample_events(10), (64, 48), time_scale=bad)
        assert (e.value.what, e.value.fix) == (f"time_scale must be positive, got {bad}",
                                               "use e.g. 10 to slow motion tenfold")


def test_a_region_with_no_event_in_it_gives_no_events_on_either_path(monkeypatch):
    """Float columns take the numpy path (the compiled pass is for integer ones); both give nothing."""
    ev = sample_events(50, size=(64, 48))
    floats = ev.astype([("x", "f8"), ("y", "f8"), ("t", "f8"), ("p", "f8")])
    for events in (ev, floats):
        out = fit_to_input(events, (128, 96), roi=(64, 48, 64, 48), out_size=16)
        assert len(out) == 0 and out.dtype == EVENT_DTYPE


def test_the_smaller_refusals_and_readings_say_exactly_what_they_did(tmp_path):
    """Survivors of the second sample (docs/mutation.md): each phrase below is what a user reads."""
    np.savez(tmp_path / "none.npz")
    refused(tmp_path / "none.npz", read=read_event_arrays, what="no 'events' array (it has nothing)",
            fix="store the events under the key 'events': write_events(path, events, **extra)")
    npy = write_events(tmp_path / "ev.npy", sample_events(20))
    assert np.array_equal(read_event_arrays(npy)["events"], sample_events(20))  # one array: the events
    with pytest.raises(InputError) as e:
        write_events(tmp_path / "x.npy", sample_events(3), truth=np.zeros(3))
    assert str(e.value.where) == str(tmp_path / "x.npy") and e.value.what == \
        "a .npy file holds one array; extra arrays truth would be lost"
    assert len(read_events(need(EVT2), format="raw")) == 539_481  # 'raw': the header picks the EVT version
    one_byte = tmp_path / "one.dat"  # the type and size bytes and one stray byte: no whole event
    one_byte.write_bytes(dat_bytes([]) + b"\x07")
    assert len(read_events(one_byte, allow_truncated=True)) == 0
    lens = (np.arange(10, dtype=np.uint16), {})
    part = dsec_file(tmp_path / "part.h5", events_x=lens, events_y=lens, events_t=lens,
                     events_p=(np.zeros(9, np.uint8), {}))
    assert refused(part, what="different lengths", fix="").fix == "the file is corrupt or was written partly; " \
        "write it again"
    t = np.array([0, 400, 1500], np.uint32)
    arrays = {f"events_{k}": (np.zeros(3, np.uint16) if k != "t" else t, {}) for k in "xytp"}
    bad = dsec_file(tmp_path / "bad.h5", ms_to_idx=(np.array([0, 1], np.uint64), {}), **arrays)
    assert refused(bad, what="", fix="").what == ("ms_to_idx does not index the events' times (it should hold, for "
                                                  "each ms, the index of the first event at or after it)")
    span = make_events([0, 1, 2], [0, 1, 2], [5, 10, 5 + 3 * 2 ** 32], [0, 1, 0])
    assert refused(tmp_path / "long.h5", read=write_events, events=span, what="", fix="").what.startswith(
        "the events span 12885 s,")  # the last event's time from the first, 3 * 2^32 µs


def test_a_library_s_message_is_kept_printable_and_short():
    from events.files import _short

    assert _short(ValueError("bad\x00byte\u00e9")) == "ValueError: bad?byte?"
    assert _short(ValueError("x" * 300)) == "ValueError: " + "x" * 148 + " ..."


def test_an_aedat4_file_needs_the_aedat_package(tmp_path, monkeypatch):
    path = tmp_path / "rec.aedat4"
    path.write_bytes(b"#!AER-DAT4.0\r\n" + bytes(64))
    monkeypatch.setitem(sys.modules, "aedat", None)
    refused(path, what="reading AEDAT 4 files needs the aedat package", fix="pip install 'snn-compile[events]'")


def test_an_hdf5_file_whose_events_are_no_arrays_is_refused_with_the_reason(tmp_path):
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "group.h5"
    with h5py.File(path, "w") as f:
        f.create_group("events/x")  # a group where DSEC has an array
        for k in "ytp":
            f.create_dataset(f"events/{k}", data=np.zeros(3, np.uint16))
    err = refused(path, what="cannot read the HDF5 file (AttributeError: 'Group' object has no attribute 'shape')",
                  fix="the file is corrupt; copy or write it again")
    assert err.fix == "the file is corrupt; copy or write it again"


def test_every_decoder_names_a_partial_word_and_gives_int64_columns_even_when_empty():
    """A stream that ends inside a word names the format and the file's byte; one without any TIME_HIGH
    word has no events (no time yet), still as int64 columns."""
    for decode, name, size in ((prophesee.decode_evt2, "EVT2", 4), (prophesee.decode_evt21, "EVT21", 8)):
        with pytest.raises(prophesee.FormatError) as e:
            decode(bytes(size + 1), offset=100)
        assert e.value.what == (f"the {name} data is {size + 1} bytes, not a whole number of {size}-byte words "
                                f"(the last 1 bytes after byte {100 + size} are a partial word)")
    no_time = np.array([(0x0 << 12) | 9, (0x2 << 12) | 7], "<u2").tobytes()  # ADDR_Y, ADDR_X: no TIME_HIGH
    assert [(len(c), c.dtype) for c in prophesee.decode_evt3(no_time)] == [(0, np.dtype(np.int64))] * 4


def test_a_declared_format_s_refusals_name_the_file_and_info_refuses_a_cut_file(tmp_path):
    with pytest.raises(InputError) as e:
        read_events(need(SEA), format="evt4")
    assert str(e.value.where) == str(SEA) and e.value.what == "unknown event-file format 'evt4'"
    cut = tmp_path / "cut.raw"
    cut.write_bytes(need(EVT3).read_bytes()[:-1])
    refused(cut, read=read_events_and_info, what="not a whole number of 2-byte words", fix="the file is truncated: "
            "copy it again, or pass allow_truncated=True to read the whole words")


def test_an_npy_array_that_is_no_event_table_and_a_declared_evt21_file(tmp_path):
    for shape in ((2, 3), (5,)):
        np.save(tmp_path / "odd.npy", np.zeros(shape, np.int64))
        refused(tmp_path / "odd.npy", what=f"the .npy file holds an array of shape {shape} and dtype int64",
                fix="store a structured array (x, y, t, p) or an (N, 4) table of x, y, t (µs), p")
    ev = sample_events(300, size=(640, 480))
    path = tmp_path / "v.raw"
    path.write_bytes(evt21_bytes(ev))
    assert len(read_events(path, format="evt21")) == 300
    with pytest.raises(InputError) as e:
        fit_to_input(np.zeros(3), (64, 48))
    assert e.value.what.startswith("events to fit: expected a structured numpy array")


_UNPICKLED = []


def _unpickled():
    _UNPICKLED.append(True)
    return 0


class _Payload:
    """Unpickled, it calls ``_unpickled``: what a crafted .npy of an object array could run."""

    def __reduce__(self):
        return _unpickled, ()


def test_an_npy_of_pickled_objects_is_refused_without_unpickling_them(tmp_path):
    """An .npy (or a member of an .npz) can hold pickles, and unpickling runs whatever the file's author chose:
    the reader refuses object arrays by their header, before any of them is unpickled."""
    payload = np.array([_Payload()], dtype=object)
    np.save(tmp_path / "crafted.npy", payload, allow_pickle=True)
    np.savez(tmp_path / "crafted.npz", events=payload)
    for path in (tmp_path / "crafted.npy", tmp_path / "crafted.npz"):
        e = refused(path, what="holds Python objects (object), which are not read: unpickling them would run code "
                    "from the file", fix="store a structured array (x, y, t, p) of numbers, e.g. with write_events()")
        assert _UNPICKLED == [], f"a pickle in {path.name} was run"
        assert e.fix == "store a structured array (x, y, t, p) of numbers, e.g. with write_events()"


@pytest.mark.parametrize("header", [b"% evt 3.0\n% end\n", b"% format EVT3;height=720;width=1280\n% end\n",
                                    b"% date 2023-01-01\n% format EVT21;height=720;width=1280\n% end\n"])
def test_a_raw_header_with_either_line_is_a_raw_file_whatever_its_suffix(header):
    """OpenEB writes '% evt 3.0' (older) or '% format EVT3;...' (newer), or both: either line alone makes a
    RAW file, also under a suffix that says nothing (a DAT header has neither line)."""
    assert detect_format(Path("recording.bin"), head=header) == "raw"
    assert detect_format(Path("recording.bin"), head=b"% Date 2023-01-01\n% Height 480\n") == "dat"


def test_an_aedat_2_or_3_file_and_a_missing_file_are_refused_with_their_exact_words(tmp_path):
    with pytest.raises(InputError) as e:
        detect_format(Path("old.aedat"), head=b"#!AER-DAT2.0\r\n# This is a raw AE data file\r\n")
    assert (e.value.what, e.value.fix) == (
        "this is an AEDAT 2/3 file (jAER / cAER); only AEDAT 4 is read",
        "convert it to AEDAT 4 with DV (dv-processing's convert tool), or export it to .npy")
    missing = tmp_path / "nowhere.raw"
    with pytest.raises(InputError) as e:
        read_events(missing)
    assert (e.value.what, e.value.fix) == ("no such event file",
                                           "check the path (relative paths start from the working directory)")
    assert str(missing) in str(e.value)


# ----------------------------------------------------------------------------- the third sample's survivors

def test_a_raw_file_declared_evt21_whose_header_says_evt3_is_refused_with_the_header_s_word():
    """The header (Prophesee's) says '% evt 3.0'; a user who declares EVT 2.1 is told so, not decoded as 3.0."""
    path = need(EVT3)
    with pytest.raises(InputError) as e:
        read_events(path, format="evt21")
    assert (e.value.what, e.value.fix) == ("declared format evt21 but the file's header says evt3",
                                           "pass format='evt3' (or leave format= out to follow the header)")


def test_describe_gives_the_path_it_was_given_and_the_raw_header_s_own_lines():
    """The header as Prophesee wrote it: each '% key value' line before the data, read here by hand."""
    path = need(EVT3)
    lines = path.read_bytes()[:4096].split(b"\n")
    fields = {}
    for line in lines:
        if not line.startswith(b"% "):
            break
        key, value = line[2:].decode("latin-1").split(" ", 1)
        fields[key] = value
    assert len(fields) == 7 and fields["evt"] == "3.0"
    info = describe(path)
    assert (info.path, info.header) == (str(path), fields)


def test_a_cut_npy_body_is_refused_in_numpy_s_own_words(tmp_path):
    """Five bytes cut from the last event: the header still fits the file, numpy's reader finds 9 of 10 events."""
    from events.files import write_events

    path = write_events(tmp_path / "cut.npy", sample_events(10))
    path.write_bytes(path.read_bytes()[:-5])
    with pytest.raises(InputError) as e:
        read_events(path)
    assert (e.value.what, e.value.fix) == (
        "cannot read the .npy file (ValueError: Failed to read all data for array. Expected (10,) = 10 elements, "
        "could only read 9 elements. (file seems not fully written?))",
        "the file is truncated or not a numpy array; write it again with write_events()")


def test_an_aedat4_stream_without_a_size_and_without_events_says_its_size_is_unknown(tmp_path, monkeypatch):
    """Nothing states the size and no event gives one: 'unknown', as for every other format."""
    import events.files as files

    path = tmp_path / "rec.aedat4"
    path.write_bytes(b"#!AER-DAT4.0\r\n" + bytes(64))
    monkeypatch.setattr(files, "_read_aedat4", lambda p: (np.zeros(0, EVENT_DTYPE), None))
    info = describe(path)
    assert (info.format, info.sensor_size, info.size_source, info.n_events) == ("aedat4", None, "unknown", 0)
    empty = files.write_events(tmp_path / "empty.npy", np.zeros(0, EVENT_DTYPE))
    assert describe(empty).size_source == "unknown"


def test_simultaneous_events_keep_their_order_through_an_hdf5_file(tmp_path):
    """Written out of time order with many events per µs: read back sorted by time, and within each µs in the
    order they were given (x numbers them here). An unstable sort of 5,000 such events reorders them."""
    from events.files import write_events

    rng = np.random.default_rng(3)
    n = 5000
    t = rng.integers(0, 50, n)
    ev = np.zeros(n, EVENT_DTYPE)  # not make_events, which would sort them
    ev["x"], ev["y"], ev["t"], ev["p"] = np.arange(n) % 4096, np.arange(n) // 4096, t, rng.integers(0, 2, n)
    back = read_events(write_events(tmp_path / "ties.h5", ev))
    assert np.all(np.diff(back["t"]) >= 0) and len(back) == n
    order = back["x"].astype(np.int64) + 4096 * back["y"].astype(np.int64)  # each event's place in the input
    same_t = back["t"][1:] == back["t"][:-1]
    assert same_t.sum() == n - 50 and np.all(np.diff(order)[same_t] > 0)
    assert sorted(order.tolist()) == list(range(n))
