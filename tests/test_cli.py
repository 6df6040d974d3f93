import subprocess
import sys

import numpy as np
import pytest

from pinball_model import PINBALL_YAML
from events.synthetic import moving_disc
from snn_compile.cli import main
from snn_graph import GraphError, Recording


def test_summary_reports_the_papers_counts(capsys):
    assert main([str(PINBALL_YAML), "--summary"]) == 0
    out = capsys.readouterr().out
    assert "24,620 neurons" in out
    for line in ("input              128x128  SpikeSource    16,384", "filter_map           64x64  LIF             4,096",
                 "segment_map          22x22  LIF               484", "ds_0                 22x21  TDE               462",
                 "ds_45                21x21  TDE               441", "ds_wta                   8  LIF                 8",
                 "angle_readout           36  LIF                36"):
        assert line in out
    assert "Conv2d" in out and "36,481" in out  # 3x3 kernel over 64x64 outputs minus the padded edge


def test_run_writes_spikes_per_population(tmp_path, capsys):
    events, duration = moving_disc(0, 1000)
    np.save(tmp_path / "ev.npy", events)
    out = tmp_path / "spikes.npz"
    assert main([str(PINBALL_YAML), "--target", "reference", "--duration", str(duration),
                 "--input", str(tmp_path / "ev.npy"), "--out", str(out), "--no-progress"]) == 0
    with np.load(out) as z:
        assert {"ds_0.times", "ds_0.indices", "input.times", "angle_readout.indices"} <= set(z.files)
        assert z["ds_0.times"].dtype.kind == "i" and len(z["ds_0.times"]) > len(z["ds_180.times"])
    assert Recording.from_npz(out).counts()["ds_0"] > 0
    assert "ds_0" in capsys.readouterr().out


def test_unknown_target_lists_the_known_ones(capsys):
    assert main([str(PINBALL_YAML), "--target", "loihi", "--duration", "10"]) == 2
    err = capsys.readouterr().err
    assert "unknown target 'loihi'" in err and "reference" in err


def test_bad_files_give_one_clear_line_not_a_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("populations:\n  a: {shape: [2], model: LIF, params: {tau: 3}}\nprojections: []\n")
    r = subprocess.run([sys.executable, "-m", "snn_compile.cli", str(bad), "--summary"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{bad}:2: population 'a': unknown LIF parameter 'tau'" in r.stderr
    corrupt = tmp_path / "ev.npy"
    corrupt.write_bytes(b"not an npy file")
    r = subprocess.run([sys.executable, "-m", "snn_compile.cli", str(PINBALL_YAML), "--target", "reference",
                        "--duration", "5", "--input", str(corrupt)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "cannot read" in r.stderr


def test_event_table_input_is_accepted(tmp_path):
    table = np.array([[64, 64, 0, 1], [65, 64, 10, 1]], dtype=np.int64)
    np.save(tmp_path / "t.npy", table)
    assert main([str(PINBALL_YAML), "--target", "reference", "--duration", "5", "--input",
                 str(tmp_path / "t.npy"), "--no-progress"]) == 0


def test_pinball_demo_runs_one_direction(capsys):
    from snn_compile.pinball_cli import main as pinball

    assert pinball(["demo", "--direction", "90", "--speed", "1000"]) == 0
    assert "1/1 directions decoded correctly" in capsys.readouterr().out


def test_torch_target_from_the_cli(tmp_path, capsys):
    events, duration = moving_disc(90, 1000)
    np.save(tmp_path / "ev.npy", events)
    outs = {}
    for dtype in ("float64", "float32"):
        out = tmp_path / f"{dtype}.npz"
        assert main([str(PINBALL_YAML), "--target", "torch", "--dtype", dtype, "--duration", str(duration),
                     "--input", str(tmp_path / "ev.npy"), "--out", str(out), "--no-progress"]) == 0
        outs[dtype] = Recording.from_npz(out)
    ref = tmp_path / "ref.npz"
    assert main([str(PINBALL_YAML), "--target", "reference", "--duration", str(duration),
                 "--input", str(tmp_path / "ev.npy"), "--out", str(ref), "--no-progress"]) == 0
    assert Recording.from_npz(ref).same_spikes(outs["float64"])
    assert outs["float32"].counts()["ds_90"] > 0


def test_options_a_target_does_not_take_are_refused(capsys):
    assert main([str(PINBALL_YAML), "--target", "reference", "--dtype", "float32", "--duration", "5"]) == 2
    assert "has no option 'dtype'" in capsys.readouterr().err


def test_cuda_without_a_gpu_is_a_clear_error(capsys):
    import pytest
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert main([str(PINBALL_YAML), "--target", "torch", "--device", "cuda", "--duration", "5"]) == 2
    assert "no CUDA GPU" in capsys.readouterr().err


def test_check_compares_targets_per_population(capsys):
    assert main([str(PINBALL_YAML), "--check", "reference,torch,torch:float32,brian2,norse", "--duration", "150",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "all exact targets are spike-identical to reference" in out
    line = next(l for l in out.splitlines() if l.startswith("ds_45"))
    assert line.count("=") == 5  # identical on every target


def test_check_fails_when_an_exact_target_differs(monkeypatch, capsys):
    import backends.equivalence as check
    from backends.reference import ReferenceProgram
    from pinball_model import build_pinball

    real = check.compile

    def fake(graph, target, **options):
        if target == "torch":  # a "port" with a wrong trigger weight
            return ReferenceProgram(build_pinball(trigger_weight=0.19))
        return real(graph, target, **options)

    monkeypatch.setattr(check, "compile", fake)
    assert main([str(PINBALL_YAML), "--check", "reference,torch", "--duration", "150", "--no-progress"]) == 1
    out = capsys.readouterr().out
    assert "NOT EQUIVALENT" in out and "torch differs on ds_" in out and "cos 0." in out


VARIANTS = {"torch": True, "torch:cpu": True, "torch:float64": True, "brian2": True, "brian2:runtime": True,
            "brian2:numpy": True, "brian2:cython": True, "brian2:cpp_standalone": True, "lava": True,
            "torch:float32": False, "torch:cuda": False, "reference:fixed": False}


def test_check_fails_on_any_difference_of_a_target_that_claims_exactness(monkeypatch, capsys):
    """Whatever the variant label: every variant that claims spike identity fails --check when its spikes
    differ by one; the approximate ones are only reported."""
    import backends.equivalence as check
    from backends.reference import ReferenceProgram

    class OneSpikeOff(ReferenceProgram):
        def run(self, events, duration_ms):
            rec = super().run(events, duration_ms)
            t, i = rec.spikes["ds_45"]
            rec.spikes["ds_45"] = (t[1:], i[1:])
            return rec

    for spec, exact in VARIANTS.items():
        monkeypatch.setattr(check, "compile", lambda graph, target, **options: (
            ReferenceProgram(graph) if target == "reference" and "precision" not in options else OneSpikeOff(graph)))
        code = check.check_targets(snn_graph_load(), ["reference", spec], *ball(), progress=False)
        out = capsys.readouterr().out
        assert code == (1 if exact else 0), (spec, out)
        assert out.startswith(f"checking reference, {spec} on 'pinball'"), out  # the labels, as given
        assert ("NOT EQUIVALENT" in out) == exact, spec


def test_the_cosine_of_rates_and_the_spec_parser_by_hand():
    """Two silent populations are alike (1), a silent one and an active one are not (0), and (3, 4) vs
    (4, 3) is 24/25; a spec is target[:variant], an unknown variant names the known ones, fewer than two
    targets is refused."""
    from backends.equivalence import cosine, parse_spec, parse_specs

    assert cosine(np.zeros(3), np.zeros(3)) == 1.0
    assert cosine(np.array([1.0, 0.0]), np.zeros(2)) == 0.0 and cosine(np.zeros(2), np.array([0.0, 2.0])) == 0.0
    assert cosine(np.array([3.0, 4.0]), np.array([4.0, 3.0])) == pytest.approx(24 / 25, rel=1e-15)
    assert parse_spec(" torch:float32 ") == ("torch:float32", "torch", {"dtype": "float32"})
    assert parse_spec("brian2") == ("brian2", "brian2", {})
    with pytest.raises(GraphError, match=r"unknown variant 'float16' of target 'torch'.*") as e:
        parse_spec("torch:float16")
    assert "torch:float32" in e.value.fix
    with pytest.raises(GraphError, match="at least two targets"):
        parse_specs(["reference", " "])


def test_the_check_table_by_hand(monkeypatch, capsys):
    """``--check``'s printout on recordings made by hand: the header and one row per population in layer
    order, each target's spike count and "=" where its trains are the first target's (same steps and the
    same neurons), else the cosine of the per-neuron counts; every target compiled with its variant's
    options and the progress setting; exit 1, naming each difference, only when an exact target differs."""
    import re
    import time

    import backends.equivalence as check
    from backends.conformance import every_connector

    g = every_connector()
    pops = list(g.layer_order())
    b, c = pops[1], pops[2]
    base = {p: (np.array([1, 2, 5]), np.array([0, 1, 0])) for p in pops}
    moved = dict(base, **{b: (np.array([1, 2, 5]), np.array([0, 0, 0]))})  # same steps, other neurons
    both = dict(moved, **{c: (np.array([3]), np.array([1]))})
    spikes = {"reference": base, "torch": moved, "torch:float32": moved, "brian2": both}
    compiled = []

    def fake_compile(graph, target, **options):
        label = target + (":float32" if options.get("dtype") == "float32" else "")
        compiled.append((label, options))

        class Run:
            def run(self, events, duration_ms):
                return Recording(1.0, 0, 10, spikes[label])
        return Run()

    monkeypatch.setattr(check, "compile", fake_compile)
    progress = object()
    labels = ["reference", "torch", "torch:float32", "brian2"]
    t0 = time.perf_counter()
    assert check.check_targets(g, labels, None, 10.0, progress=progress) == 1
    elapsed = time.perf_counter() - t0
    out = capsys.readouterr().out.splitlines()
    assert compiled == [("reference", {"progress": progress}), ("torch", {"progress": progress}),
                        ("torch:float32", {"dtype": "float32", "progress": progress}),
                        ("brian2", {"progress": progress})]
    assert out[0] == f"checking reference, torch, torch:float32, brian2 on {g.name!r}: the given events, 10 ms"
    for line, label in zip(out[1:5], labels):
        m = re.fullmatch(r"  ran (.{24}) +(\d+\.\d\d) s", line)
        assert m and m.group(1).rstrip() == label and 0 <= float(m.group(2)) <= elapsed + 0.01, line
    assert out[5] == ""
    assert out[6] == ("population".ljust(16) + "".join(x.rjust(24) for x in labels)
                      + "   (spike count; = identical to reference, cos: cosine similarity of rates)")
    rows = {line[:16].rstrip(): line for line in out[7:7 + len(pops)]}
    assert list(rows) == pops

    def cell(n, mark):
        return f"{n:>10} {mark:>12}".rjust(24)

    # b: (3, 0) spikes per neuron against the base's (2, 1): cosine 6 / (3 sqrt(5)) = 0.8944
    assert rows[pops[0]] == pops[0].ljust(16) + cell(3, "=") * 4
    assert rows[b] == b.ljust(16) + cell(3, "=") + cell(3, "cos 0.8944") * 3
    # c: one spike of neuron 1 against (2, 1): cosine 1 / sqrt(5) = 0.4472
    assert rows[c] == c.ljust(16) + cell(3, "=") * 3 + cell(1, "cos 0.4472")
    assert out[7 + len(pops)] == ""
    # torch:float32 claims no exactness: its difference is reported, not failed
    assert out[-1] == f"NOT EQUIVALENT: torch differs on {b}, brian2 differs on {b}, brian2 differs on {c}"
    # a base that claims no exactness fails nothing; the first spec's label, variant and all, is the base
    compiled.clear()
    assert check.check_targets(g, ["torch:float32", "torch"], None, 10.0, what="a ball", progress=False) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"checking torch:float32, torch on {g.name!r}: a ball, 10 ms"
    assert out[-1] == "all exact targets are spike-identical to torch:float32"


def test_the_errors_of_a_check_spec_and_of_a_model_without_a_spinnaker_cell_say_what_and_how():
    """The refusals a user meets first, word for word: too few targets, an unknown variant (with every
    variant of the target, as the registry's options list them: dtype, then device), a model sPyNNaker has no
    cell for (named with its population when one is given)."""
    from backends.equivalence import parse_spec, parse_specs
    from backends.spinnaker.translation import cell_type

    with pytest.raises(GraphError) as e:
        parse_specs(["reference"])
    assert (e.value.what, e.value.fix) == ("--check needs at least two targets", "e.g. --check reference,torch,brian2")
    with pytest.raises(GraphError) as e:
        parse_spec("torch:float16")
    assert e.value.fix == "use one of torch:float64, torch:float32, torch:cpu, torch:cuda"
    with pytest.raises(GraphError) as e:
        cell_type("Nope", "readout")
    assert e.value.what == "population 'readout': model 'Nope' has no SpiNNaker translation"
    assert e.value.fix.startswith("add it to backends/spinnaker/translation.py (known: ")
    with pytest.raises(GraphError) as e:
        cell_type("Nope")
    assert e.value.what == "model 'Nope' has no SpiNNaker translation"


def snn_graph_load():
    from snn_graph import load

    return load(PINBALL_YAML)


def ball():
    ev, _ = moving_disc(45, 500)
    return ev[ev["t"] < 150_000], 150.0


def test_check_with_an_unknown_target_lists_the_known_ones(capsys):
    assert main([str(PINBALL_YAML), "--check", "reference,loihi"]) == 2
    assert "unknown target 'loihi'" in capsys.readouterr().err


def test_brian2_target_from_the_cli(tmp_path):
    events, duration = moving_disc(180, 1000)
    np.save(tmp_path / "ev.npy", events)
    outs = []
    for target in ("reference", "brian2"):
        out = tmp_path / f"{target}.npz"
        assert main([str(PINBALL_YAML), "--target", target, "--duration", str(duration), "--input",
                     str(tmp_path / "ev.npy"), "--out", str(out), "--no-progress"]) == 0
        outs.append(Recording.from_npz(out))
    assert outs[0].same_spikes(outs[1]) and outs[1].counts()["ds_180"] > 0


STREET = __import__("pathlib").Path(__file__).resolve().parents[1].parent / "shared" / "data" / \
    "prophesee_evk3_street_evt3.raw"


def _street_run(capsys, *flags):
    import warnings

    import pytest

    if not STREET.is_file():
        pytest.skip(f"{STREET} is not here")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a Python warning would be a traceback-like line, not the CLI's own
        code = main([str(PINBALL_YAML), "--input", str(STREET), "--duration", "200", "--target", "reference",
                     "--no-progress", *flags])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_a_real_recording_starts_at_its_first_event_and_says_so(capsys):
    """The street recording's clock starts at 11.7 s: the run starts at its first event, says how many
    events it used and from when; the 1280x720 events then meet the input's clear size error (exit 2)."""
    code, out, err = _street_run(capsys)
    assert "input: 219,596 of 219,596 events" in out and "clock starts at 11.7187 s" in out
    assert code == 2 and "lies outside population 'input' of 128x128" in err and "--roi" in err
    assert "Traceback" not in err and "UserWarning" not in err


def test_a_real_recording_through_a_region_of_interest(capsys):
    """--roi crops and rescales: the events used are those an independent decoder (expelliarmus) places in
    the region (the recording lasts 8.8 ms, so all lie inside the 200 ms run)."""
    import pytest

    expelliarmus = pytest.importorskip("expelliarmus")
    ref = expelliarmus.Wizard(encoding="evt3").read(str(STREET))
    inside = int(((ref["x"] >= 576) & (ref["x"] < 704) & (ref["y"] >= 296) & (ref["y"] < 424)).sum())
    code, out, err = _street_run(capsys, "--roi", "576,296,128,128")
    assert code == 0 and f"input: {inside:,} of 219,596 events" in out and "ran 200 ms on reference" in out


def test_a_real_recording_on_its_own_clock_uses_nothing_and_says_why(capsys):
    code, out, err = _street_run(capsys, "--from-us", "0")
    assert code == 0 and "input: 0 of 219,596 events" in out and "219,596 after the run's 200 ms left out" in out
    import re

    assert re.search(r"^\s+input\s+0 spikes$", out, re.M) and err == ""
