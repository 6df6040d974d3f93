"""atheris: the YAML loader and the reference compile on arbitrary bytes (``make fuzz``)."""

import atheris

from _harness import ROOT, run

with atheris.instrument_imports(include=["snn_graph", "backends"]):
    from backends import compile
    from snn_graph import GraphError
    from snn_graph.yaml_io import loads


def test_one_input(data: bytes) -> None:
    text = data.decode("utf-8", errors="replace")
    try:
        compile(loads(text, "fuzz.yaml"), "reference")
    except GraphError as e:
        assert "fuzz.yaml" in str(e)


if __name__ == "__main__":
    small = ("populations:\n  input: {shape: [4, 4], model: SpikeSource}\n  l: {shape: [2, 2], model: LIF}\n"
             "projections:\n  - {pre: input, post: l, connector: {type: SumPool2d, size: 2}, weight: 0.5}\n")
    run(test_one_input, {"pinball.yaml": (ROOT / "pinball_model" / "pinball.yaml").read_bytes(),
                         "small.yaml": small.encode()})
