"""Probe: the binary gate on the paper's game with a per-flipper refractory period in the strike policy.

The reproduction's binary-gate runs spend ~2.5 actions per descent of the ball, where the paper's loop spent
0.7: a noisy prediction enters a strike region, leaves and enters again, and each entry fires. This probe
plays the same game with one change, a flipper that fired ignores its next triggers for ``--refractory-ms``
of decision time, and prints what the report's binary-gate table prints. It is a measurement for the next
change of ``closed_loop/policy.py``, not part of the reproduction.

    .venv/bin/python tools/policy_probe.py --network paper --balls 50 --refractory-ms 250
"""

from __future__ import annotations

import argparse
import time

from closed_loop.loop import ClosedLoop
from closed_loop.policy import StrikePolicy


class RefractoryPolicy(StrikePolicy):
    """``StrikePolicy`` whose flippers each ignore triggers for ``refractory_s`` after firing."""

    def __init__(self, *args, refractory_s: float = 0.25, **kw):
        self.refractory_s = float(refractory_s)
        super().__init__(*args, **kw)

    def reset(self) -> None:
        super().reset()
        self._fired_at = [float("-inf"), float("-inf")]

    def act(self, state, package_duration_s, horizon_s=None):
        out = list(super().act(state, package_duration_s, horizon_s))
        if state is not None:
            for i in (0, 1):
                if out[i] and state.t_s - self._fired_at[i] < self.refractory_s:
                    out[i] = False
                elif out[i]:
                    self._fired_at[i] = state.t_s
        return out[0], out[1]


def main(argv=None) -> int:
    from backends import compile
    from experiments.closed_loop import MAX_EPISODE_S
    from pinball_model import NETWORKS, load_network

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--network", choices=list(NETWORKS), default="paper")
    ap.add_argument("--table", default="upstream")
    ap.add_argument("--balls", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--refractory-ms", type=float, default=250.0, help="0: the reproduction's policy")
    args = ap.parse_args(argv)
    loop = ClosedLoop(compile(load_network(args.network), "torch"), n_episodes=args.balls, seed=args.seed,
                      table=args.table, max_episode_s=MAX_EPISODE_S)
    if args.refractory_ms > 0:
        old = loop.policy
        loop.policy = RefractoryPolicy(old.regime, old.size, old.table, latency_s=old.latency_s,
                                       trigger=old.trigger, refractory_s=args.refractory_ms / 1000.0)
    t0 = time.perf_counter()
    m = loop.run()
    h, a, d, n = m["hits"], m["actions"], m["drains"], m["episodes"]
    print(f"{args.network} network, {args.table} table, refractory {args.refractory_ms:g} ms, {n} balls: "
          f"hit rate {100 * h / a:.1f} % ({h}/{a}), {h / n:.2f} hits and {a / n:.2f} actions per ball, "
          f"{d} drained, return {100 * h / (h + d):.1f} %, {a / (h + d):.2f} actions per descent "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
