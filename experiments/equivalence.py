"""Backend equivalence as an experiment of the report: every backend against the reference.

Each cell runs the sP network on one input with one target (and variant) and
with the reference, and records whether the spike trains are identical, the
spike count per population and the cosine similarity of time-averaged
activity — DESIGN.md's "exact" and "close" equivalence, in the report beside
the paper's figures so that a reader sees which backend produced them.
"""

from __future__ import annotations

from pathlib import Path

from backends.equivalence import claims_exact, parse_spec

from .base import Experiment, compiled, register, write_table

#: the variants compared with the reference (``--check`` names); which must be identical is the target
#: registry's word (backends/__init__.py: ``Target.exact``, ``Option.inexact``)
VARIANTS = ("torch", "torch:float32", "brian2", "reference:fixed")


def exact(label: str) -> bool:
    _, target, options = parse_spec(label)
    return claims_exact(target, options)


def _inputs(quick: bool):
    return [(45, 500)] if quick else [(0, 200), (45, 500), (135, 1000), (270, 500)]


def cells(quick: bool, backend: str) -> list[dict]:
    labels = ["torch", "reference:fixed"] if quick else list(VARIANTS)
    return [{"variant": v, "angle": a, "speed": s} for v in labels for a, s in _inputs(quick)]


def _program(target, options):
    return compiled(("pinball",), target, **options)


def run_cell(cell: dict) -> dict:
    from events.synthetic import moving_disc

    events, duration = moving_disc(cell["angle"], cell["speed"])
    _, target, options = parse_spec(cell["variant"])
    ref = _program("reference", {}).run(events, duration)
    rec = _program(target, options).run(events, duration)
    out = {"identical": bool(ref.same_spikes(rec)), "duration_ms": duration}
    graph = _program("reference", {}).graph
    from backends.equivalence import cosine

    cos, err = [], []
    for pop, p in graph.populations.items():
        a = ref.per_neuron(pop, p.size).astype(float)
        b = rec.per_neuron(pop, p.size).astype(float)
        cos.append(cosine(a, b))
        err.append(abs(b.sum() - a.sum()) / max(a.sum(), 1.0))
    out["min_cosine"] = min(cos)
    out["max_count_error"] = max(err)
    out["spikes_reference"] = int(sum(ref.counts().values()))
    out["spikes_target"] = int(sum(rec.counts().values()))
    return out


def report(rows: list[dict], out_dir: Path) -> str:
    rows = sorted(rows, key=lambda r: (r["variant"], r["angle"], r["speed"]))
    table = write_table(rows, Path(out_dir) / "equivalence",
                        ["variant", "angle", "speed", "identical", "spikes_reference", "spikes_target",
                         "max_count_error", "min_cosine"])
    bad = [r for r in rows if exact(r["variant"]) and not r["identical"]]
    verdict = ("Every exact backend produced the reference's spike trains on every input."
               if not bad else f"NOT EQUIVALENT: {len(bad)} exact runs differ from the reference.")
    return (f"{verdict} `max_count_error` is the largest relative spike-count difference of a "
            f"population, `min_cosine` the smallest cosine similarity of per-neuron counts "
            f"(DESIGN.md, equivalence).\n\n{table}\n")


EXPERIMENT = register(Experiment("equivalence", "Backend equivalence", cells, run_cell, report, order=5))
