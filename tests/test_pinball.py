"""The sP network of the paper on the reference simulator."""

import numpy as np
import pytest

from backends.reference import ReferenceProgram
from conftest import run_in_packages
from pinball_model import DIRECTIONS, DS_POPULATIONS, build_pinball, load_pinball
from pinball_model.builder import segment_geometry
from pinball_model.decode import angle_error, ds_counts, readout_angle, readout_peaks, winning_direction
from events.synthetic import moving_disc

PAPER_COUNTS = {"input": 16384, "filter_map": 4096, "segment_map": 484, "ds_wta": 8, "angle_readout": 36}


@pytest.fixture(scope="module")
def program():
    return ReferenceProgram(load_pinball())


def test_neuron_counts_are_the_papers():
    g = load_pinball()
    assert g.n_neurons == 24620
    for name, n in PAPER_COUNTS.items():
        assert g.populations[name].size == n
    assert sum(g.populations[n].size for n in DS_POPULATIONS) == 3612
    assert [g.populations[f"ds_{a}"].size for a in DIRECTIONS] == [462, 441] * 4


def test_synaptic_delays_are_the_papers():
    g = load_pinball()
    delay = {(p.pre, p.post, p.receptor): p.delay for p in g.projections}
    assert delay[("input", "filter_map", "excitatory")] == 1
    assert delay[("filter_map", "segment_map", "excitatory")] == 1
    for a in DIRECTIONS:
        assert delay[("segment_map", f"ds_{a}", "facilitation")] == 2
        assert delay[("segment_map", f"ds_{a}", "trigger")] == 1
        assert delay[(f"ds_{a}", "ds_wta", "excitatory")] == 1
        assert delay[(f"ds_{a}", "angle_readout", "excitatory")] == 1


@pytest.mark.parametrize("rf", [3, 5, 7, 9, 11])
def test_rf_size_variants_tile_the_filter_map(rf):
    g = build_pinball(rf_size=rf)
    n, pad = segment_geometry(64, rf)
    assert g.populations["segment_map"].shape == (n, n)
    assert n * rf == 64 + sum(pad) and n * rf - rf < 64
    assert g.populations["ds_0"].shape == (n, n - 1) and g.populations["ds_45"].shape == (n - 1, n - 1)


@pytest.mark.parametrize("sigma", [10, 30, 50, 150])
def test_sigma_variants_change_only_the_readout_weights(sigma):
    g, base = build_pinball(sigma_deg=sigma), build_pinball()
    changed = [p.label for p, q in zip(g.projections, base.projections) if p != q]
    if sigma == 30:
        assert changed == []
    else:
        assert changed == [f"ds_{a}->angle_readout" for a in DIRECTIONS]


CASES = [(speed, angle) for speed in (200, 500, 1000) for angle in DIRECTIONS]


@pytest.mark.parametrize("speed, angle", CASES)
def test_matching_ds_population_wins_and_readout_points_the_way(program, speed, angle):
    events, duration = moving_disc(angle, speed, radius=15.0)
    rec = program.run(events, duration)
    counts = ds_counts(rec)
    print(f"{speed} px/s {angle} deg: DS {counts}, readout peaks {readout_peaks(rec)}, "
          f"vector {readout_angle(rec):.1f}")
    assert winning_direction(rec) == angle, counts
    peaks = readout_peaks(rec)
    assert peaks and max(angle_error(p, angle) for p in peaks) <= 20, peaks
    assert angle_error(readout_angle(rec), angle) <= 20


def test_no_input_no_spikes(program):
    rec = program.run(None, 50)
    assert sum(rec.counts().values()) == 0


def test_streaming_in_packages_equals_one_run(program):
    events, duration = moving_disc(45, 1000)
    whole = program.run(events, duration)
    joined = run_in_packages(program, events, duration, seed=0)
    assert sum(whole.counts().values()) > 1000
    assert joined.same_spikes(whole)
