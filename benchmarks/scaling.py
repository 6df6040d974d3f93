"""How the cost grows with the work: x real time against input event rate and network size.

One run, every CPU backend on the same inputs:

- event rate: the sP network (RF 3, 128 x 128) on a ball crossing at 500 px/s
  alone, then with 1, 10, 100, 300 and 1,000 Hz per pixel of background noise
  added (10^4 to 10^7 events/s);
- network size: the ball alone on the builder's RF 3, 5, 7, 9 and 11
  variants, and on a 256 x 256 input (the ball scaled to it).

Backends: the reference, the torch engine (the CPU default), the torch
window kernel it replaced, and Brian2 runtime (numpy) with ``--brian2``. Beside
them, the machine's limit: a compiled kernel that only turns the events into the
input's spikes and scatters each into the first layer (no neuron is updated),
on the same events.
Writes a table (Markdown) and a PNG plot. Not a test: shared, noisy machines.

    .venv/bin/python benchmarks/scaling.py [--duration 441] [--repeat 3] [--brian2] [--out benchmarks/results/scaling]
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from events.synthetic import moving_disc, noise_events
from pinball_model import build_pinball
from snn_graph import make_events


def merged(a, b):
    ev = np.concatenate([a, b])
    return make_events(ev["x"], ev["y"], ev["t"], ev["p"])


def scatter_only(graph):
    """The machine's limit: the events to the input's spikes (snn_graph.program.source_spikes), and each
    spike added into its first-layer synapses; nothing else."""
    from numba import njit

    from snn_graph.graph import csr_indptr
    from snn_graph.program import _crop, source_spikes

    src = graph.sources()[0]
    proj = next(p for p in graph.projections if p.pre == src.name)
    syn = graph.expand(proj)
    order = np.lexsort((np.arange(len(syn.pre)), syn.pre))
    pre, post, w = (np.asarray(a)[order] for a in (syn.pre, syn.post, syn.weight))
    indptr = csr_indptr(pre, src.size).astype(np.int64)
    post, w = post.astype(np.int64), w.astype(np.float64)
    acc = np.zeros(graph.populations[proj.post].size)

    @njit(cache=False, nogil=True)
    def scatter(idx, indptr, post, w, acc):
        for i in idx:
            for s in range(indptr[i], indptr[i + 1]):
                acc[post[s]] += w[s]

    class Limit:
        def run(self, events, duration_ms):
            _, idx = source_spikes(_crop(events, duration_ms * 1000.0), src, graph.dt)  # as Program.run does
            scatter(idx, indptr, post, w, acc)

    return Limit()


def backends(with_brian2: bool):
    from backends import compile

    out = {"reference": lambda g: compile(g, "reference", progress=False),
           "torch engine": lambda g: compile(g, "torch", kernel="engine", progress=False),
           "torch window kernel (before)": lambda g: compile(g, "torch", kernel="cpu", progress=False)}
    if with_brian2:
        out["brian2 runtime numpy"] = lambda g: compile(g, "brian2", progress=False)
    out["limit: events to the first layer only"] = scatter_only
    return out


def cases(duration_ms: float):
    ball, d = moving_disc(45, 500)
    d = min(d, duration_ms)
    ball = ball[ball["t"] < d * 1000]
    g3 = build_pinball()
    yield "event rate", "ball", g3, ball, d
    for hz in (1, 10, 100, 300, 1000):
        yield "event rate", f"ball + {hz} Hz/px noise", g3, merged(ball, noise_events(hz, d, seed=hz)), d
    for rf in (5, 7, 9, 11):
        yield "network size", f"RF {rf}", build_pinball(rf_size=rf), ball, d
    big, d2 = moving_disc(45, 1000, radius=30.0, size=256)
    d2 = min(d2, duration_ms)
    yield "network size", "256 x 256 input", build_pinball(input_size=256), big[big["t"] < d2 * 1000], d2


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=441.0, help="simulated ms per case at most (default 441)")
    ap.add_argument("--brian2", action="store_true", help="also Brian2 runtime (numpy; slow)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per case, the fastest kept (default 3)")
    ap.add_argument("--out", default="benchmarks/results/scaling", help="table and plot path stem")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    rows = []
    makers = backends(args.brian2)
    for group, label, graph, events, d in cases(args.duration):
        for name, make in makers.items():
            prog = make(graph)
            prog.run(events, d)  # warm-up: compilation, caches
            wall = float("inf")
            for _ in range(args.repeat):  # the fastest of the runs: the machine is shared
                t0 = time.perf_counter()
                prog.run(events, d)
                wall = min(wall, time.perf_counter() - t0)
            rows.append(dict(group=group, case=label, backend=name, neurons=graph.n_neurons,
                             events_per_s=len(events) / (d / 1000.0), x_real_time=d / 1000.0 / wall))
            print(f"{group:<13} {label:<24} {name:<30} {graph.n_neurons:>8,} neurons "
                  f"{rows[-1]['events_per_s']:>12,.0f} ev/s {rows[-1]['x_real_time']:>9.2f}x real time", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    names = list(makers)
    lines = ["| group | case | neurons | events/s | " + " | ".join(f"{n} (x RT)" for n in names) + " |",
             "|---|---|---:|---:|" + "---:|" * len(names)]
    for key in dict.fromkeys((r["group"], r["case"]) for r in rows):
        sel = {r["backend"]: r for r in rows if (r["group"], r["case"]) == key}
        first = next(iter(sel.values()))
        lines.append(f"| {key[0]} | {key[1]} | {first['neurons']:,} | {first['events_per_s']:,.0f} | "
                     + " | ".join(f"{sel[n]['x_real_time']:.2f}" for n in names) + " |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, group, xkey, xlabel in ((axes[0], "event rate", "events_per_s", "input events per second"),
                                    (axes[1], "network size", "neurons", "neurons")):
        for n in names:
            pts = sorted((r[xkey], r["x_real_time"]) for r in rows if r["group"] == group and r["backend"] == n)
            if group == "network size":  # the RF 3 point of the event-rate group is the smallest network
                base = next(r for r in rows if r["case"] == "ball" and r["backend"] == n)
                pts = sorted(pts + [(base["neurons"], base["x_real_time"])])
            ax.plot(*zip(*pts), "o-", label=n)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("x real time")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_title(f"cost against {group}")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
