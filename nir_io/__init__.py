"""nir_io: networks in and out through NIR, the Neuromorphic Intermediate Representation.

``read_nir(path, ...)`` turns a NIR file (written by snnTorch, Norse, Sinabs, Rockpool,
Lava-DL or by us) into an IR :class:`~snn_graph.Graph`; ``write_nir(graph, path, ...)``
writes one. ``conventions`` holds the parameter maps both directions share (the table of
``docs/nir.md``); the reader takes the file through ``hdf5`` (the guarded read) and each
linear node's matrix from ``layers`` (one function per NIR node type). May import: ``snn_graph``.
"""

from .conventions import PROFILES, SPIKE_CONVENTIONS
from .reader import read_nir
from .writer import write_nir

__all__ = ["PROFILES", "SPIKE_CONVENTIONS", "read_nir", "write_nir"]
