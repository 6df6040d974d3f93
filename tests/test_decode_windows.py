"""The per-window decoders of ``pinball_model.decode`` against their single-recording twins: on spikes built by
hand, both give the decode worked out below; on the network's own output, each per-window decoder gives, window
by window, what its twin gives on ``rec.window(a, b)``, with every branch (WTA, DS fallback, silence) taken."""

from __future__ import annotations

import numpy as np
import pytest

from pinball_model import DIRECTIONS, build_pinball
from pinball_model.decode import (ball_position, ball_positions, coarse_direction, coarse_directions, ds_counts,
                                  ds_counts_by_window, ds_sizes_for, readout_angle, readout_angles, readout_counts,
                                  readout_counts_by_window, winning_direction, winning_directions, winning_mfr,
                                  winning_mfrs, wta_counts, wta_counts_by_window)
from snn_graph import Recording

from test_decoding import make_rec  # the sP network's populations with the given spikes

SIZES = ds_sizes_for(3)


def per_window(rec: Recording, edges: np.ndarray) -> dict:
    """Every per-window decoder's answer, one entry per window."""
    wta, ds = wta_counts_by_window(rec, edges), ds_counts_by_window(rec, edges)
    readout = readout_counts_by_window(rec, edges)
    x, y, n = ball_positions(rec, edges)
    return {"wta": wta, "ds": ds, "readout": readout, "winning": winning_directions(ds),
            "coarse": coarse_directions(wta, ds), "coarse_wta_only": coarse_directions(wta),
            "angle": readout_angles(readout), "x": x, "y": y, "n_filter": n,
            "mfr": winning_mfrs(wta, ds, SIZES, edges[:-1], edges[1:])}


def twins(rec: Recording, edges: np.ndarray) -> dict:
    """The single-recording decoders applied to each window, in the per-window decoders' conventions
    (-1 for None, nan for None)."""
    out: dict = {k: [] for k in ("wta", "ds", "readout", "winning", "coarse", "coarse_wta_only", "angle", "x", "y",
                                 "n_filter", "mfr")}
    for a, b in zip(edges[:-1], edges[1:]):
        w = rec.window(int(a), int(b))
        out["wta"].append(wta_counts(w))
        out["ds"].append([ds_counts(w)[d] for d in DIRECTIONS])
        out["readout"].append(readout_counts(w))
        for key, v in (("winning", winning_direction(w)), ("coarse", coarse_direction(w)),
                       ("coarse_wta_only", coarse_direction(w, fallback_ds=False))):
            out[key].append(-1 if v is None else v)
        ang = readout_angle(w)
        out["angle"].append(np.nan if ang is None else ang)
        pos = ball_position(w)
        out["x"].append(np.nan if pos is None else pos[0])
        out["y"].append(np.nan if pos is None else pos[1])
        out["n_filter"].append(len(w.times("filter_map")))
        out["mfr"].append(winning_mfr(w, SIZES))
    return {k: np.array(v) for k, v in out.items()}


def assert_agree(got: dict, want: dict):
    for k in ("wta", "ds", "readout", "winning", "coarse", "coarse_wta_only", "n_filter"):
        assert np.array_equal(got[k], want[k]), k
    for k in ("angle", "x", "y", "mfr"):  # the same arithmetic up to summation order: to the last bits
        assert np.array_equal(np.isnan(got[k]), np.isnan(want[k])), k
        assert np.allclose(got[k], want[k], rtol=1e-12, atol=1e-9, equal_nan=True), k


# windows [0, 10), [10, 20), [20, 20) (empty), [20, 40)
EDGES = np.array([0, 10, 20, 20, 40])
HAND = make_rec({
    # 0: WTA units 2 (90°) x2 and 5 (225°) x1; 1: silent; 3: units 1 (45°) and 3 (135°) once each, a tie
    "ds_wta": ([1, 2, 3, 25, 30], [2, 2, 5, 1, 3]),
    # 0: ds_90 x3, ds_0 x1; 1: ds_225 x2, ds_0 x1; 3: ds_45 and ds_135 once each, a tie
    "ds_90": ([1, 4, 8], [0, 3, 7]), "ds_0": ([5, 12], [1, 1]), "ds_225": ([11, 15], [2, 9]),
    "ds_45": ([22], [0]), "ds_135": ([33], [4]),
    # 0: neurons 35 (350°) and 1 (10°): 0°; 1: neuron 9 alone: 90°; 3: neurons 0 and 9 equally: 45°
    "angle_readout": ([2, 3, 14, 21, 26], [35, 1, 9, 0, 9]),
    # 0: cells (20, 30) x3 and (22, 30) x1: centroid (20.5, 30) -> input pixel (41, 60); 3: cell (10, 5) -> (20, 10)
    "filter_map": ([1, 2, 3, 4, 35], [30 * 64 + 20] * 3 + [30 * 64 + 22, 5 * 64 + 10]),
}, 40)


def test_hand_built_windows_decode_as_worked_out():
    want = {"wta": [[0, 0, 2, 0, 0, 1, 0, 0], [0] * 8, [0] * 8, [0, 1, 0, 1, 0, 0, 0, 0]],
            "ds": [[1, 0, 3, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 2, 0, 0], [0] * 8, [0, 1, 0, 1, 0, 0, 0, 0]],
            "winning": [90, 225, -1, 45],  # ties: the first in DIRECTIONS order
            "coarse": [90, 225, -1, 45],  # window 1: the WTA is silent, the DS populations decide
            "coarse_wta_only": [90, -1, -1, 45],
            "angle": [0.0, 90.0, np.nan, 45.0],
            "x": [41.0, np.nan, np.nan, 20.0], "y": [60.0, np.nan, np.nan, 10.0], "n_filter": [4, 0, 0, 1],
            # spikes of the winner / its neurons / the window's seconds
            "mfr": [3 / SIZES[90] / 0.010, 2 / SIZES[225] / 0.010, 0.0, 1 / SIZES[45] / 0.020]}
    got, single = per_window(HAND, EDGES), twins(HAND, EDGES)
    assert list(DIRECTIONS) == [0, 45, 90, 135, 180, 225, 270, 315]  # the column order the counts above use
    for name, decoded in (("per window", got), ("single recording", single)):
        for k, v in want.items():
            v = np.asarray(v, np.float64)
            g = np.asarray(decoded[k], np.float64)
            assert g.shape == v.shape, (name, k)
            # 0° and 360° are one angle: compare angles on the circle
            if k == "angle":
                g = np.where(np.isnan(g), np.nan, (g + 180.0) % 360.0 - 180.0)
                v = np.where(np.isnan(v), np.nan, (v + 180.0) % 360.0 - 180.0)
            assert np.allclose(g, v, rtol=1e-12, atol=1e-9, equal_nan=True), (name, k, g, v)


@pytest.fixture(scope="module")
def network_runs():
    """Two discs (45° at 500 px/s, 180° at 1000 px/s) through AECP into the paper's network; window edges:
    the packages' releases, each window also split at its middle, with an empty window and the run's end."""
    from backends import compile
    from events.packaging import AECP, delivered, package
    from events.synthetic import moving_disc

    program = compile(build_pinball(), "torch")
    runs = []
    for angle, speed in ((45, 500.0), (180, 1000.0)):
        ev, dur_ms = moving_disc(angle, speed, radius=7.5)
        pk = package(ev, AECP(500, 16.7))
        n_steps = int(np.ceil(dur_ms)) + 30
        program.reset()
        rec = program.run(delivered(pk, "release"), float(n_steps))
        rel = np.array([p.t_end_us // 1000 for p in pk], np.int64)
        mids = (rel[:-1] + rel[1:]) // 2
        edges = np.sort(np.concatenate([[0], rel, mids, rel[len(rel) // 2:len(rel) // 2 + 1], [n_steps]]))
        runs.append((rec, edges))
    return runs


def test_each_per_window_decoder_is_its_twin_window_by_window(network_runs):
    branches = {"wta": 0, "ds_fallback": 0, "silent": 0, "readout": 0, "ball": 0, "empty": 0}
    for rec, edges in network_runs:
        got, want = per_window(rec, edges), twins(rec, edges)
        assert_agree(got, want)
        fired = got["wta"].max(axis=1) > 0
        branches["wta"] += int(fired.sum())
        branches["ds_fallback"] += int((~fired & (got["ds"].max(axis=1) > 0)).sum())
        branches["silent"] += int((got["coarse"] < 0).sum())
        branches["readout"] += int(np.isfinite(got["angle"]).sum())
        branches["ball"] += int(np.isfinite(got["x"]).sum())
        branches["empty"] += int((np.diff(edges) == 0).sum())
        # the spikes are all counted once: windows tile the run
        assert got["wta"].sum() == len(rec.times("ds_wta")) and got["n_filter"].sum() == len(rec.times("filter_map"))
    # every branch of the decoders is compared, not only the easy one
    print("windows per branch", branches)
    assert all(n > 0 for n in branches.values()), branches
    assert branches["wta"] >= 10 and branches["readout"] >= 10
