"""Soak: the closed loop for an hour of game time, watching memory and file descriptors.

    .venv/bin/python benchmarks/soak.py [--game-s 3600] [--backend torch] [--out benchmarks/results/soak]

Plays PinballSim through the whole chain (display, camera, AECP, the compiled sP network, decoder,
policy) in runs of ``--run-s`` game seconds on one compiled program, the way a long experiment reuses
it. A sampler thread records the process's resident memory (VmRSS) and open file descriptors every
``--every-s`` wall seconds. Writes ``soak.csv``, ``soak.png`` and ``soak.md``: the growth of RSS after
warm-up (the first ``--warmup`` of the game time) and the change in open descriptors.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def memory_mib() -> dict:
    """VmRSS and its anonymous part RssAnon (the heap: what a leak grows; the file-backed rest, shared
    libraries, can be dropped and reloaded by the kernel at any time), in MiB."""
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            key = line.split(":")[0]
            if key in ("VmRSS", "RssAnon", "RssFile"):
                out[key] = int(line.split()[1]) / 1024.0
    return out


def rss_mib() -> float:
    return memory_mib().get("VmRSS", float("nan"))


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--game-s", type=float, default=3600.0, help="game time in all (default 3600)")
    ap.add_argument("--run-s", type=float, default=300.0, help="game seconds per ClosedLoop run (default 300)")
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--every-s", type=float, default=2.0, help="sampling period, wall seconds")
    ap.add_argument("--warmup", type=float, default=0.1, help="share of the game time that is warm-up")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "soak")
    args = ap.parse_args()

    from backends import compile
    from closed_loop.loop import ClosedLoop
    from pinball_model import load_pinball

    program = compile(load_pinball(), args.backend)
    samples = []  # (wall s, game s, rss MiB, fds, anon MiB)
    game_done = [0.0]
    current = [None]
    stop = threading.Event()
    t0 = time.monotonic()

    def sample():
        while not stop.is_set():
            loop = current[0]
            g = game_done[0] + (loop.sim.t if loop is not None else 0.0)
            mem = memory_mib()
            samples.append((time.monotonic() - t0, g, mem["VmRSS"], open_fds(), mem["RssAnon"]))
            stop.wait(args.every_s)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    runs = []
    seed = 0
    while game_done[0] < args.game_s:
        run_s = min(args.run_s, args.game_s - game_done[0])
        loop = ClosedLoop(program, regime="binary", seed=seed, n_episodes=10 ** 6, max_sim_s=run_s)
        current[0] = loop
        m = loop.run()
        current[0] = None
        game_done[0] += m["sim_s"]
        runs.append(m)
        seed += 1
        print(f"run {seed}: {m['sim_s']:.0f} game s, {m['episodes']} balls, hit rate {100 * m['hit_rate']:.1f} %, "
              f"{m['realtime_factor']:.1f}x real time; RSS {rss_mib():.0f} MiB, {open_fds()} fds", flush=True)
    stop.set()
    th.join()
    mem = memory_mib()
    samples.append((time.monotonic() - t0, game_done[0], mem["VmRSS"], open_fds(), mem["RssAnon"]))

    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "soak.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["wall_s", "game_s", "rss_mib", "open_fds", "rss_anon_mib"])
        w.writerows((round(a, 2), round(b, 2), round(c, 2), d, round(e, 2)) for a, b, c, d, e in samples)
    warm = [s for s in samples if s[1] >= args.warmup * args.game_s]
    base = warm[0] if warm else samples[0]
    last = samples[-1]
    peak = max(s[2] for s in warm) if warm else last[2]
    growth = 100.0 * (last[2] - base[2]) / base[2]
    growth_peak = 100.0 * (peak - base[2]) / base[2]
    anon_growth = 100.0 * (last[4] - base[4]) / base[4]
    anon_peak = 100.0 * (max(s[4] for s in warm) - base[4]) / base[4] if warm else anon_growth
    fds = sorted({s[3] for s in warm})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.6))
    gs = [s[1] / 60 for s in samples]
    ax.plot(gs, [s[2] for s in samples], "k-", label="RSS (MiB)")
    ax.plot(gs, [s[4] for s in samples], "b-", label="anonymous RSS, the heap (MiB)")
    ax.axvline(args.warmup * args.game_s / 60, color="0.6", ls=":", label="end of warm-up")
    ax.set_xlabel("game time (min)")
    ax.set_ylabel("RSS (MiB)")
    ax2 = ax.twinx()
    ax2.plot(gs, [s[3] for s in samples], "tab:red", lw=1, label="open fds")
    ax2.set_ylabel("open file descriptors", color="tab:red")
    ax.set_title(f"soak: {last[1] / 60:.0f} min of game on {args.backend}; after warm-up RSS {growth:+.2f} %, "
                 f"heap {anon_growth:+.2f} %",
                 fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "soak.png", dpi=90)
    balls = sum(m["episodes"] for m in runs)
    text = "\n".join([
        f"# Soak: {last[1]:.0f} s of game time on {args.backend}", "",
        f"`benchmarks/soak.py --game-s {args.game_s:g} --run-s {args.run_s:g}`: {len(runs)} ClosedLoop runs on one "
        f"compiled program, {balls} balls, {last[0]:.0f} s wall ({last[1] / last[0]:.1f}x real time), "
        f"{len(samples)} samples.", "",
        "| measure | after warm-up | end | change |", "|---|---|---|---|",
        f"| RSS (MiB) | {base[2]:.1f} | {last[2]:.1f} | {growth:+.2f} % (peak {growth_peak:+.2f} %) |",
        f"| anonymous RSS, the heap (MiB) | {base[4]:.1f} | {last[4]:.1f} | {anon_growth:+.2f} % "
        f"(peak {anon_peak:+.2f} %) |",
        f"| open file descriptors | {base[3]} | {last[3]} | {last[3] - base[3]:+d} (values seen: {fds}) |", "",
        f"Warm-up: the first {100 * args.warmup:.0f} % of the game time. ![soak](soak.png)", ""])
    (args.out / "soak.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
