"""Event packaging: CTI, constant count, AECP; batch and streaming agree."""

import numpy as np
import pytest

from snn_graph.program import make_events
from events.packaging import AECP, CTI, ConstantCount, StreamPackager, delivered, package


def stream(seed=0):
    """A slow phase (1 event/ms) then a fast burst (100 events/ms), mixed polarity."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([np.sort(rng.integers(0, 50_000, 50)), 50_000 + np.sort(rng.integers(0, 10_000, 1000))])
    n = len(t)
    return make_events(rng.integers(0, 128, n), rng.integers(0, 128, n), t, rng.integers(0, 2, n))


def test_cti_cuts_on_the_time_grid():
    ev = stream()
    pk = package(ev, CTI(10.0))
    assert [p.t_start_us for p in pk[:6]] == [0, 10_000, 20_000, 30_000, 40_000, 50_000]
    assert sum(len(p) for p in pk) == len(ev)
    for p in pk:
        assert (p.events["t"] >= p.t_start_us).all() and (p.events["t"] < p.t_end_us).all()


def test_aecp_closes_by_count_when_fast_and_by_time_when_slow():
    ev = stream()
    pos = ev[ev["p"] == 1]
    pk = package(ev, AECP(n_evt=100, dt_max_ms=16.7))
    assert sum(len(p) for p in pk) == len(pos)  # positive only
    assert all((p.events["p"] == 1).all() for p in pk)
    slow = [p for p in pk if p.t_end_us <= 50_000]
    fast = [p for p in pk[:-1] if p.t_start_us >= 50_000]  # the last one is the stream's remainder
    assert slow and all(abs(p.duration_ms - 16.7) < 1e-9 and len(p) < 100 for p in slow)
    assert len(fast) >= 3 and all(len(p) == 100 and p.duration_ms < 16.7 for p in fast)


def test_constant_count_packages():
    ev = stream()
    pk = package(ev, ConstantCount(n_evt=64))
    assert all(len(p) == 64 for p in pk[:-1]) and 0 < len(pk[-1]) <= 64
    assert sum(len(p) for p in pk) == len(ev)


@pytest.mark.parametrize("packer", [CTI(20.0, True), ConstantCount(50), AECP(500, 16.7), AECP(40, 5.0)])
def test_streaming_gives_the_batch_packages(packer):
    ev = stream(3)
    batch = package(ev, packer, t_end_us=61_000)
    rng = np.random.default_rng(1)
    s, got, t = StreamPackager(packer), [], 0
    cuts = np.sort(rng.integers(0, 61_000, 40))
    for c in list(cuts) + [61_000]:  # chunks as they would arrive, each complete up to its time
        chunk = ev[(ev["t"] >= t) & (ev["t"] < c)]
        got += s.feed(chunk, int(c))
        t = c
    got += s.flush(61_000)
    assert [(p.t_start_us, p.t_end_us, len(p)) for p in got] == [(p.t_start_us, p.t_end_us, len(p)) for p in batch]


def test_delivery_stamps_events_at_package_close():
    ev = stream()
    pk = package(ev, AECP(100, 16.7))
    rel = delivered(pk, "release")
    assert len(rel) == sum(len(p) for p in pk)
    assert set(np.unique(rel["t"])) <= {p.t_end_us for p in pk}
    assert np.array_equal(np.sort(delivered(pk, "original")["t"]), np.sort(ev[ev["p"] == 1]["t"]))
    with pytest.raises(ValueError):
        AECP(0, 10.0)


@pytest.mark.parametrize("compiled", [True, False])
def test_positive_only_packages_hold_the_on_events_in_order(monkeypatch, compiled):
    from events import packaging

    if not compiled:
        monkeypatch.setattr(packaging, "_copy_on", None)
    ev = stream(5)
    s, got = StreamPackager(AECP(n_evt=37, dt_max_ms=3.0)), []
    for lo in range(0, len(ev), 97):  # chunks that straddle packages and grow the store
        got += s.feed(ev[lo:lo + 97], int(ev["t"][min(lo + 97, len(ev)) - 1]))
    got += s.flush(61_000)
    on = ev[ev["p"] == 1]
    out = np.concatenate([p.events for p in got])
    assert out.dtype == ev.dtype and len(out) == len(on) and (out == on).all()
    assert all(len(p) <= 37 for p in got) and sum(len(p) == 37 for p in got) >= 10
