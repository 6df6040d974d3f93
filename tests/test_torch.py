"""The torch backend against the reference: exact in float64, close in float32."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from backends.torch import TorchProgram  # noqa: E402
from conftest import EQUIVALENCE_INPUTS as INPUTS  # noqa: E402
from conftest import run_in_packages  # noqa: E402
from pinball_model import DIRECTIONS, ds_name  # noqa: E402
from events.synthetic import moving_disc  # noqa: E402
from snn_graph import GraphError  # noqa: E402


@pytest.fixture(scope="module")
def graph(pinball_graph):
    return pinball_graph


@pytest.fixture(scope="module")
def reference(reference_recordings):
    return reference_recordings


@pytest.fixture(scope="module")
def float64(graph):
    prog = TorchProgram(graph, dtype="float64")
    return {name: prog.run(ev, dur) for name, (ev, dur) in INPUTS.items()}


def test_inputs_are_long_enough():
    assert all(dur >= 2000 for _, dur in INPUTS.values())


def assert_spike_identical(ref, got):
    """Every population: the same spike times and indices, in the same order."""
    assert set(got.spikes) == set(ref.spikes)
    for pop in ref.spikes:
        assert np.array_equal(ref.times(pop), got.times(pop)), pop
        assert np.array_equal(ref.indices(pop), got.indices(pop)), pop


@pytest.mark.parametrize("name", list(INPUTS))
def test_float64_is_spike_identical_to_the_reference(reference, float64, name):
    ref, got = reference[name], float64[name]
    assert_spike_identical(ref, got)
    counts = ref.counts()
    layers = ["input", "filter_map", "segment_map", "ds_wta", "angle_readout"]
    assert all(counts[p] > 0 for p in layers), counts  # every layer active: the comparison is not vacuous
    assert sum(counts[ds_name(a)] for a in DIRECTIONS) > 1000


def windows_direction(rec, duration, width=16.7):
    """Most active DS population per 16.7 ms window (None where all are silent)."""
    out = []
    for k in range(int(duration // width)):
        lo, hi = int(round(k * width)), int(round((k + 1) * width))
        c = [int(((rec.times(ds_name(a)) >= lo) & (rec.times(ds_name(a)) < hi)).sum()) for a in DIRECTIONS]
        out.append(int(np.argmax(c)) if max(c) else None)
    return out


def test_float32_is_close_to_float64(graph, float64):
    """Bounds: float32 rounds each operation to 2^-24 relative; a spike can only
    move where a current or potential lies within that of a threshold, which is
    rare, but one moved spike can shift a burst. We allow 2 % per population on
    counts and 95 % agreement of the decoded direction per 16.7 ms window."""
    prog = TorchProgram(graph, dtype="float32")
    for name, (ev, dur) in INPUTS.items():
        assert_float32_close(prog.run(ev, dur), float64[name], dur, name)


def assert_float32_close(got, want, dur, name):
    """The float32 bounds of test_float32_is_close_to_float64 (see its docstring)."""
    gc, wc = got.counts(), want.counts()
    rel = {p: abs(gc[p] - wc[p]) / max(wc[p], 1) for p in wc}
    a, b = windows_direction(got, dur), windows_direction(want, dur)
    decided = [(x, y) for x, y in zip(a, b) if x is not None or y is not None]
    agreement = np.mean([x == y for x, y in decided]) if decided else 1.0
    print(f"{name}: max count error {max(rel.values()):.4f}, direction agreement {agreement:.3f} "
          f"over {len(decided)} windows, identical spikes: {got.same_spikes(want)}")
    assert max(rel.values()) <= 0.02, rel
    assert agreement >= 0.95


def test_batched_streams_equal_separate_runs(graph):
    names = ["ball 0", "ball 135", "noise"]
    dur = 600.0
    inputs = [INPUTS[n][0][INPUTS[n][0]["t"] < dur * 1000] for n in names]
    single = TorchProgram(graph)
    alone = [single.run(ev, dur) for ev in inputs]
    batched = TorchProgram(graph, batch=3).run(inputs, dur)
    assert len(batched) == 3
    for a, b in zip(alone, batched):
        assert a.same_spikes(b)
    assert not alone[0].same_spikes(alone[1])  # different inputs really differ


def test_streaming_packages_equal_one_run(graph):
    events, duration = moving_disc(225, 500)
    prog = TorchProgram(graph)
    whole = prog.run(events, duration)
    assert run_in_packages(prog, events, duration, seed=7).same_spikes(whole)


def test_window_length_does_not_change_the_result(graph, reference):
    ev, dur = INPUTS["ball 90"]
    tiny = TorchProgram(graph, chunk_elements=16384 * 7)  # windows of 7 steps
    assert tiny.chunk == 7
    assert tiny.run(ev, dur).same_spikes(reference["ball 90"])


@pytest.mark.parametrize("name", ["ball 45", "ball 180", "noise"])
def test_torch_cells_match_without_the_cpu_kernel(graph, reference, name):
    """The Norse-style cells of backends/torch/cells.py (what CUDA runs), on the CPU."""
    ev, dur = INPUTS[name]
    prog = TorchProgram(graph, kernel="torch")
    assert not any(s.fused for s in prog.stages)
    assert prog.run(ev, dur).same_spikes(reference[name])


def test_structured_connectivity_matches(graph, reference):
    """The convolution / shifted-crop path (the CUDA default) on the CPU."""
    ev, dur = INPUTS["ball 315"]
    prog = TorchProgram(graph, connectivity="structured", kernel="torch")
    got = prog.run(ev, dur)
    want = reference["ball 315"]
    assert got.counts() == want.counts()
    assert got.same_spikes(want)


def test_clear_errors_for_bad_options(graph):
    with pytest.raises(GraphError, match="unknown dtype"):
        TorchProgram(graph, dtype="float16")
    with pytest.raises(GraphError, match="unknown kernel"):
        TorchProgram(graph, kernel="fpga")
    if not torch.cuda.is_available():
        with pytest.raises(GraphError, match="no CUDA GPU"):
            TorchProgram(graph, device="cuda")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU on this machine")
def test_cuda_float64_is_spike_identical_to_the_reference(graph, reference):
    """float64 on CUDA (its defaults: structured connectivity, the torch cells) runs the same
    operations as the CPU paths that are spike-identical to the reference above
    (test_structured_connectivity_matches, test_torch_cells_match_without_the_cpu_kernel),
    so it must be spike-identical too, not merely close."""
    for name in ("ball 45", "noise"):
        ev, dur = INPUTS[name]
        prog = TorchProgram(graph, device="cuda", dtype="float64")
        assert prog.device.type == "cuda" and prog.connectivity == "structured" and prog.kernel == "torch"
        assert_spike_identical(reference[name], prog.run(ev, dur))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU on this machine")
def test_cuda_float32_is_close_to_float64(graph, float64):
    """float32 only: a tolerance, the same bounds as on the CPU (test_float32_is_close_to_float64)."""
    ev, dur = INPUTS["ball 45"]
    got = TorchProgram(graph, device="cuda", dtype="float32").run(ev, dur)
    assert_float32_close(got, float64["ball 45"], dur, "ball 45 (cuda float32)")
