"""Lowering to PyTorch tensors (Norse-style cells), CPU and CUDA, batched."""

from .program import TorchProgram, compile_torch

__all__ = ["TorchProgram", "compile_torch"]
