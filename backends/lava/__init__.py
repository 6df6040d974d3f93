"""The lava target: the graph as Lava (lava-nc 0.10.0) processes, run in ``.venv-lava``.

``program`` (this interpreter) lowers and drives; ``runner`` and ``models/`` run in the
Lava environment and import nothing of the project but the reference's step rules
(``backends/reference/semantics.py``, loaded by path). May import: ``snn_graph``, and
``backends.reference.semantics`` by file path only (it is numpy alone).
"""

from .program import LavaProgram, compile_lava, lava_python

__all__ = ["LavaProgram", "compile_lava", "lava_python"]
