"""``snn-pinball calibrate-speed``: fit the DS-MFR -> ball speed model on the minimal simulator."""

from __future__ import annotations

import argparse
from pathlib import Path

from pinball_model.speed import DEFAULT_PATH


def cmd_calibrate(args) -> int:
    from experiments.speed_calibration import calibrate

    model = calibrate(args.rf, args.dt, args.n_evt, args.sigma, hold_s=args.hold, cycles=args.cycles,
                      degree=args.degree, backend=args.backend, seed=args.seed, out=args.output)
    q = model.quality
    print(f"speed(mfr) = polyval({[round(c, 5) for c in model.coef]}, mfr)  [input px/s], "
          f"mfr <= {model.mfr_max:.2f} spikes/neuron/s")
    print(f"fit on {q['n_windows']} windows: r = {q['pearson_r']:.3f}, R² = {q['r2']:.3f}, "
          f"MAE = {q['mae_input_px_s']:.1f} px/s, RMSE = {q['rmse_input_px_s']:.1f} px/s (input px), "
          f"monotone: {q['monotone']}")
    return 0


def add_subcommand(subparsers) -> argparse.ArgumentParser:
    """Register ``calibrate-speed`` on an argparse ``subparsers`` object."""
    p = subparsers.add_parser("calibrate-speed", help="calibrate the DS-MFR -> ball speed model on the minimal "
                                                      "simulator and write its JSON",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--rf", type=int, default=3, choices=(3, 5, 7, 9, 11), help="RF size (default 3)")
    p.add_argument("--dt", type=float, default=16.7, help="AECP ΔT_max in ms (default 16.7)")
    p.add_argument("--n-evt", type=int, default=500, help="AECP N_evt (default 500)")
    p.add_argument("--sigma", type=float, default=30.0, help="angular tuning width (default 30)")
    p.add_argument("--hold", type=float, default=0.5, help="seconds per speed step (paper: 1)")
    p.add_argument("--cycles", type=int, default=1, help="speed-profile cycles (paper: 3)")
    p.add_argument("--degree", type=int, default=2, help="polynomial degree (default 2; lowered if not monotone)")
    p.add_argument("--backend", default="torch", help="snn-compile target (default torch)")
    p.add_argument("--seed", type=int, default=0, help="camera noise seed")
    p.add_argument("-o", "--output", type=Path, default=DEFAULT_PATH, help=f"JSON to write (default {DEFAULT_PATH})")
    p.set_defaults(func=cmd_calibrate)
    return p
