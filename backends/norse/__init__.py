"""Lowering to Norse: the graph as a ``torch.nn.Module`` of Norse cells, spike-identical in float64, trainable
by Norse's surrogate gradients, and written back into the graph (docs/norse.md)."""

from .network import NetworkState, NorseNetwork, to_graph, to_module
from .program import NorseProgram, compile_norse

__all__ = ["NetworkState", "NorseNetwork", "NorseProgram", "compile_norse", "to_graph", "to_module"]
