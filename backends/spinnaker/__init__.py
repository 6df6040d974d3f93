"""Lowering to PyNN for sPyNNaker: a generated deployment and a virtual-board mapping."""

from .generate import write_deployment
from .program import SpiNNakerProgram, compile_spinnaker

__all__ = ["SpiNNakerProgram", "compile_spinnaker", "write_deployment"]
