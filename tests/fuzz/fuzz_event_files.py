"""atheris: every event-file reader on arbitrary bytes (``make fuzz``). The first byte picks the suffix
the file gets (.npy .npz .h5 .raw .dat .aedat4), the rest is the file."""

import os
import tempfile

import atheris
import numpy as np

from _harness import DATA, run

with atheris.instrument_imports(include=["events", "snn_graph"]):
    from events.files import read_events, write_events
    from snn_graph import make_events
    from snn_graph.errors import InputError

SUFFIXES = (".npy", ".npz", ".h5", ".raw", ".dat", ".aedat4")
DIR = tempfile.mkdtemp(prefix="fuzz-event-files-")


def test_one_input(data: bytes) -> None:
    if not data:
        return
    path = os.path.join(DIR, "input" + SUFFIXES[data[0] % len(SUFFIXES)])
    with open(path, "wb") as f:
        f.write(data[1:])
    try:
        read_events(path)
    except InputError as e:
        assert path in str(e)


def seeds() -> dict:
    rng = np.random.default_rng(0)
    ev = make_events(rng.integers(0, 128, 300), rng.integers(0, 128, 300), np.sort(rng.integers(0, 10 ** 5, 300)),
                     rng.integers(0, 2, 300))
    out = {}
    for k, suffix in enumerate((".npy", ".npz", ".h5")):
        p = os.path.join(DIR, "seed" + suffix)
        write_events(p, ev)
        out["seed" + suffix] = bytes([k]) + open(p, "rb").read()
    for name in ("prophesee_gen3_spinning_dot_evt2.raw", "prophesee_evk3_street_evt3.raw"):
        if (DATA / name).is_file():
            out[name] = bytes([3]) + (DATA / name).read_bytes()[:20_000]
    return out


if __name__ == "__main__":
    run(test_one_input, seeds())
