"""Lowering to Brian2 (runtime numpy/cython and C++ standalone), spike-identical to the reference."""

from .models import MODELS, RECEPTOR_VARIABLE
from .program import Brian2Program, compile_brian2

__all__ = ["MODELS", "RECEPTOR_VARIABLE", "Brian2Program", "compile_brian2"]
