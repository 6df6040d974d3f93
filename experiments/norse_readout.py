"""The sP network's angle readout learnt in Norse, written back, and deployed (docs/norse.md).

The readout's 8 x 36 weights (DS population k -> readout neuron j; the paper's Gaussian
``w_kj``, sigma 30 deg) are learnt by gradient descent on the direction error, with Norse's
SuperSpike surrogate, over straight synthetic crossings (``events.synthetic.moving_disc``), twice:
starting from the Gaussian, and starting from a flat readout (every DS neuron to every readout
neuron with the Gaussian's mean weight, times a random factor each, so it knows no angle). Each is
written back into the graph (``to_graph``) and compared with the Gaussian readout on held-out
crossings (other angles, another speed, sideways offsets) on the reference target; the better one
is deployed for SpiNNaker and mapped on a virtual SpiNN-5 board.

What is trained: the network up to the DS populations is fixed, so their spikes are computed once
per crossing (on the torch target, spike-identical to the reference) and the readout alone, fed by
them, is the Norse module (``to_module`` of that part of the graph, ``trainable`` one factor per
projection and readout neuron: ``"post"``), unrolled over every crossing at once. The loss of a
crossing is the mean direction error of its 10 ms windows: with ``s_w`` the population vector of
window w (readout spike counts times ``e^{i phi_j}``) and ``u`` the true direction,
``1 - s_w . u / (|s_w| + 1)``: 1 - cos(error) where the readout says much, 1 where it is silent (so
the early windows of a crossing, where the estimate forms, count as much as the rest, and silence
is no way out). Adam, the gradient clipped to norm 1, the weights clamped at 0.

    .venv/bin/python -m experiments.norse_readout [--epochs 60] [--lr 0.01 0.05] [--out docs/figures]
        [--work norse_readout] [--no-map]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from events.synthetic import moving_disc
from pinball_model import load_pinball
from pinball_model.decode import N_READOUT, readout_angles, readout_counts_by_window
from snn_graph import AllToAll, Graph, Population, SpikeSource

from .metrics import ang_diff

READOUT = "angle_readout"
WINDOW_MS = 10
#: training crossings: every 10 deg at two speeds; held out: the angles between them, another speed, offsets
TRAIN = [(float(a), v, 0.0) for v in (400.0, 700.0) for a in range(0, 360, 10)]
HELD_OUT = [(a + 5.0, 550.0, off) for a, off in zip(range(0, 360, 10), [-6.0, 0.0, 6.0] * 12)]


def readout_part(graph: Graph, start: str = "flat") -> Graph:
    """The readout and what drives it: each DS population that projects onto it as a source of its shape,
    its projections and its lateral inhibition. ``start="flat"``: every DS neuron reaches every readout neuron
    with one weight, the mean of the Gaussian's (the readout knows no angle); ``"gaussian"``: as the graph has it."""
    import dataclasses

    projs = [p for p in graph.projections if p.post == READOUT]
    ds = [p for p in projs if p.pre != READOUT]
    if start == "flat":
        mean = float(np.mean(np.concatenate([graph.expand(p).weight for p in ds])))
        projs = [dataclasses.replace(p, connector=AllToAll(), weight=mean) if p in ds else p for p in projs]
    pops = {p.pre: Population(p.pre, graph.populations[p.pre].shape, SpikeSource()) for p in ds}
    pops[READOUT] = graph.populations[READOUT]
    return Graph(pops, projs, graph.dt, "angle_readout_part")


def ds_spikes(graph: Graph, runs: list, target: str) -> list:
    """Per crossing: (events, duration, every DS population's (steps, indices))."""
    from backends import compile

    program = compile(graph, target)
    pre = [n for n in readout_part(graph).populations if n != READOUT]
    out = []
    for angle, speed, offset in runs:
        events, duration = moving_disc(angle, speed, offset_px=offset)
        rec = program.run(events, duration)
        out.append((events, duration, {n: rec.spikes[n] for n in pre}))
    return out


def dense_inputs(part: Graph, data: list, torch):
    """(T, B, n) 0/1 tensors per DS population over the batch of crossings (T: the longest)."""
    T = int(max(d for _, d, _ in data))
    x = {n: torch.zeros(T, len(data), p.size, dtype=torch.float64) for n, p in part.populations.items()
         if p.is_source}
    for b, (_, _, spikes) in enumerate(data):
        for n, (steps, idx) in spikes.items():
            x[n][torch.as_tensor(steps), b, torch.as_tensor(idx)] = 1.0
    return x


def direction_loss(z, angles_deg, lengths, torch):
    """Each crossing's mean over its 10 ms windows of ``1 - s_w . u / (|s_w| + 1)``: 1 - cos(error) where the
    readout says much, 1 where it is silent (silence is no answer), averaged over crossings (z: (T, B, 36))."""
    T, B, _ = z.shape
    phi = torch.tensor(np.deg2rad(np.arange(N_READOUT) * 360.0 / N_READOUT), dtype=z.dtype)
    n_w = T // WINDOW_MS
    counts = z[:n_w * WINDOW_MS].reshape(n_w, WINDOW_MS, B, N_READOUT).sum(1)  # (windows, B, 36)
    live = (torch.arange(n_w)[:, None] * WINDOW_MS < torch.as_tensor(lengths)[None, :]).to(z.dtype)
    sx, sy = counts @ torch.cos(phi), counts @ torch.sin(phi)
    u = torch.tensor(np.deg2rad(angles_deg), dtype=z.dtype)
    norm = torch.sqrt(sx ** 2 + sy ** 2 + 1e-9)
    along = sx * torch.cos(u) + sy * torch.sin(u)
    per = ((1.0 - along / (norm + 1.0)) * live).sum(0) / live.sum(0)
    return per.mean()


def train(graph: Graph, data: list, runs: list, epochs: int, lr: float, start: str = "flat", seed: int = 0,
          log=print):
    """The trained readout part (a NorseNetwork, from ``start``: :func:`readout_part`, flat with each factor drawn
    from U(0.5, 1.5) by ``seed``) and its loss per epoch; with ``epochs=0``, the start and its loss."""
    import torch

    from backends.norse import to_module

    if start not in ("gaussian", "flat"):
        raise ValueError(f"unknown start {start!r}: gaussian or flat")
    part = readout_part(graph, start)
    trainable = {p.label: "post" for p in part.projections if p.pre != READOUT}
    module = to_module(part, surrogate="super", trainable=trainable, exact=False)
    if start == "flat":  # identical readout neurons would stay identical: each factor starts at its own value
        rng = np.random.default_rng(seed)
        with torch.no_grad():
            for theta in module.weights.values():
                theta.copy_(torch.as_tensor(rng.uniform(0.5, 1.5, theta.shape)))
    x = dense_inputs(part, data, torch)
    angles = [a for a, _, _ in runs]
    lengths = [d for _, d, _ in data]
    if epochs == 0:  # the loss of the start, and nothing learnt
        with torch.no_grad():
            return module, float(direction_loss(module(x)[0][READOUT], angles, lengths, torch))
    opt = torch.optim.Adam(module.parameters(), lr=lr)
    losses = []
    for epoch in range(epochs):
        opt.zero_grad()
        z, _ = module(x)
        loss = direction_loss(z[READOUT], angles, lengths, torch)
        loss.backward()
        # back through hundreds of steps of lateral inhibition the gradient grows without bound (~1e32 here):
        # its direction descends (checked by stepping along it), so it is clipped to norm 1
        torch.nn.utils.clip_grad_norm_(module.parameters(), 1.0)
        opt.step()
        module.clamp_()
        losses.append(float(loss.detach()))
        if epoch % 10 == 0 or epoch == epochs - 1:
            log(f"epoch {epoch:3d}: loss {losses[-1]:.4f}")
    return module, losses


def with_trained_readout(graph: Graph, module) -> Graph:
    """``graph`` with the readout projections of the trained part (``to_graph`` of it) in place of its own."""
    import dataclasses

    from backends.norse import to_graph

    trained = {p.label: p for p in to_graph(module).projections}
    return dataclasses.replace(graph, projections=[trained.get(p.label, p) if p.post == READOUT else p
                                                   for p in graph.projections])


def readout_errors(graph: Graph, runs: list) -> dict:
    """On the reference target, per held-out crossing: the mean angle error of the readout's 10 ms windows that
    have spikes (deg), and its lag: from the first input event to the end of the first window within 22.5 deg of
    the truth (ms; nan if none)."""
    from backends import compile

    program = compile(graph, "reference")
    mae, lag, silent = [], [], []
    for angle, speed, offset in runs:
        events, duration = moving_disc(angle, speed, offset_px=offset)
        rec = program.run(events, duration)
        edges = np.arange(0, int(duration) + WINDOW_MS, WINDOW_MS)
        ang = readout_angles(readout_counts_by_window(rec, edges))
        have = np.isfinite(ang)
        err = ang_diff(ang[have], angle)
        mae.append(float(err.mean()) if len(err) else float("nan"))
        silent.append(float(1.0 - have.mean()))
        first = float(events["t"][0]) / 1000.0
        good = np.flatnonzero(have)[err < 22.5]
        lag.append(float(edges[good[0] + 1] - first) if len(good) else float("nan"))
    return {"mae_deg": mae, "lag_ms": lag, "silent": silent}


def summary(errors: dict) -> dict:
    return {"mae_deg": round(float(np.nanmean(errors["mae_deg"])), 2),
            "median_lag_ms": round(float(np.nanmedian(errors["lag_ms"])), 1),
            "never_within_22_5": int(np.isnan(errors["lag_ms"]).sum()),
            "silent_windows_pct": round(100 * float(np.mean(errors["silent"])), 1)}


def readout_matrix(graph: Graph) -> np.ndarray:
    """(8, 36): the summed weight of each DS population onto each readout neuron (its neurons' weights)."""
    pre = [p for p in graph.projections if p.post == READOUT and p.pre != READOUT]
    m = np.zeros((len(pre), N_READOUT))
    for k, p in enumerate(pre):
        syn = graph.expand(p)
        np.add.at(m[k], syn.post, syn.weight)
    return m


def draw(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(19, 4.2))
    deg = np.arange(N_READOUT) * 360.0 / N_READOUT
    for a, start in zip(ax[:2], STARTS):
        gauss, trained = np.array(result["weights"]["gaussian"]), np.array(result["weights"][start])
        for k in (0, 2, 5):
            line, = a.plot(deg, gauss[k], "--", lw=1)
            a.plot(deg, trained[k], "-", color=line.get_color(), label=f"DS {45 * k} deg")
        a.set(xlabel="readout neuron's angle (deg)", ylabel="summed weight (nA)",
              title=f"{LABELS[start]} (solid) vs Gaussian (dashed)")
        a.legend(fontsize=8)
    angles = [a for a, _, _ in HELD_OUT]
    for name in ("gaussian",) + STARTS:
        ax[2].plot(angles, result["held_out"][name]["mae_deg"], "o-", ms=3, label=LABELS[name])
    ax[2].set(xlabel="held-out crossing angle (deg)", ylabel="mean window angle error (deg)",
              title="held-out crossings, reference target")
    ax[2].legend(fontsize=8)
    for start in STARTS:
        ax[3].plot(result["train"][start]["losses"], label=LABELS[start])
    ax[3].axhline(result["train"]["gaussian_loss"], color="k", ls=":", lw=1, label="Gaussian")
    ax[3].set(xlabel="epoch", ylabel="training loss", title="training (Norse, SuperSpike)")
    ax[3].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


#: the two trainings: from the paper's Gaussian, and from a flat readout with random factors
STARTS = ("gaussian_start", "flat_start")
LABELS = {"gaussian": "Gaussian (paper)", "gaussian_start": "trained from the Gaussian",
          "flat_start": "trained from flat"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--epochs", type=int, default=60, help="gradient steps over the whole training set, per start (60)")
    ap.add_argument("--lr", type=float, nargs=2, default=(0.01, 0.05), metavar=("FROM_GAUSSIAN", "FROM_FLAT"),
                    help="Adam's learning rates on the per-neuron factors (0.01 from the Gaussian, 0.05 from flat)")
    ap.add_argument("--target", default="torch", help="target that computes the DS spikes (torch: exact, fast)")
    ap.add_argument("--out", default="docs/figures", help="folder of the figure and the results (JSON)")
    ap.add_argument("--work", default="norse_readout", help="folder of the trained network's YAML and its SpiNNaker "
                                                            "deployment (norse_readout/)")
    ap.add_argument("--no-map", action="store_true", help="skip the virtual-board mapping of the trained network")
    args = ap.parse_args(argv)
    out, work = Path(args.out), Path(args.work)
    out.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    graph = load_pinball()
    t0 = time.perf_counter()
    data = ds_spikes(graph, TRAIN, args.target)
    print(f"DS spikes of {len(TRAIN)} training crossings: {time.perf_counter() - t0:.1f} s")
    _, first = train(graph, data, TRAIN, 0, 0.0, "gaussian")
    result = {"train": {"crossings": len(TRAIN), "epochs": args.epochs, "gaussian_loss": first}, "held_out": {},
              "weights": {"gaussian": readout_matrix(graph).tolist()}}
    graphs = {"gaussian": graph}
    for start, lr in zip(STARTS, args.lr):
        t0 = time.perf_counter()
        module, losses = train(graph, data, TRAIN, args.epochs, lr, start.split("_")[0])
        graphs[start] = with_trained_readout(graph, module)
        result["train"][start] = {"lr": lr, "seconds": round(time.perf_counter() - t0, 1), "losses": losses}
        result["weights"][start] = readout_matrix(graphs[start]).tolist()
    t0 = time.perf_counter()
    for name, g in graphs.items():
        result["held_out"][name] = readout_errors(g, HELD_OUT)
    result["eval_seconds"] = round(time.perf_counter() - t0, 1)
    result["summary"] = {name: summary(e) for name, e in result["held_out"].items()}
    from snn_graph.yaml_io import dump

    best = min(STARTS, key=lambda s: result["summary"][s]["mae_deg"])
    dump(graphs[best], work / "pinball_trained_readout.yaml")
    result["deployed"] = best
    if not args.no_map:
        from backends import compile
        from backends.spinnaker.virtual import format_report

        program = compile(graphs[best], "spinnaker")
        program.write(work / "spinnaker")
        t0 = time.perf_counter()
        report = program.map()
        print(format_report(report))
        result["spinnaker"] = {"fits": report["fits"], "app_cores": report["n_app_cores"],
                               "chips": len(report["chips_used"]), "seconds": round(time.perf_counter() - t0, 1),
                               "routing_entries": sum(v["uncompressed"] for v in report["routing"].values())}
    draw(result, out / "norse_readout.png")
    (out / "norse_readout.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({"summary": result["summary"], "deployed": best, "spinnaker": result.get("spinnaker"),
                      "train": {k: (v if not isinstance(v, dict) else {**v, "losses": [v["losses"][0], v["losses"][-1]]})
                                for k, v in result["train"].items()}}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
