"""Errors that say what is wrong, where, and how to fix it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Location:
    """A place in a source file (1-based line)."""

    file: str | None = None
    line: int | None = None

    def __str__(self) -> str:
        if self.file and self.line:
            return f"{self.file}:{self.line}"
        if self.file:
            return self.file
        if self.line:
            return f"line {self.line}"
        return ""


class GraphError(ValueError):
    """A network description that cannot be built or run.

    The message always has the shape ``FILE:LINE: what is wrong. Fix: how``
    so that a user can jump to the line and repair it.
    """

    def __init__(self, what: str, where: Location | None = None, fix: str | None = None):
        self.what = what
        self.where = where or Location()
        self.fix = fix
        super().__init__(self._format())

    def _format(self) -> str:
        place = str(self.where)
        text = f"{place}: {self.what}" if place else self.what
        if self.fix:
            text += f"\n  Fix: {self.fix}"
        return text

    def at(self, where: Location | None) -> "GraphError":
        """The same error, placed at ``where`` unless it already has a place."""
        if where is None or (self.where.file or self.where.line):
            return self
        return type(self)(self.what, where, self.fix)


class ConnectorError(GraphError):
    """A connector whose shapes or arguments do not fit its populations."""


class InputError(GraphError):
    """Input events (or an event file) that do not fit the network."""


def suggest(word: str, choices) -> str:
    """'Did you mean ...?' followed by the full list of choices."""
    import difflib

    choices = list(choices)
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1)
    known = ", ".join(str(c) for c in choices)
    if close:
        return f"did you mean '{close[0]}'? Known: {known}"
    return f"known: {known}"


#: top-level module -> the extra that installs it
EXTRA_OF_MODULE = {
    "torch": "torch", "numba": "torch", "llvmlite": "torch", "norse": "norse",
    "brian2": "brian2", "Cython": "brian2",
    "spynnaker": "spinnaker", "pyNN": "pynn",
    "nir": "nir", "scipy": "nir",
    "h5py": "events", "aedat": "events",
    "serial": "live", "dv_processing": "live",
    "dask": "sweeps", "distributed": "sweeps",
    "pygame": "sim",
    "imageio_ffmpeg": "video",
}


def not_installed(module: str) -> str:
    """``is not installed; it comes with the X extra: pip install 'snn-compile[X]'`` for a module of an extra."""
    extra = EXTRA_OF_MODULE[module]
    return f"is not installed; it comes with the {extra} extra: pip install 'snn-compile[{extra}]'"


def require(modules, what: str) -> None:
    """A GraphError in one line when a module of an extra that ``what`` needs is not installed."""
    import importlib.util

    for m in modules:
        if importlib.util.find_spec(m) is None:
            raise GraphError(f"{what} needs {m}, which {not_installed(m)}")
