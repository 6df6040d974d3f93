"""Equivalence of targets: the suite behind ``snn-compile FILE --check reference,torch,brian2``.

Every named target runs the network on the same input. Per population it
prints whether each target's spike trains are identical to the first
target's (same step, same neuron), the spike counts, and the cosine
similarity of time-averaged activity (spike count per neuron; the measure of
the NIR paper). Targets that should be exact (float64 torch, brian2) and are
not make the command exit 1; which targets and variants claim exactness is the
registry's word (``Target.exact``, ``Option.inexact``).
"""

from __future__ import annotations

import time

import numpy as np

from snn_graph import GraphError

from . import TARGETS, compile

def claims_exact(name: str, options: dict) -> bool:
    """Whether a target with these options claims spike identity with the reference: the registry's
    ``Target.exact`` and its options' ``inexact`` values (backends/__init__.py) say so."""
    return TARGETS[name].claims_exact(options)


def parse_spec(spec: str):
    """'torch', 'torch:float32', 'brian2:cpp_standalone', 'torch:cuda' -> (label, target, options); a
    variant is a value one of the target's options takes (``Option.values`` in the registry)."""
    name, _, variant = spec.strip().partition(":")
    if name not in TARGETS:
        compile(None, name)  # the error that lists the known targets
    options = TARGETS[name].variant(variant) if variant else {}
    if variant and not options:
        known = [f"{name}:{v}" for o in TARGETS[name].options for v in o.values]
        raise GraphError(f"unknown variant {variant!r} of target {name!r}",
                         fix=f"use one of {', '.join(known)}")
    return spec.strip(), name, options


def cosine(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 and nb == 0:
        return 1.0
    if na == 0 or nb == 0:
        return 0.0
    return float(a @ b / (na * nb))


def parse_specs(specs) -> list[tuple[str, str, dict]]:
    """(label, target, options) of each spec; at least two, every target known."""
    targets = [parse_spec(s) for s in specs if s.strip()]
    if len(targets) < 2:
        raise GraphError("--check needs at least two targets", fix="e.g. --check reference,torch,brian2")
    return targets


def check_targets(graph, specs, events, duration_ms: float, what: str = "the given events", progress=None) -> int:
    """Run every target of ``specs`` on ``events`` for ``duration_ms``, print the
    per-population comparison with the first, return 1 if exact targets differ."""
    targets = parse_specs(specs)
    print(f"checking {', '.join(t[0] for t in targets)} on {graph.name!r}: {what}, {duration_ms:g} ms")
    recs = {}
    for label, name, options in targets:
        t0 = time.perf_counter()
        opts = dict(options)
        if "progress" in TARGETS[name].option_names():
            opts["progress"] = progress
        recs[label] = compile(graph, name, **opts).run(events, duration_ms)
        print(f"  ran {label:<24} {time.perf_counter() - t0:7.2f} s")
    base_label = targets[0][0]
    base = recs[base_label]
    print()
    header = f"{'population':<16}" + "".join(f"{t[0]:>24}" for t in targets)
    print(header + "   (spike count; = identical to " + base_label + ", cos: cosine similarity of rates)")
    exact = {label: claims_exact(name, options) for label, name, options in targets}
    failed = []
    for pop in graph.layer_order():
        size = graph.populations[pop].size
        cells = []
        for label, _, _ in targets:
            r = recs[label]
            same = np.array_equal(r.times(pop), base.times(pop)) and np.array_equal(r.indices(pop), base.indices(pop))
            cos = cosine(r.per_neuron(pop, size).astype(float), base.per_neuron(pop, size).astype(float))
            mark = "=" if same else f"cos {cos:.4f}"
            cells.append(f"{len(r.times(pop)):>10,} {mark:>12}")
            if not same and exact[label] and exact[base_label]:
                failed.append((label, pop))
        print(f"{pop:<16}" + "".join(f"{c:>24}" for c in cells))
    print()
    if failed:
        print("NOT EQUIVALENT: " + ", ".join(f"{label} differs on {pop}" for label, pop in failed))
        return 1
    print("all exact targets are spike-identical to " + base_label)
    return 0
