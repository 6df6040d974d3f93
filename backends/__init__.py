"""Lowerings of snn_graph networks: one folder per target, and the registry that picks one.

May import: ``snn_graph`` and each target's own simulator. A target's folder
never imports another target's. ``compile(graph, target, **options)`` imports
a target only when it is asked for, so ``import backends`` loads no simulator.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from snn_graph import Graph, GraphError, Program
from snn_graph.errors import require


@dataclass(frozen=True)
class Option:
    """One option of a target's factory. ``values``: the values a command line may give (and the
    ``--check`` variants ``target:value`` name); ``inexact``: those of them that give up spike identity
    with the reference; ``flag``: the option is a flag of ``snn-compile`` (its help says what it does
    on this target)."""

    name: str
    help: str = ""
    values: tuple = ()
    inexact: tuple = ()
    flag: bool = False
    open: bool = False  # ``values`` are the usual ones, not all (a device index: cuda:1)


@dataclass(frozen=True)
class Target:
    name: str
    module: str
    factory: str
    description: str
    options: tuple = ()  # the factory's options (Option)
    #: spike-identical to the reference with its default options (an Option's ``inexact`` values give it up)
    exact: bool = True
    #: the modules it needs beyond the core install (their extras: snn_graph.errors.EXTRA_OF_MODULE)
    requires: tuple = ()

    def option_names(self) -> tuple:
        return tuple(o.name for o in self.options)

    def claims_exact(self, options: dict) -> bool:
        """Whether this target, with ``options``, must give the reference's spikes bit for bit."""
        return self.exact and not any(_matches(options.get(o.name), o.inexact) for o in self.options if o.inexact)

    def variant(self, value: str) -> dict:
        """The options a ``--check`` variant ``name:value`` stands for, or {} where no option takes it."""
        return next(({o.name: value} for o in self.options if value in o.values), {})


def _matches(value, values: tuple) -> bool:
    """``value`` is one of ``values``, or one of them with an index (``cuda:1`` is ``cuda``)."""
    return isinstance(value, str) and (value in values or value.partition(":")[0] in values)


_PROGRESS = Option("progress", "show a progress bar (None: on a terminal, for runs of 2000 steps or more)")

TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("reference", "backends.reference", "compile_reference",
               "executable specification: numpy float64, step by step (CPU); precision=fixed follows "
               "sPyNNaker's S16.15 arithmetic",
               (_PROGRESS, Option("record_v", "populations whose membrane potential is recorded"),
                Option("record_syn", "populations whose synaptic state (excitatory, inhibitory) is recorded"),
                Option("precision", "float64 (the specification, default) or fixed (sPyNNaker's S16.15 arithmetic "
                                    "and 16-bit weights: predicts a SpiNNaker board run)",
                       ("float64", "fixed"), ("fixed",), flag=True),
                Option("ring_buffer_shifts", "precision fixed: the board's weight shift per population and receptor"))),
        Target("torch", "backends.torch", "compile_torch",
               "PyTorch tensors, CPU or CUDA, float64 (exact) or float32, batched",
               (Option("dtype", "float64 (exact, default) or float32", ("float64", "float32"), ("float32",), flag=True),
                Option("device", "cpu (default) or cuda (cuda:N for another GPU)", ("cpu", "cuda"), ("cuda",),
                       flag=True, open=True),
                Option("batch", "independent streams run side by side"),
                Option("connectivity", "auto, event or structured (dense per window)"),
                Option("kernel", "auto, engine, cpu or torch"), _PROGRESS,
                Option("chunk_elements", "elements per window of the tensor path"),
                Option("record_v", "populations whose membrane potential is recorded (the tensor path steps them)"),
                Option("record_syn", "populations whose synaptic state is recorded (the tensor path steps them)")),
               requires=("torch",)),
        Target("norse", "backends.norse", "compile_norse",
               "Norse (norse 1.1.0) cells and synapse modules, one torch.nn.Module, float64 (exact) or float32, "
               "CPU or CUDA; trainable through snn_compile.norse",
               (Option("dtype", "float64 (exact, default) or float32", ("float64", "float32"), ("float32",), flag=True),
                Option("device", "cpu (default) or cuda (cuda:N for another GPU)", ("cpu", "cuda"), ("cuda",),
                       flag=True, open=True),
                Option("batch", "independent streams run side by side"), _PROGRESS,
                Option("record_v", "populations whose membrane potential is recorded")),
               requires=("norse",)),  # the norse extra brings torch with it
        Target("brian2", "backends.brian2", "compile_brian2",
               "Brian2 NeuronGroups/Synapses: device runtime (numpy, cython) or cpp_standalone",
               (Option("device", "runtime (default) or cpp_standalone", ("runtime", "cpp_standalone"), flag=True),
                Option("codegen", "runtime code generation: numpy (default) or cython (compiles for minutes, once)",
                       ("numpy", "cython"), flag=True),
                Option("batch", "independent streams run side by side"), _PROGRESS,
                Option("record_v", "populations whose membrane potential is recorded (device runtime)"),
                Option("record_syn", "populations whose synaptic state is recorded (device runtime)")),
               requires=("brian2",)),
        Target("lava", "backends.lava", "compile_lava",
               "Lava (lava-nc 0.10.0) processes, one per population, float64 models stepping with the "
               "reference's operations; runs in .venv-lava (Python 3.10)",
               (_PROGRESS, Option("timeout_s", "seconds the Lava runner may take to answer"))),
        Target("spinnaker", "backends.spinnaker", "compile_spinnaker",
               "PyNN script for sPyNNaker: -o DIR writes a deployment, --map maps it on a virtual SpiNN-5 "
               "board; executing needs a configured board",
               (Option("source_file", "the network file named in the deployment"),), exact=False),
    )
}


def compile(graph: Graph, target: str = "reference", **options) -> Program:  # noqa: A001 - the verb is the API
    """Lower ``graph`` to ``target`` and return a runnable :class:`Program`."""
    if target not in TARGETS:
        known = "\n".join(f"  {t.name:<10} {t.description}" for t in TARGETS.values())
        raise GraphError(f"unknown target {target!r}", fix=f"use one of the known targets:\n{known}")
    t = TARGETS[target]
    unknown = [k for k in options if k not in t.option_names()]
    if unknown:
        raise GraphError(f"target {target!r} has no option {unknown[0]!r}",
                         fix=f"its options are: {', '.join(t.option_names()) or 'none'}")
    require(t.requires, f"target {target!r}")
    factory = getattr(importlib.import_module(t.module), t.factory)
    return factory(graph, **options)


__all__ = ["TARGETS", "Option", "Target", "compile"]
