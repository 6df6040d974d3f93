"""The guarded read of a NIR file: HDF5 checked before ``nir.read`` is trusted with it.

``nir.read`` asserts where it should explain, and libhdf5, given a corrupt file, can loop or
allocate gigabytes in native code. :func:`read` first reads every dataset once in a child
process capped in time and memory, then checks with h5py what ``nir.read`` only asserts
(every node type known to NIR, every edge's nodes present, no dataset beyond the size limits
of :mod:`snn_graph.limits`), and only then calls ``nir.read``. Whatever goes wrong is a
:class:`~nir_io.conventions.NIRError` that names the file and says what to do.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from snn_graph import limits
from snn_graph.errors import Location

from .conventions import NEURON_TYPES, NIRError


def read(path: Path, timeout_s: float, memory_bytes: int):
    """``(graph, no_reset, relaxed)``: the file's NIR graph, the neuron nodes it gives no ``v_reset``
    (files older than NIR 1.0), and the first line of ``nir.read``'s complaint when the graph could be
    read only without its type check (else None). ``timeout_s`` and ``memory_bytes`` cap the child
    process's first read."""
    if not path.exists():
        raise NIRError("no such NIR file", Location(str(path)), "check the path")
    no_reset = _prescan(path, timeout_s, memory_bytes)
    graph, relaxed = _load(path)
    return graph, no_reset, relaxed


def _known_types() -> set[str]:
    import nir

    out, todo = set(), [nir.NIRNode]
    while todo:
        c = todo.pop()
        for s in c.__subclasses__():
            out.add(s.__name__)
            todo.append(s)
    return out


def _type_of(group) -> str:
    t = group["type"][()] if "type" in group else b"?"
    return t.decode() if isinstance(t, bytes) else str(t)


# Reads every dataset of an HDF5 file, in a child process (see _probe). Its exit code says how it went.
_PROBE_SCRIPT = """
import sys
import h5py
try:
    def read(name, obj):  # returns None: visititems stops at the first callback that returns a value
        if isinstance(obj, h5py.Dataset):
            obj[()]

    with h5py.File(sys.argv[1], "r") as f:
        f.visititems(read)
except MemoryError:
    sys.exit(3)
except Exception:
    sys.exit(2)
"""


def _probe(path: Path, timeout_s: float, memory_bytes: int) -> None:
    """Read the whole file once in a child process capped in time and memory. libhdf5, given a corrupt
    heap or chunk index, can spin or allocate gigabytes in native code, where no Python exception or
    timeout reaches it; the child takes that instead. A file the child reads in time reads the same way
    here. Other errors (exit 2) are left to the checks below, which say what is wrong."""
    import subprocess
    import sys

    def cap():  # runs in the child before Python starts
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    import os

    # one BLAS thread: thread pools reserve address space per core, which the cap would count
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE_SCRIPT, str(path)], capture_output=True, env=env,
                              timeout=timeout_s, preexec_fn=cap)
    except subprocess.TimeoutExpired:
        raise NIRError(f"reading the file's HDF5 data did not finish in {timeout_s:g} s (libhdf5 loops on "
                       "corrupt data)", Location(str(path)), "the file is corrupt; export it again") from None
    cap_gib = f"{memory_bytes / 2 ** 30:g} GiB"
    if done.returncode == 3 or done.returncode < 0 or b"MemoryError" in done.stderr:
        raise NIRError(f"reading the file's HDF5 data needs more than {cap_gib} "
                       "(a corrupt size in the file)", Location(str(path)), "the file is corrupt; export it again")
    if done.returncode not in (0, 2):  # the child never read the file: the check would be skipped unsaid
        last = (done.stderr.decode(errors="replace").strip().splitlines() or ["no message"])[-1]
        raise NIRError(f"the process that reads the file's HDF5 data first could not run within "
                       f"{cap_gib} (exit {done.returncode}: {last[:160]})", Location(str(path)),
                       "check that h5py imports in this environment")


def _prescan(path: Path, timeout_s: float, memory_bytes: int) -> list[str]:
    """Check with h5py what ``nir.read`` only asserts: every type known, every edge's nodes present.
    Returns the neuron nodes the file gives no ``v_reset`` (files older than NIR 1.0)."""
    import h5py

    file = str(path)
    _probe(path, timeout_s, memory_bytes)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise NIRError(f"not a NIR file: HDF5 cannot open it ({e})", Location(file),
                       "give a .nir file written by nir.write") from None
    known = _known_types()
    no_reset = []
    with f:
        try:
            has_node = "node" in f and isinstance(f["node"], h5py.Group)
        except (RuntimeError, OSError) as e:
            raise NIRError(f"not a readable NIR file: its HDF5 structure is damaged ({e})", Location(file),
                           "the file is corrupt; export it again") from None
        if not has_node:
            raise NIRError("not a NIR file: it has no 'node' group", Location(file), "give a .nir file written by nir.write")

        def scan(g, prefix: str):
            nodes = g["nodes"] if "nodes" in g else {}
            names = list(nodes)
            where = f" in subgraph {prefix[:-1]!r}" if prefix else ""
            for n in names:
                t = _type_of(nodes[n])
                if t in NEURON_TYPES and "v_reset" not in nodes[n]:
                    no_reset.append(prefix + n)
                if t not in known:
                    raise NIRError(f"node {prefix + n!r} has type {t!r}, which NIR does not know", Location(file),
                                   f"use NIR node types ({', '.join(sorted(known))})")
                if t == "NIRGraph":
                    scan(nodes[n], prefix + n + ".")
            edges = g["edges"][()] if "edges" in g else []
            if np.size(edges) == 0:  # nir.write stores no edges as an empty float array of shape (0,)
                edges = []
            elif len(np.shape(edges)) != 2 or np.shape(edges)[1] != 2:
                raise NIRError(f"the edge list{where} has shape {list(np.shape(edges))}, not a list of (source, "
                               "destination) pairs", Location(file), "fix the edge list of the exporting framework's graph")
            for e in edges:
                a, b = (x.decode(errors="replace") if isinstance(x, bytes) else str(x) for x in e)
                for end, x in (("source", a), ("destination", b)):
                    if x not in names:
                        raise NIRError(f"edge ({a!r}, {b!r}){where} names {end} node {x!r}, which does not exist "
                                       f"(nodes there: {', '.join(names)})", Location(file),
                                       "fix the edge list of the exporting framework's graph")

        try:
            big = []  # a dataset's size is in its header: refuse a huge one before nir.read loads it

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset):
                    chunk = int(np.prod(obj.chunks, dtype=object)) if obj.chunks else 0
                    if max(obj.size, chunk) > limits.limit("synapses"):
                        big.append((name, obj.shape if obj.size >= chunk else obj.chunks))

            f.visititems(visit)
            if big:
                name, shape = big[0]
                raise NIRError(f"dataset {name!r} holds {list(shape)} values, more than the limit of "
                               f"{limits.limit('synapses'):,} (a corrupt header, or a model larger than the limits)",
                               Location(file), limits.how_to_raise("synapses"))
            scan(f["node"], "")
        except NIRError:  # a ValueError too: what the checks above found, in their own words and with their fix
            raise
        except (RuntimeError, OSError, KeyError, ValueError, TypeError) as e:  # h5py on a damaged file
            raise NIRError(f"not a readable NIR file: its HDF5 structure is damaged ({type(e).__name__}: "
                           f"{str(e)[:120]})", Location(file), "the file is corrupt; export it again") from None
    return no_reset


def _load(path: Path):
    import nir

    try:
        return nir.read(path), None
    except Exception as first:  # nir asserts and raises many types; our own checks came first
        try:
            return nir.read(path, type_check=False), str(first).splitlines()[0]
        except Exception as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise NIRError(f"nir could not read it: {msg}", Location(str(path)),
                           "check the file with nir.read; re-export it with nir 1.0") from None
