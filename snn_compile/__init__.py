"""snn-compile: declare a spiking network once in YAML, run it on any backend.

``compile(graph, target, **options) -> Program``. Each target is declared in
:data:`TARGETS` by what it is (a module that offers a factory); the registry
imports a backend only when it is asked for, so ``snn_graph`` never imports
a simulator.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from snn_graph import Graph, GraphError, Program, load


@dataclass(frozen=True)
class Target:
    name: str
    module: str
    factory: str
    description: str


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("reference", "backends.reference", "compile_reference",
               "executable specification: numpy float64, step by step (CPU)"),
    )
}


def compile(graph: Graph, target: str = "reference", **options) -> Program:  # noqa: A001 - the verb is the API
    """Lower ``graph`` to ``target`` and return a runnable :class:`Program`."""
    if target not in TARGETS:
        known = "\n".join(f"  {t.name:<10} {t.description}" for t in TARGETS.values())
        raise GraphError(f"unknown target {target!r}", fix=f"use one of the known targets:\n{known}")
    t = TARGETS[target]
    factory = getattr(importlib.import_module(t.module), t.factory)
    return factory(graph, **options)


__all__ = ["TARGETS", "Target", "compile", "load"]
