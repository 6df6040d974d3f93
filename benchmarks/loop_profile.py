"""Where the closed loop's time goes: wall time per package of each stage of `snn-pinball loop`.

Runs the loop (binary gate, network decoder, torch engine, the paper's game) with every stage wrapped
in a timer, once to load the compiled kernels and once measured, and prints (and with --out writes as
Markdown) each stage's share: µs per call, calls per package, µs per package. Stages nest: an indented
row is part of the row above it. The timers cost about 0.1 µs per call. Not a test: shared, noisy
machines.

    .venv/bin/python benchmarks/loop_profile.py [--episodes 6] [--seed 1] [--out benchmarks/results/loop_profile.md]
"""

from __future__ import annotations

import argparse
import collections
import os
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import backends.torch.engine as engine  # noqa: E402
import backends.torch.program as torch_program  # noqa: E402
import closed_loop.decoder as decoder  # noqa: E402
import closed_loop.loop as loop  # noqa: E402
import closed_loop.policy as policy  # noqa: E402
import events.packaging as packaging  # noqa: E402
import sim.camera as camera  # noqa: E402
import sim.pinball as pinball  # noqa: E402
import sim.render as render  # noqa: E402
import snn_graph.program as program  # noqa: E402

#: (object, attribute, label, depth): the stages, in the order a package meets them
STAGES = [
    (pinball.PinballSim, "step", "physics (one frame)", 0),
    (render.Renderer, "render", "renderer", 0),
    (camera.EventCamera, "set_frame", "camera: set_frame", 0),
    (camera.EventCamera, "advance", "camera: advance", 0),
    (camera, "_pixel_pass", "pixel pass", 1),
    (camera, "_sorted_events", "event sort", 1),
    (packaging.StreamPackager, "feed", "packaging (AECP)", 0),
    (loop, "retime", "retime to steps", 0),
    (program.Program, "step", "program.step", 0),
    (program.Program, "_source_spikes", "source spikes", 1),
    (engine.Stream, "advance_split", "engine and split by population (compiled)", 1),
    (torch_program.TorchProgram, "_split_recording", "recording", 1),
    (decoder.LoopDecoder, "decode", "decoder", 0),
    (policy.StrikePolicy, "act", "policy", 0),
]


def _wrap(acc, calls, obj, name, label):
    f = getattr(obj, name)

    def timed(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            acc[label] += time.perf_counter() - t0
            calls[label] += 1

    setattr(obj, name, timed)
    return f


def run(episodes: int, seed: int):
    """The loop as ``snn-pinball loop --episodes N --seed S`` plays it (the paper's network and loop)."""
    from backends import compile
    from pinball_model import load_network

    program = compile(load_network("paper"), "torch")
    lp = loop.ClosedLoop(program, regime="binary", seed=seed, table="upstream", n_episodes=episodes,
                         max_episode_s=20.0, **loop.loop_settings("paper"))
    return lp.run()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", help="also write the table as Markdown here")
    a = ap.parse_args()
    run(1, a.seed)  # loads the compiled kernels
    acc, calls = collections.Counter(), collections.Counter()
    originals = [(obj, name, _wrap(acc, calls, obj, name, label)) for obj, name, label, _ in STAGES]
    try:
        m = run(a.episodes, a.seed)
    finally:
        for obj, name, f in originals:
            setattr(obj, name, f)
    n_pk = m["packages"]
    lines = [f"Closed loop, {a.episodes} balls (seed {a.seed}), binary gate, torch engine, paper's game: "
             f"{m['sim_s']:.1f} s of game in {m['wall_s']:.2f} s, {m['realtime_factor']:.1f}x real time, "
             f"{n_pk} packages ({m['package_ms_mean']:.1f} ms of game each), "
             f"{m['loop_ms_per_package'] * 1000:.0f} µs per package.", "",
             "| stage | µs per call | calls per package | µs per package | share of the loop |",
             "|---|---:|---:|---:|---:|"]
    per_pk_total = m["loop_ms_per_package"] * 1000
    for _, _, label, depth in STAGES:
        if not calls[label]:
            continue
        per_pk = acc[label] * 1e6 / n_pk
        name = ("&nbsp;&nbsp;&nbsp;&nbsp;" * depth) + label
        lines.append(f"| {name} | {acc[label] * 1e6 / calls[label]:.1f} | {calls[label] / n_pk:.2f} | "
                     f"{per_pk:.1f} | {100 * per_pk / per_pk_total:.0f} % |")
    top = sum(acc[label] for _, _, label, depth in STAGES if depth == 0) * 1e6 / n_pk
    lines.append(f"| rest of the loop (its own Python) | | | {per_pk_total - top:.1f} | "
                 f"{100 * (per_pk_total - top) / per_pk_total:.0f} % |")
    text = "\n".join(lines)
    print(text)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(text + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
