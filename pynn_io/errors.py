"""The front end's error: what a PyNN script asked for that cannot be built, at the script's line."""

from __future__ import annotations

import os
import sys

from snn_graph.errors import GraphError, Location

#: folders whose frames are not the user's script (PyNN, its helpers, this front end, the face)
_LIBRARY_PARTS = (f"{os.sep}pyNN{os.sep}", f"{os.sep}pynn_io{os.sep}", f"{os.sep}snn_compile{os.sep}",
                  f"{os.sep}lazyarray", f"{os.sep}numpy{os.sep}", f"{os.sep}neo{os.sep}", "<frozen ")


def script_line() -> Location:
    """The innermost frame of the calling script (the first frame outside PyNN and this front end)."""
    frame = sys._getframe(1)
    while frame is not None:
        name = frame.f_code.co_filename
        if not any(part in name for part in _LIBRARY_PARTS):
            return Location(name, frame.f_lineno)
        frame = frame.f_back
    return Location()


class PyNNError(GraphError):
    """A PyNN call the IR cannot express (a refusal) or cannot accept, placed at the script's line."""

    def __init__(self, what: str, where: Location | None = None, fix: str | None = None):
        super().__init__(what, where or script_line(), fix)


class Refused(PyNNError, NotImplementedError):
    """A PyNN feature snn-compile does not model (a cell type, plasticity, a device): never approximated."""
