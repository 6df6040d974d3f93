"""Property-based tests (hypothesis): no input crashes a loader.

Each property feeds a loader generated or corrupted input and accepts exactly two outcomes: a valid
result, or the project's own error (``GraphError`` / ``InputError``) naming the file. Anything else (a
``TypeError`` from inside the loader, ``zlib.error``, ``MemoryError``...) fails. The example counts are
bounded so the file stays within the suite's time (``SNN_COMPILE_HYPOTHESIS_EXAMPLES`` scales them);
the runs are derandomised, so CI sees the same examples every time, and keep no database in the checkout.
Coverage-guided fuzzing of the same entry points: ``tests/fuzz/`` (``make fuzz``).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from snn_graph import GraphError
from snn_graph.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
SCALE = float(os.environ.get("SNN_COMPILE_HYPOTHESIS_EXAMPLES", "1"))


def budget(n: int):
    return settings(max_examples=max(1, int(n * SCALE)), deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large])


# ------------------------------------------------------------------------------------------ YAML

PINBALL = (ROOT / "pinball_model" / "pinball.yaml").read_text().splitlines()
# what a new user's typos and a hostile file put where a value was
VALUES = ["[]", "{}", "nan", "1e309", "-inf", "100000000", "ÿ", "*filter", "-1", "0", "null", "true", "'x'",
          "[1, [2]]", "{a: 1}", "1e-320", "&x 3", "[100000000, 100000000]", "{gaussian: {size: 100000000}}",
          "[ÿ]", "{type: AllToAll}", "2.5", "[[1, 2], [3]]", "? [a, b]", "!!binary AAAA", "[-3, 4]"]

edit = st.tuples(st.integers(0, len(PINBALL) - 1), st.sampled_from(["drop", "value", "dup", "indent"]),
                 st.sampled_from(VALUES))


def _apply(lines, edits):
    lines = list(lines)
    for k, op, value in edits:
        k %= len(lines)
        if op == "drop":
            del lines[k]
        elif op == "dup":
            lines.insert(k, lines[k])
        elif op == "indent":
            lines[k] = " " + lines[k]
        elif ":" in lines[k]:
            key, _, _ = lines[k].partition(":")
            lines[k] = f"{key}: {value}"
        else:
            lines[k] = value
        if not lines:
            break
    return "\n".join(lines)


def _load_and_compile(text):
    from backends import compile
    from snn_graph.yaml_io import loads

    try:
        graph = loads(text, "net.yaml")
        compile(graph, "reference")
    except GraphError as e:
        assert "net.yaml" in str(e), f"the error does not name the file: {e}"


@budget(250)
@given(st.lists(edit, min_size=1, max_size=4))
def test_mutated_pinball_yaml_loads_or_fails_clearly(edits):
    _load_and_compile(_apply(PINBALL, edits))


scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 12, 10 ** 12), st.floats(allow_nan=True),
                    st.text(max_size=8), st.sampled_from(["LIF", "TDE", "SpikeSource", "OneToOne", "AllToAll",
                                                          "excitatory", "input", "layer"]))
docs = st.recursive(scalars, lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                    st.dictionaries(st.sampled_from(
                                                        ["populations", "projections", "shape", "model", "params",
                                                         "pre", "post", "connector", "type", "weight", "delay", "dt",
                                                         "input", "layer", "tau_m", "kernel", "size", "receptor"]),
                                                        kids, max_size=5)), max_leaves=25)


@budget(200)
@given(docs)
def test_generated_yaml_documents_load_or_fail_clearly(doc):
    try:
        text = yaml.safe_dump(doc)
    except (yaml.YAMLError, ValueError):
        return
    _load_and_compile(text)


def test_the_reported_yaml_failures_are_clear_errors():
    """The cases that escaped before: a list or map where a name goes, text where a number goes, a shape of
    100,000,000, a key that is a list."""
    from snn_graph.yaml_io import loads

    base = "\n".join(PINBALL)
    cases = [("model: SpikeSource", "model: [a]", "unknown model"), ("model: SpikeSource", "model: {a: 1}", "unknown model"),
             ("sigma_deg: 30.0, pre", "sigma_deg: ÿ, pre", "arguments do not fit"),
             ("shape: [128, 128]", "shape: [100000000]", "more than the limit"),
             ("pre: input", "pre: [input]", "must be a name"), ("tau_m: 10.0", "? [a]: 1", "a key must be a name"),
             # found by the atheris harness (tests/fuzz/fuzz_yaml.py): a division by zero directions
             ("n_directions: 8", "n_directions: 0", "n_directions must be 1..3600")]
    for old, new, what in cases:
        text = base.replace(old, new, 1)
        assert text != base, old
        with pytest.raises(GraphError) as e:
            loads(text, "net.yaml")
        assert what in str(e.value) and "net.yaml" in str(e.value), (new, str(e.value))


def test_size_limits_say_the_size_and_how_to_raise_them(monkeypatch):
    from snn_graph import limits
    from snn_graph.yaml_io import loads

    text = "populations:\n  a: {shape: [2000, 2000], model: SpikeSource}\n  b: {shape: [2000], model: LIF}\n" \
           "projections:\n  - {pre: a, post: b, connector: {type: AllToAll}}\n"
    with pytest.raises(GraphError) as e:
        loads(text, "big.yaml")
    assert "8,000,000,000 synapses" in str(e.value) and "--max-synapses" in str(e.value)
    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "1000")
    assert limits.limit("neurons") == 1000
    with pytest.raises(GraphError, match="4,000,000 neurons, more than the limit of 1,000"):
        loads(text, "big.yaml")


# ------------------------------------------------------------------------------------------ event files

def _base_event_files(tmp):
    from events.files import write_events
    from snn_graph import make_events

    rng = np.random.default_rng(0)
    n = 2000
    ev = make_events(rng.integers(0, 128, n), rng.integers(0, 128, n), np.sort(rng.integers(0, 10 ** 6, n)),
                     rng.integers(0, 2, n))
    out = {}
    for suffix in (".npy", ".npz", ".h5"):
        p = tmp / f"base{suffix}"
        write_events(p, ev)
        out[suffix] = p.read_bytes()
    for name in ("prophesee_gen3_spinning_dot_evt2.raw", "prophesee_evk3_street_evt3.raw"):
        if (DATA / name).is_file():
            out[name] = (DATA / name).read_bytes()[:60_000]
    return out


@pytest.fixture(scope="module")
def event_bases(tmp_path_factory):
    return _base_event_files(tmp_path_factory.mktemp("event_bases"))


corruption = st.tuples(st.sampled_from(["flip", "truncate", "zero", "insert", "header"]), st.integers(0, 2 ** 31),
                       st.binary(min_size=1, max_size=64))


def _corrupt(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, at, junk in ops:
        if not b:
            break
        i = at % len(b)
        if op == "flip":
            b[i] ^= junk[0] or 1
        elif op == "truncate":
            del b[i:]
        elif op == "zero":
            b[i:i + 64 * len(junk)] = bytes(len(b[i:i + 64 * len(junk)]))
        elif op == "insert":
            b[i:i] = junk
        else:  # garble the header
            j = at % min(len(b), 256)
            b[j:j + len(junk)] = junk
    return bytes(b)


@budget(300)
@given(st.data())
def test_corrupt_event_files_read_or_fail_clearly(event_bases, tmp_path, data):
    from events.files import read_events

    name = data.draw(st.sampled_from(sorted(event_bases)))
    ops = data.draw(st.lists(corruption, min_size=1, max_size=3))
    suffix = ".raw" if name.endswith(".raw") else name
    path = tmp_path / f"corrupt{suffix}"
    path.write_bytes(_corrupt(event_bases[name], ops))
    try:
        ev = read_events(path)
    except InputError as e:
        assert str(path) in str(e), f"the error does not name the file: {e}"
        return
    assert ev.dtype.names == ("x", "y", "t", "p") and (len(ev) < 2 or np.all(np.diff(ev["t"]) >= 0))


def test_corrupt_npz_streams_are_input_errors(tmp_path, event_bases):
    """The zlib.error of a corrupt compressed member, and numpy's tokenizer on a garbled header."""
    from events.files import read_events

    data = event_bases[".npz"]
    p = tmp_path / "bad.npz"
    refused = 0
    for at in range(60, len(data) - 30, 97):  # every 97th byte of the compressed stream, one at a time
        b = bytearray(data)
        b[at] ^= 0xFF
        p.write_bytes(bytes(b))
        try:
            read_events(p)  # anything but InputError (zlib.error, TokenError) fails the test
        except InputError as e:
            refused += 1
            assert str(p) in str(e) and "Fix:" in str(e)
    assert refused >= 10


# ------------------------------------------------------------------------------------------ NIR

NIR_FILES = sorted((DATA / "nir").glob("*.nir")) if (DATA / "nir").is_dir() else []
REPLACEMENTS = {
    "nan": lambda a: np.float64(np.nan), "empty": lambda a: np.zeros(0), "cube": lambda a: np.zeros((3, 5, 7)),
    "text": lambda a: b"hello", "huge": lambda a: np.array([1e9, 1e9, 1e9]), "negative": lambda a: np.array([-1, -2]),
    "inf": lambda a: np.full(np.shape(a) or (1,), np.inf), "big": lambda a: np.array([100000000]),
    "zero": lambda a: np.int64(0), "strings": lambda a: np.array([b"x", b"y"]), "pair": lambda a: np.ones((2,)),
}


@pytest.mark.skipif(not NIR_FILES, reason="../shared/data/nir not found")
@budget(100)
@given(st.data())
def test_nir_files_with_wrong_types_and_shapes_fail_clearly(tmp_path, data):
    import h5py

    from nir_io import read_nir

    src = data.draw(st.sampled_from(NIR_FILES))
    path = tmp_path / "mutated.nir"
    shutil.copy(src, path)
    with h5py.File(path, "r+") as h:
        names = []
        h.visititems(lambda n, o: names.append(n))
        for _ in range(data.draw(st.integers(1, 3))):
            n = data.draw(st.sampled_from(names))
            if n not in h:
                continue
            how = data.draw(st.sampled_from(["delete", *REPLACEMENTS]))
            obj = h[n]
            if how == "delete":
                del h[n]
            elif isinstance(obj, h5py.Dataset):
                value = REPLACEMENTS[how](obj[()])
                del h[n]
                h[n] = value
    kw = {"spike": "per-step", "dt": 1e-4} if "braille" in src.name else {}
    try:
        read_nir(path, **kw)
    except GraphError as e:
        assert str(path) in str(e), f"the error does not name the file: {e}"


def test_the_command_line_sets_the_limits(tmp_path, monkeypatch, capsys):
    from snn_compile.cli import main as cli

    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "100000000")  # restored after the test: the flag writes it
    net = tmp_path / "net.yaml"
    net.write_text("populations:\n  a: {shape: [10], model: SpikeSource}\n  b: {shape: [10], model: LIF}\n"
                   "projections:\n  - {pre: a, post: b, connector: {type: AllToAll}}\n")
    assert cli([str(net), "--summary"]) == 0
    assert cli([str(net), "--summary", "--max-synapses", "50"]) == 2
    err = capsys.readouterr().err
    assert "up to 100 synapses, more than the limit of 50" in err and "--max-synapses N" in err


def test_event_files_beyond_the_limit_or_their_own_size_are_refused_before_loading(tmp_path, monkeypatch,
                                                                                     event_bases):
    from events.files import read_events

    p = tmp_path / "ev.npy"
    p.write_bytes(event_bases[".npy"])
    assert len(read_events(p)) == 2000
    # a header that claims 10^12 events in a 30 kB file: refused from the header, nothing allocated
    data = event_bases[".npy"]
    head_end = data.index(b"\n") + 1
    header = data[10:head_end].decode("latin1").replace("(2000,)", "(1000000000000,)")
    header = header.rstrip("\n").ljust(head_end - 10 - 1) + "\n"
    p.write_bytes(data[:10] + header.encode("latin1") + data[head_end:])
    with pytest.raises(InputError, match="1,000,000,000,000 events, more than the limit"):
        read_events(p)
    monkeypatch.setenv("SNN_COMPILE_MAX_EVENTS", "100000000000000")
    with pytest.raises(InputError, match="bytes follow"):
        read_events(p)
    p.write_bytes(event_bases[".npz"])
    p = p.rename(tmp_path / "ev.npz")
    monkeypatch.setenv("SNN_COMPILE_MAX_EVENTS", "1000")  # the compressed member's header says 2,000
    with pytest.raises(InputError, match="declares 2,000 events, more than the limit of 1,000"):
        read_events(p)
    monkeypatch.setenv("SNN_COMPILE_MAX_EVENTS", "100")  # the file alone is larger than 100 events can be
    big = tmp_path / "big.raw"
    big.write_bytes(b"% junk\n" * (300 << 10))  # 2.4 MB: over 100 x 64 bytes and a container's 1 MiB
    with pytest.raises(InputError, match="more than an event file within the limit of 100 events can be"):
        read_events(big)


@pytest.mark.skipif(not NIR_FILES, reason="../shared/data/nir not found")
@pytest.mark.parametrize("knob, value, what", [("PROBE_TIMEOUT_S", 0.001, "did not finish in"),
                                               ("PROBE_MEMORY_BYTES", 20 * 2 ** 20, "needs more than")])
def test_a_file_libhdf5_cannot_read_in_time_or_memory_is_refused(monkeypatch, knob, value, what):
    """A corrupt HDF5 heap can make libhdf5 spin or allocate gigabytes in native code (found by the atheris
    harness); the importer reads the file first in a child process capped in time and memory. Here the caps
    are made tiny so that a real file trips them."""
    from nir_io import reader

    monkeypatch.setattr(reader, knob, value)
    with pytest.raises(GraphError, match=what) as e:
        reader.read_nir(NIR_FILES[0])
    assert str(NIR_FILES[0]) in str(e.value)


def test_a_structured_file_with_odd_fields_is_an_input_error(tmp_path):
    """Found by the atheris harness (tests/fuzz/fuzz_event_files.py): a structured .npy whose x field holds
    a 1-element sub-array per event went through to numpy's broadcasting."""
    from events.files import read_events

    odd = np.zeros(5, dtype=[("x", "<i2", (1,)), ("y", "<i2"), ("t", "<i8"), ("p", "i1")])
    np.save(tmp_path / "odd.npy", odd)
    with pytest.raises(InputError, match="field.s. x must each hold one finite number"):
        read_events(tmp_path / "odd.npy")
    text = np.zeros(5, dtype=[("x", "<i2"), ("y", "<i2"), ("t", "U4"), ("p", "i1")])
    np.save(tmp_path / "text.npy", text)
    with pytest.raises(InputError, match="field.s. t must"):
        read_events(tmp_path / "text.npy")
    nan_t = np.zeros(5, dtype=[("x", "<i2"), ("y", "<i2"), ("t", "<f8"), ("p", "i1")])
    nan_t["t"][2] = np.nan
    np.save(tmp_path / "nan.npy", nan_t)
    with pytest.raises(InputError, match="field.s. t must"):
        read_events(tmp_path / "nan.npy")
