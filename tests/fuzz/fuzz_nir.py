"""atheris: the NIR importer on arbitrary bytes, seeded with the real NIR files (``make fuzz``)."""

import os
import tempfile

import atheris

from _harness import DATA, run

with atheris.instrument_imports(include=["nir_io", "snn_graph"]):
    from nir_io import read_nir
    from snn_graph import GraphError

PATH = os.path.join(tempfile.mkdtemp(prefix="fuzz-nir-"), "input.nir")


def test_one_input(data: bytes) -> None:
    with open(PATH, "wb") as f:
        f.write(data)
    try:
        read_nir(PATH)
    except GraphError as e:
        assert PATH in str(e)


if __name__ == "__main__":
    run(test_one_input, {p.name: p.read_bytes() for p in sorted((DATA / "nir").glob("*.nir"))})
