"""The Lava side of the lava target: runs inside ``.venv-lava`` (Python 3.10, lava-nc 0.10.0).

    .venv-lava/bin/python backends/lava/runner.py WORK

``WORK/network.npz`` (written by :mod:`backends.lava.program`; no pickles) holds the
lowered network: a JSON description and, per route, its CSR arrays. The runner builds
one Lava process per population, prints ``ready``, then reads commands on stdin:

- ``advance T0 N``: ``WORK/pkg_T0.npz`` holds the package (its ``n_steps`` and each
  source's spikes); Lava runs N steps and pauses; each population has written its spikes
  to ``WORK/<ident>_T0.npz``; the runner prints ``done T0+N``.
- ``quit``: stop Lava and exit.

Errors go to stderr and end the process with status 1. This file imports nothing of the
project: the models and the step rules are loaded by path.
"""

import json
import os
import sys
import traceback
from types import SimpleNamespace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def models():
    """Our Lava process models, with the reference's step rules loaded by path."""
    os.environ["SNN_COMPILE_SEMANTICS"] = os.path.join(HERE, "..", "reference", "semantics.py")
    sys.path.insert(0, os.path.join(HERE, "models"))
    import lava_models

    return lava_models


def entry(main):
    """Run ``main(WORK)``; any error goes to stderr and ends the process with status 1."""
    try:
        sys.exit(main(sys.argv[1]))
    except Exception:
        traceback.print_exc()
        sys.exit(1)


def build(work: str):
    lm = models()
    with np.load(os.path.join(work, "network.npz"), allow_pickle=False) as z:
        net = json.loads(str(z["meta"]))
        arrays = {k: z[k] for k in z.files if k != "meta"}
    procs = {}
    for p in net["populations"]:
        if p["source"]:
            procs[p["ident"]] = lm.SpikeRaster(n=p["n"], work=work, ident=p["ident"], name=p["ident"])
            continue
        routes = [dict(port=r["port"], receptor=r["receptor"], delay=r["delay"],
                       indptr=arrays[f"{r['key']}.indptr"], targets=arrays[f"{r['key']}.targets"],
                       weights=arrays[f"{r['key']}.weights"]) for r in p["routes"]]
        c = dict(p["constants"])
        constants = SimpleNamespace(**c)
        procs[p["ident"]] = lm.Population(n=p["n"], inputs=[q["n"] for q in p["inputs"]], routes=routes,
                                          constants=constants, kind=p["kind"], receptors=tuple(p["receptors"]),
                                          initial={v: arrays[f"{p['ident']}.initial.{v}"] for v in p.get("initial", [])},
                                          work=work, ident=p["ident"], name=p["ident"])
    for p in net["populations"]:
        for k, q in enumerate(p.get("inputs", [])):
            procs[q["ident"]].s_out.connect(getattr(procs[p["ident"]], f"in{k}"))
    # one process per connected part of the network: Lava runs what is connected to the one it is asked to run
    return [procs[ident] for ident in net["components"]]


def main(work: str) -> int:
    from lava.magma.core.run_conditions import RunSteps
    from lava.magma.core.run_configs import Loihi2SimCfg

    heads = build(work)
    cfg = Loihi2SimCfg(select_tag="floating_pt")
    print("ready", flush=True)
    try:
        for line in sys.stdin:
            cmd = line.split()
            if not cmd:
                continue
            if cmd[0] == "quit":
                break
            if cmd[0] != "advance":
                raise ValueError(f"unknown command {line.strip()!r}")
            t0, n = int(cmd[1]), int(cmd[2])
            for head in heads:
                head.run(condition=RunSteps(num_steps=n), run_cfg=cfg)
            print(f"done {t0 + n}", flush=True)
    finally:
        for head in heads:
            try:
                head.stop()
            except Exception:  # a runtime that never started has nothing to stop
                pass
    return 0


if __name__ == "__main__":
    entry(main)
