"""Where the closed loop's actions go: the decoder's errors against the true ball, and the wasted actions.

Plays the binary gate on the paper's game with one loop setting (``closed_loop.loop.LOOPS``) and prints,
over every package with a decoded ball:

- the position error (decoded position against the true ball at the time the state refers to);
- the direction error and the speed error against the true velocity (fast balls, > 300 px/s);
- the error of the position predicted one paper horizon ahead (package + latency, 21.7 ms for a full
  package) from the decoded state, against where the ball really is then, for the packages whose ball is
  then within 40 px of a strike region, beside what predicting no motion at all would give;
- the actions split by outcome (each hit goes to the last command on its flipper at most 0.1 s before it)
  and by the true ball's vertical motion at the command (down, up, still).

It is the measurement behind ``docs/closed_loop.md``, not part of the reproduction.

    .venv/bin/python tools/loop_diagnosis.py --network lowlatency --loop paper --balls 15
"""

from __future__ import annotations

import argparse
import math
from collections import Counter

import numpy as np


def _truth(frames):
    by = {}
    for e, t, x, y in frames:
        by.setdefault(e, []).append((t, x, y))
    return {e: np.array(v) for e, v in by.items()}


def main(argv=None) -> int:
    from backends import compile
    from closed_loop.loop import LOOPS, ClosedLoop, loop_settings
    from experiments.games import MAX_EPISODE_S
    from pinball_model import NETWORKS, load_network

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--network", choices=list(NETWORKS), default="lowlatency")
    ap.add_argument("--loop", choices=list(LOOPS), default="paper")
    ap.add_argument("--balls", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    loop = ClosedLoop(compile(load_network(args.network), "torch"), n_episodes=args.balls, seed=args.seed,
                      table="upstream", max_episode_s=MAX_EPISODE_S, trace=True, **loop_settings(args.loop))
    states, decode = [], loop.decoder.decode

    def recording(rec, t0, t1):
        s = decode(rec, t0, t1)
        if s is not None:
            states.append((len(loop.sim.episodes), s, loop.policy.horizon(t1 - t0)))
        return s

    loop.decoder.decode = recording
    m = loop.run()
    truth = _truth(loop.trace.frames)
    pos, dphi, dv, pred, still = [], [], [], [], []
    for ep, s, h in states:
        a = truth.get(ep)
        if a is None or not a[0, 0] < s.t_s < a[-1, 0] - 0.05:
            continue
        tx, ty = np.interp(s.t_s, a[:, 0], a[:, 1]), np.interp(s.t_s, a[:, 0], a[:, 2])
        i = int(np.searchsorted(a[:, 0], s.t_s))
        vx = (a[i + 1, 1] - a[i - 1, 1]) / (a[i + 1, 0] - a[i - 1, 0])
        vy = (a[i + 1, 2] - a[i - 1, 2]) / (a[i + 1, 0] - a[i - 1, 0])
        pos.append(math.hypot(s.x - tx, s.y - ty))
        if math.hypot(vx, vy) > 300:
            dphi.append(abs((s.phi_deg - math.degrees(math.atan2(-vy, vx)) + 180) % 360 - 180))
            dv.append(s.v - math.hypot(vx, vy))
        fx, fy = np.interp(s.t_s + h, a[:, 0], a[:, 1]), np.interp(s.t_s + h, a[:, 0], a[:, 2])
        if min(r.outside(fx, fy) for r in loop.policy.regions) < 40:
            px, py = s.predict(h)
            pred.append(math.hypot(px - fx, py - fy))
            still.append(math.hypot(s.x - fx, s.y - fy))
    q = lambda v, p: float(np.percentile(v, p)) if len(v) else float("nan")  # noqa: E731
    h, n = m["hits"], m["actions"]
    print(f"{args.network} network, {args.loop} loop, {m['episodes']} balls (seed {args.seed}): hit rate "
          f"{100 * h / max(n, 1):.1f} % ({h}/{n}), {m['hits_per_episode']:.2f} hits / ball")
    print(f"position error: median {q(pos, 50):.1f} px, p90 {q(pos, 90):.1f} ({len(pos)} packages)")
    print(f"fast balls: direction error median {q(dphi, 50):.1f} deg (p90 {q(dphi, 90):.1f}), speed error "
          f"median |dv| {q(np.abs(dv), 50):.0f} px/s")
    print(f"predicted position near the flippers: median error {q(pred, 50):.1f} px (p90 {q(pred, 90):.1f}); "
          f"no motion at all: {q(still, 50):.1f} px (p90 {q(still, 90):.1f}); {len(pred)} packages")
    # each hit goes to the last command on its flipper at or before it (within 0.1 s)
    cmds = [(ep, t, side) for ep, frame, t, left, right, x, y in loop.trace.commands
            for side, want in (("left", left), ("right", right)) if want]
    struck = set()
    for e, th, _, _, s in loop.trace.hits:
        before = [c for c in cmds if c[0] == e and c[2] == s and 0 <= th - c[1] <= 0.1]
        if before:
            struck.add(max(before, key=lambda c: c[1]))
    cats = Counter()
    for c in cmds:
        a = truth[c[0]]
        i = min(max(int(np.searchsorted(a[:, 0], c[1])), 1), len(a) - 1)
        vy = (a[i, 2] - a[i - 1, 2]) * loop.fps
        cats["hit" if c in struck else "wasted", "down" if vy > 30 else "up" if vy < -30 else "still"] += 1
    print("actions by outcome and the ball's motion: " + ", ".join(
        f"{o} {mo} {cats[o, mo]}" for o in ("hit", "wasted") for mo in ("down", "up", "still")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
