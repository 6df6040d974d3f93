"""Lava's own Loihi models on one population at a time (runs inside ``.venv-lava``).

    .venv-lava/bin/python backends/lava/loihi_runner.py WORK

``WORK/loihi.npz`` (from :mod:`backends.lava.loihi`) holds, per population ``pK``: the
fixed-point LIF parameters (du, dv, vth, bias_mant, bias_exp) and, per input ``pK.iJ``, the
integer weight matrix, its weight exponent and the pre population's spikes (already shifted
so that Lava's one-step Dense lands them on the IR's delay). Each population runs as
SpikeRaster -> Dense -> LIF -> SpikeWriter with Lava's ``fixed_pt`` (bit-accurate Loihi)
models; the spikes go to ``WORK/pK.out_0.npz``.
"""

import json
import os

import numpy as np
from runner import entry, models  # the runner beside this file (a script's folder is on sys.path)


def main(work: str) -> int:
    lm = models()
    from lava.magma.core.run_conditions import RunSteps
    from lava.magma.core.run_configs import Loihi2SimCfg
    from lava.proc.dense.process import Dense
    from lava.proc.lif.process import LIF
    from lava.utils.weightutils import SignMode

    with np.load(os.path.join(work, "loihi.npz"), allow_pickle=False) as z:
        job = json.loads(str(z["meta"]))
        arrays = {k: z[k] for k in z.files if k != "meta"}
    n_steps = int(job["n_steps"])
    for pop in job["populations"]:
        key, n = pop["key"], pop["n"]
        pkg = {"n_steps": np.int64(n_steps)}
        lif = LIF(shape=(n,), du=pop["du"], dv=pop["dv"], vth=pop["vth"], bias_mant=pop["bias_mant"],
                  bias_exp=pop["bias_exp"], name=f"{key}_lif")
        for j, inp in enumerate(pop["inputs"]):
            src_id = f"{key}.i{j}"
            W = arrays[f"{src_id}.weights"]
            dense = Dense(weights=W, weight_exp=inp["weight_exp"], num_weight_bits=8, num_message_bits=0,
                          sign_mode=SignMode.INHIBITORY if inp["sign"] < 0 else SignMode.EXCITATORY)
            if inp.get("self"):  # the population's own spikes, live (Dense adds the one-step delay)
                lif.s_out.connect(dense.s_in)
            else:
                pkg[f"{src_id}.steps"], pkg[f"{src_id}.idx"] = arrays[f"{src_id}.steps"], arrays[f"{src_id}.idx"]
                src = lm.SpikeRaster(n=inp["n"], lag=0, work=work, ident=src_id, name=src_id.replace(".", "_"))
                src.s_out.connect(dense.s_in)
            dense.a_out.connect(lif.a_in)
        writer = lm.SpikeWriter(n=n, work=work, ident=f"{key}.out", name=f"{key}_out")
        lif.s_out.connect(writer.s_in)
        np.savez(os.path.join(work, "pkg_0.npz"), **pkg)
        lif.run(condition=RunSteps(num_steps=n_steps), run_cfg=Loihi2SimCfg(select_tag="fixed_pt"))
        lif.stop()
    return 0


if __name__ == "__main__":
    entry(main)
