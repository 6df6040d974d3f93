"""Lowerings of snn_graph networks: one folder per target, and the registry that picks one.

May import: ``snn_graph`` and each target's own simulator. A target's folder
never imports another target's. ``compile(graph, target, **options)`` imports
a target only when it is asked for, so ``import backends`` loads no simulator.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from snn_graph import Graph, GraphError, Program


@dataclass(frozen=True)
class Target:
    name: str
    module: str
    factory: str
    description: str
    options: tuple = ()  # option names the factory accepts


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("reference", "backends.reference", "compile_reference",
               "executable specification: numpy float64, step by step (CPU); precision=fixed follows "
               "sPyNNaker's S16.15 arithmetic", ("progress", "record_v", "precision", "ring_buffer_shifts")),
        Target("torch", "backends.torch", "compile_torch",
               "PyTorch tensors, CPU or CUDA, float64 (exact) or float32, batched",
               ("dtype", "device", "batch", "connectivity", "kernel", "progress", "chunk_elements")),
        Target("brian2", "backends.brian2", "compile_brian2",
               "Brian2 NeuronGroups/Synapses: device runtime (numpy, cython) or cpp_standalone",
               ("device", "codegen", "batch", "progress")),
        Target("lava", "backends.lava", "compile_lava",
               "Lava (lava-nc 0.10.0) processes, one per population, float64 models stepping with the "
               "reference's operations; runs in .venv-lava (Python 3.10)", ("progress", "timeout_s")),
        Target("spinnaker", "backends.spinnaker", "compile_spinnaker",
               "PyNN script for sPyNNaker: -o DIR writes a deployment, --map maps it on a virtual SpiNN-5 "
               "board; executing needs a configured board", ("source_file",)),
    )
}


def compile(graph: Graph, target: str = "reference", **options) -> Program:  # noqa: A001 - the verb is the API
    """Lower ``graph`` to ``target`` and return a runnable :class:`Program`."""
    if target not in TARGETS:
        known = "\n".join(f"  {t.name:<10} {t.description}" for t in TARGETS.values())
        raise GraphError(f"unknown target {target!r}", fix=f"use one of the known targets:\n{known}")
    t = TARGETS[target]
    unknown = [k for k in options if k not in t.options]
    if unknown:
        raise GraphError(f"target {target!r} has no option {unknown[0]!r}",
                         fix=f"its options are: {', '.join(t.options) or 'none'}")
    factory = getattr(importlib.import_module(t.module), t.factory)
    return factory(graph, **options)


__all__ = ["TARGETS", "Target", "compile"]
