"""The guarded read of a NIR file (nir_io/hdf5.py): each check made with h5py before ``nir.read`` is trusted with
a file, on files written by ``nir.write`` and then damaged by hand with h5py, each refusal word for word with its
fix. What is accepted is compared with what ``nir.read`` itself makes of the same file."""

from __future__ import annotations

from pathlib import Path

import h5py
import nir
import numpy as np
import pytest

from nir_io import hdf5
from nir_io.conventions import NIRError
from test_nir_import import lif  # NIR's LIF of n neurons


def _simple():
    return nir.NIRGraph(nodes={"input": nir.Input(np.array([3])), "fc": nir.Linear(np.ones((3, 3))), "lif": lif(3),
                               "output": nir.Output(np.array([3]))},
                        edges=[("input", "fc"), ("fc", "lif"), ("lif", "output")])


def _nested():
    return nir.NIRGraph(nodes={"input": nir.Input(np.array([3])), "sub": _simple(), "output": nir.Output(np.array([3]))},
                        edges=[("input", "sub"), ("sub", "output")], type_check=False)


def _file(tmp_path, graph=None, edit=None, name="net.nir") -> Path:
    path = tmp_path / name
    nir.write(path, graph if graph is not None else _simple())
    if edit:
        with h5py.File(path, "r+") as f:
            edit(f)
    return path


def _read(path):
    return hdf5.read(path, 30.0, 4 * 2 ** 30)


def _refusal(path):
    with pytest.raises(NIRError) as e:
        _read(path)
    assert e.value.where.file == str(path)
    return e.value.what, e.value.fix


def _replace(f, key, value):
    del f[key]
    f[key] = value


def test_a_file_nir_wrote_reads_as_nir_reads_it_with_nothing_to_report(tmp_path):
    path = _file(tmp_path)
    graph, no_reset, relaxed = _read(path)
    theirs = nir.read(path)
    assert (no_reset, relaxed) == ([], None)
    assert graph.edges == theirs.edges and set(graph.nodes) == set(theirs.nodes) == {"input", "fc", "lif", "output"}
    assert np.array_equal(graph.nodes["fc"].weight, theirs.nodes["fc"].weight)


def test_a_graph_nir_wrote_without_edges_is_not_refused(tmp_path):
    """nir.write stores an empty edge list as a float array of shape (0,), and nir.read reads it (adding an input
    and an output); the check read that as a damaged edge list."""
    path = _file(tmp_path, nir.NIRGraph(nodes={"lif": lif(3)}, edges=[], type_check=False))
    with h5py.File(path) as f:
        assert f["node/edges"].shape == (0,)
    graph, no_reset, relaxed = _read(path)
    assert set(graph.nodes) == set(nir.read(path).nodes) and no_reset == [] and relaxed is None


def test_a_missing_file_and_a_file_that_is_not_hdf5_are_refused(tmp_path):
    assert _refusal(tmp_path / "none.nir") == ("no such NIR file", "check the path")
    bad = tmp_path / "bad.nir"
    bad.write_bytes(b"not hdf5 at all")
    what, fix = _refusal(bad)
    assert what.startswith("not a NIR file: HDF5 cannot open it (") and fix == "give a .nir file written by nir.write"


@pytest.mark.parametrize("edit", [lambda f: f.__delitem__("node"), lambda f: _replace(f, "node", np.zeros(3))],
                         ids=["no node", "node is a dataset"])
def test_an_hdf5_file_without_a_node_group_is_not_a_nir_file(tmp_path, edit):
    assert _refusal(_file(tmp_path, edit=edit)) == ("not a NIR file: it has no 'node' group",
                                                    "give a .nir file written by nir.write")


def test_a_type_nir_does_not_know_is_refused_by_its_node_and_path(tmp_path):
    top = _file(tmp_path, edit=lambda f: _replace(f, "node/nodes/fc/type", np.bytes_("Quantiser")), name="top.nir")
    what, fix = _refusal(top)
    assert what == "node 'fc' has type 'Quantiser', which NIR does not know"
    types = fix.removeprefix("use NIR node types (").removesuffix(")").split(", ")
    assert types == sorted(types) and {"LIF", "CubaLIF", "Affine", "Conv2d", "NIRGraph", "Input"} <= set(types)
    assert "NIRNode" not in types  # the base class is not a node type
    sub = _file(tmp_path, _nested(), lambda f: _replace(f, "node/nodes/sub/nodes/lif/type", np.bytes_("Spiker")),
                name="sub.nir")
    assert _refusal(sub)[0] == "node 'sub.lif' has type 'Spiker', which NIR does not know"


@pytest.mark.parametrize("edges, shape", [(np.array([b"input", b"fc", b"lif"]), [3]),
                                          (np.array([[b"input", b"fc", b"lif"]] * 2), [2, 3])])
def test_an_edge_list_that_is_not_pairs_is_refused_with_its_shape(tmp_path, edges, shape):
    assert _refusal(_file(tmp_path, edit=lambda f: _replace(f, "node/edges", edges))) == (
        f"the edge list has shape {shape}, not a list of (source, destination) pairs",
        "fix the edge list of the exporting framework's graph")
    sub = _file(tmp_path, _nested(), lambda f: _replace(f, "node/nodes/sub/edges", edges), name="sub.nir")
    assert _refusal(sub)[0] == f"the edge list in subgraph 'sub' has shape {shape}, not a list of (source, " \
                               "destination) pairs"


def test_an_edge_to_a_node_that_does_not_exist_is_refused_with_the_nodes_there(tmp_path):
    edges = np.array([[b"input", b"fc"], [b"fc", b"lix"], [b"lif", b"output"]])
    assert _refusal(_file(tmp_path, edit=lambda f: _replace(f, "node/edges", edges))) == (
        "edge ('fc', 'lix') names destination node 'lix', which does not exist (nodes there: fc, input, lif, output)",
        "fix the edge list of the exporting framework's graph")
    sub = _file(tmp_path, _nested(), lambda f: _replace(f, "node/nodes/sub/edges", np.array([[b"in", b"fc"]])),
                name="sub.nir")
    assert _refusal(sub)[0] == ("edge ('in', 'fc') in subgraph 'sub' names source node 'in', which does not exist "
                                "(nodes there: fc, input, lif, output)")


def test_a_dataset_over_the_synapse_limit_is_refused_before_nir_loads_it_and_one_at_it_is_read(tmp_path, monkeypatch):
    """The fc weight holds 3 x 3 = 9 values. A chunked dataset is judged by its larger chunk, which libhdf5
    allocates whole on reading."""
    path = _file(tmp_path)
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "9")
    assert _read(path)[1:] == ([], None)
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "8")
    assert _refusal(path) == (
        "dataset 'node/nodes/fc/weight' holds [3, 3] values, more than the limit of 8 (a corrupt header, or a model "
        "larger than the limits)",
        "if this size is meant, raise the limit: --max-synapses N or SNN_COMPILE_MAX_SYNAPSES=N")

    def chunked(f):
        del f["node/nodes/fc/weight"]
        f["node/nodes/fc"].create_dataset("weight", data=np.ones((3, 3)), chunks=(4, 5), maxshape=(None, None))

    path = _file(tmp_path, edit=chunked, name="chunked.nir")
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "20")
    assert _read(path)[1:] == ([], None)
    monkeypatch.setenv("SNN_COMPILE_MAX_SYNAPSES", "19")
    assert _refusal(path)[0].startswith("dataset 'node/nodes/fc/weight' holds [4, 5] values, more than the limit of 19")


def test_neurons_without_a_v_reset_are_listed_by_their_path(tmp_path):
    """Files older than NIR 1.0 give an LIF no v_reset; the importer says so for each one it reads."""
    path = _file(tmp_path, edit=lambda f: f.__delitem__("node/nodes/lif/v_reset"))
    assert _read(path)[1] == ["lif"]
    path = _file(tmp_path, _nested(), lambda f: f.__delitem__("node/nodes/sub/nodes/lif/v_reset"), name="sub.nir")
    assert _read(path)[1] == ["sub.lif"]


def test_a_file_nir_reads_only_without_its_type_check_gives_the_first_line_of_its_complaint(tmp_path):
    path = _file(tmp_path, edit=lambda f: _replace(f, "node/nodes/input/shape", np.array([4])))
    with pytest.raises(Exception) as theirs:
        nir.read(path)
    graph, no_reset, relaxed = _read(path)
    assert relaxed == str(theirs.value).splitlines()[0] and relaxed.startswith("Type inference error")
    assert list(graph.nodes["input"].input_type["input"]) == [4]


def test_a_file_nir_cannot_read_at_all_is_refused_in_nirs_words(tmp_path):
    path = _file(tmp_path, edit=lambda f: f.__delitem__("node/nodes/fc/weight"))
    with pytest.raises(Exception) as theirs:
        nir.read(path, type_check=False)
    assert _refusal(path) == (f"nir could not read it: {str(theirs.value).splitlines()[0]}",
                              "check the file with nir.read; re-export it with nir 1.0")


def test_a_complaint_of_nir_without_words_is_named_by_its_type(tmp_path, monkeypatch):
    """nir checks files with bare asserts, whose message is empty: the refusal then names the exception's type."""
    path = _file(tmp_path)

    def bare(*args, **kwargs):
        raise AssertionError()

    monkeypatch.setattr(nir, "read", bare)
    assert _refusal(path) == ("nir could not read it: AssertionError",
                              "check the file with nir.read; re-export it with nir 1.0")


def test_a_node_without_a_type_is_refused_as_a_type_nir_does_not_know(tmp_path):
    path = _file(tmp_path, edit=lambda f: f.__delitem__("node/nodes/fc/type"))
    assert _refusal(path)[0] == "node 'fc' has type '?', which NIR does not know"


def test_the_first_read_refuses_in_its_own_words_when_it_runs_out_of_time_or_cannot_start(tmp_path):
    """The child process that reads every dataset first is capped in time and memory. Out of time, the file is
    refused as looping libhdf5. Under a cap too small for Python to load h5py (16 MiB), the child exits before it
    reads anything: that was taken for a file it had read, and the check was skipped without a word."""
    path = _file(tmp_path)
    with pytest.raises(NIRError) as e:
        hdf5.read(path, 0.001, 4 * 2 ** 30)
    assert (e.value.what, e.value.fix) == (
        "reading the file's HDF5 data did not finish in 0.001 s (libhdf5 loops on corrupt data)",
        "the file is corrupt; export it again")
    with pytest.raises(NIRError) as e:
        hdf5.read(path, 30.0, 2 ** 24)
    assert e.value.what.startswith("the process that reads the file's HDF5 data first could not run within "
                                   "0.015625 GiB (exit ")  # 1 when h5py cannot load libhdf5, 127 for libpython
    assert e.value.fix == "check that h5py imports in this environment" and e.value.where.file == str(path)


def test_the_first_read_reads_every_dataset_and_refuses_one_over_its_memory_cap(tmp_path):
    """A dataset of 90 million float64 fill values (687 MiB read, 24 kB on disk) deep in the file, after the edge
    list and the other nodes' data, under a cap of 0.25 GiB. The first read stopped after the file's first dataset
    (h5py's visititems stops at a callback that returns a value, and it returned each array), so no cap reached it."""
    def pad(f):
        f["node/nodes/lif"].create_dataset("pad", shape=(90_000_000,), dtype="f8", chunks=(2 ** 20,))

    path = _file(tmp_path, edit=pad)
    with h5py.File(path) as f:
        first = []
        f.visit(lambda name: first.append(name) if isinstance(f[name], h5py.Dataset) else None)
        assert first[0] == "node/edges" and "node/nodes/lif/pad" in first[1:]
    with pytest.raises(NIRError) as e:
        hdf5.read(path, 30.0, 2 ** 28)
    assert (e.value.what, e.value.fix) == (
        "reading the file's HDF5 data needs more than 0.25 GiB (a corrupt size in the file)",
        "the file is corrupt; export it again")
