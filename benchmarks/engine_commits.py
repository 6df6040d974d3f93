"""The torch engine of two checkouts side by side: x real time on the scaling cases, runs alternated.

Each round runs every case once per checkout, each in a fresh process (its own compiled cache, its own
import of the checkout's code), alternating the checkouts so that a slow moment of the shared machine
falls on both alike. Per case and checkout the fastest and the median of all timed runs are kept (each
process times ``--repeat`` runs after one warm-up). The cases are those of benchmarks/scaling.py: the sP
network on a ball crossing the 128 x 128 input, with background noise added per pixel; ``--directions`` adds
the speed benchmark's 8 directions run one after another (benchmarks/speed.py's single stream), and
stepped as the closed loop steps them, one ``step()`` per 14 ms package.

    git worktree add /tmp/base HEAD~3
    .venv/bin/python benchmarks/engine_commits.py /tmp/base [--cases 0 100 1000] [--directions] [--rounds 3]
        [--out benchmarks/results/engine_commits.md]

Not a test: shared, noisy machines. Writes a Markdown table (and prints it).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time, warnings
sys.path.insert(0, {root!r})
warnings.simplefilter("ignore")
import numpy as np
from backends import compile
from events.synthetic import moving_disc, noise_events
from pinball_model import build_pinball
from snn_graph import make_events

def case(hz):
    ball, d = moving_disc(45, 500)
    d = min(d, 441.0)
    ball = ball[ball["t"] < d * 1000]
    if hz:
        ev = np.concatenate([ball, noise_events(hz, d, seed=int(hz))])
        ball = make_events(ev["x"], ev["y"], ev["t"], ev["p"])
    return [(ball, d)]

def directions():
    return [moving_disc(a, 500) for a in range(0, 360, 45)]

def packages(inputs, ms=14):
    out = []
    for ev, d in inputs:
        cuts = np.searchsorted(ev["t"], np.arange(0, int(d) + ms, ms) * 1000)
        starts = range(0, int(d), ms)
        out.append([(ev[cuts[k]:cuts[k + 1]], float(min(ms, int(d) - t0))) for k, t0 in enumerate(starts)])
    return out

def stepped(prog, runs):
    for pk in runs:
        prog.reset()
        for ev, n in pk:
            prog.step(ev, n)

inputs = directions() if {hz!r} in ("directions", "packages") else case(float({hz!r}))
prog = compile(build_pinball(), "torch", kernel="engine", progress=False)
run = lambda: [prog.run(e, d) for e, d in inputs]
if {hz!r} == "packages":
    runs = packages(inputs)
    run = lambda: stepped(prog, runs)
run()
walls = []
for _ in range({repeat}):
    t0 = time.perf_counter()
    run()
    walls.append(time.perf_counter() - t0)
print(json.dumps(dict(walls=walls, sim_s=sum(d for _, d in inputs) / 1000.0,
                      events=sum(len(e) for e, _ in inputs))))
"""


def timed(root: Path, hz: str, repeat: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD.format(root=str(root), hz=hz, repeat=repeat)],
                         capture_output=True, text=True, cwd=root)
    if out.returncode:
        sys.exit(f"{root}: case {hz} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", type=Path, help="the other checkout (a git worktree of the commit to compare with)")
    ap.add_argument("--cases", nargs="+", default=["0", "100", "1000"],
                    help="background noise in Hz per pixel, 0 for the ball alone (default 0 100 1000)")
    ap.add_argument("--directions", action="store_true",
                    help="also the ball once in each of 8 directions, one run after another (speed.py's stream), "
                         "and the same as the closed loop steps it, step() per 14 ms package")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the two checkouts (default 3)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per process (default 5)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/engine_commits.md"))
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    cases = args.cases + (["directions", "packages"] if args.directions else [])
    rows = {(c, k): [] for c in cases for k in ("base", "this")}
    info = {}
    for r in range(args.rounds):
        for c in cases:
            for key, root in (("base", args.base.resolve()), ("this", here)):
                got = timed(root, c, args.repeat)
                rows[(c, key)] += got["walls"]
                info[c] = got
                print(f"round {r + 1}: {c:>10} {key}: best {min(got['walls']) * 1e3:.1f} ms", flush=True)
    lines = [f"`benchmarks/engine_commits.py {args.base}` ({args.rounds} rounds x {args.repeat} runs per checkout "
             "and case, alternated; x real time = simulated s / wall s)", "",
             "| input | events/s | base: best x RT | base: median | this: best x RT | this: median "
             "| best: this / base |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for c in cases:
        sim, ev = info[c]["sim_s"], info[c]["events"]
        b, t = rows[(c, "base")], rows[(c, "this")]
        label = {"directions": "ball, 8 directions one after another",
                 "packages": "the same, step() per 14 ms package"}.get(c) or (
            "ball" if float(c) == 0 else f"ball + {float(c):g} Hz/px")
        lines.append(f"| {label} | {ev / sim:,.0f} | {sim / min(b):.2f} | {sim / statistics.median(b):.2f} | "
                     f"{sim / min(t):.2f} | {sim / statistics.median(t):.2f} | {min(b) / min(t):.2f} |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
