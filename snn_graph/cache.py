"""Where the project keeps what is slow to build (Brian2 code, sPyNNaker reports, shared simulations).

Inside the project's own ``.cache`` folder, never in $HOME; ``SNN_COMPILE_CACHE``
moves every cache of the project at once.
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]


def cache_dir(name: str) -> Path:
    """``<cache root>/<name>`` (not created)."""
    return Path(os.environ.get("SNN_COMPILE_CACHE") or PROJECT / ".cache") / name
