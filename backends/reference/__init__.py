"""The executable specification: plain numpy, float64, readable before fast."""

from .simulator import ReferenceProgram, compile_reference

__all__ = ["ReferenceProgram", "compile_reference"]
