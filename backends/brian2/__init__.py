"""Lowering to Brian2 (runtime numpy/cython and C++ standalone), spike-identical to the reference."""

from .program import NEURON_CONSTANTS, RECEPTOR_VARIABLE, Brian2Program, compile_brian2

__all__ = ["NEURON_CONSTANTS", "RECEPTOR_VARIABLE", "Brian2Program", "compile_brian2"]
