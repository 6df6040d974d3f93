"""snn-compile: declare a spiking network once in YAML, run it on any backend.

The top floor: the ``snn-compile`` and ``snn-pinball`` command lines (thin:
they parse flags and call the floors below) and the public API
``load(path) -> Graph`` and ``compile(graph, target, **options) -> Program``
(re-exported from ``snn_graph`` and ``backends``). May import every package.
"""

from __future__ import annotations

from backends import TARGETS, Target, compile
from snn_graph import load

__all__ = ["TARGETS", "Target", "compile", "load"]
