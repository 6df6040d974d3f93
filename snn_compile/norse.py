"""``from snn_compile.norse import to_module, to_graph``: a network as Norse modules, and trained weights back.

The thin face of the norse target (:mod:`backends.norse`): ``to_module`` also takes the path of a
YAML or NIR network, so a study goes from its file to a ``torch.nn.Module`` in one call::

    from snn_compile.norse import to_module, to_graph
    net = to_module("pinball_model/pinball.yaml", surrogate="super",
                    trainable={"ds_0->angle_readout": "post"})
    spikes, state = net(x)            # x: (T, batch, 16384) input spikes
    ...                               # train with any torch optimiser; net.clamp_() after each step
    graph = to_graph(net)             # then snn_compile.compile(graph, "spinnaker"), YAML, NIR, ...

docs/norse.md has the worked example (the sP network's readout, trained and deployed).
"""

from __future__ import annotations

from pathlib import Path

from backends.norse import NetworkState, NorseNetwork
from backends.norse import to_graph
from backends.norse import to_module as _to_module
from snn_graph import Graph


def to_module(graph, surrogate: str = "super", trainable=None, **options) -> NorseNetwork:
    """:func:`backends.norse.to_module` of a graph, or of the network file at a path (YAML or NIR)."""
    if not isinstance(graph, Graph):
        graph = _load(Path(graph))
    return _to_module(graph, surrogate, trainable, **options)


def _load(path: Path) -> Graph:
    if path.suffix == ".nir":
        from nir_io import read_nir

        return read_nir(path)
    from snn_graph import load

    return load(path)


__all__ = ["NetworkState", "NorseNetwork", "to_graph", "to_module"]
