"""``--loihi-report``: which populations Lava's Loihi-ready processes can take, and at what cost.

Lava 0.10.0's fixed-point (bit-accurate Loihi) neuron is ``LIF``: 24-bit u and v, 12-bit
decays (``u *= 1 - (du + 1)/4096``, ``v *= 1 - dv/4096``), 8-bit weights with a shared
exponent, ``v > vth << 6``, reset to 0, no refractory period (``LIFRefractory`` exists in
floating point only). Our LIF maps onto it with voltages taken from ``v_rest`` (scale ``s``
units per mV, ``vth = 2**12``): ``du = round(4096 (1 - decay)) - 1``, ``dv = round(4096 (1 -
exp_tc))``, a synapse's jump of u ``s (1 - exp_tc) R init w`` quantised to ``W 2**(weight_exp
+ 6)``, the bias ``s (1 - exp_tc) R i_offset`` to ``bias_mant 2**bias_exp``. DeltaLIF is the
same neuron with ``du = 4095`` (u lasts one step). The TDE has no Lava process.

For each population Lava can take, the report measures two things on the same input (the
reference's own spikes of its pre populations, replayed): what the model changes Loihi needs
cost (our float64 reference with ``v_reset = v_rest``, ``tau_refrac = 0`` and one synaptic time
constant, against the original), and what quantisation costs (Lava's fixed-point models
against that changed float64 population).
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import signal
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from snn_graph.errors import GraphError
from snn_graph.graph import Graph, Population, Projection
from snn_graph.models import SpikeSource
from snn_graph.program import make_events

from .program import SETUP, lava_python

RUNNER = Path(__file__).with_name("loihi_runner.py")
VTH = 2**12  # the 17-bit threshold register; v and u then have 2**11 thresholds of head room in 24 bits


#: The Loihi column of the Lava target's table of models: kind -> (Lava's fixed-point process that can
#: take it, or None, and then what it lacks); a kind without a row has none
LOIHI = {
    "LIF": ("LIF (fixed_pt)", ""),
    "DeltaLIF": ("LIF (fixed_pt), u for one step", ""),
    "TDE": (None, "the sEMD latch has no Lava process"),
}
#: the kinds with two synaptic time constants, which Lava's one current u merges
TWO_CURRENTS = ("LIF",)


def changes_needed(pop, graph: Graph) -> list[str]:
    """What Lava's fixed-point LIF cannot hold of this population, in words."""
    m, c = pop.model, pop.constants(graph.dt)
    out = []
    if m.v_reset != m.v_rest:
        out.append(f"v_reset {m.v_reset:g} -> v_rest {m.v_rest:g} (Loihi resets to rest)")
    if c.T_refract:
        out.append(f"tau_refrac {m.tau_refrac:g} ms -> 0 (no fixed-point refractory LIF)")
    if (m.v_init if m.v_init is not None else m.v_rest) != m.v_rest:
        out.append(f"v_init {m.v_init:g} -> v_rest")
    used = {p.receptor for p in graph.projections if p.post == pop.name}
    if m.kind in TWO_CURRENTS and {"excitatory", "inhibitory"} <= used and m.tau_syn_E != m.tau_syn_I:
        out.append(f"tau_syn_I {m.tau_syn_I:g} -> tau_syn_E {m.tau_syn_E:g} ms (one current u)")
    return out


def changed_model(pop, graph: Graph):
    m = pop.model
    repl = dict(v_reset=m.v_rest, tau_refrac=0.0, v_init=None)
    used = {p.receptor for p in graph.projections if p.post == pop.name}
    if m.kind in TWO_CURRENTS and {"excitatory", "inhibitory"} <= used:
        repl["tau_syn_I"] = m.tau_syn_E
    return dataclasses.replace(m, **repl)


def _quantised(pop, model, graph: Graph, projections, spikes, n_steps: int) -> tuple[dict, dict, list]:
    """Lava LIF parameters, the arrays of each input, and per projection its weight error."""
    c = model.constants(graph.dt)
    theta = model.v_thresh - model.v_rest
    s = VTH * 64 / theta
    decay = c.decay["excitatory"]
    params = {"du": int(min(4095, max(0, round(4096 * (1 - decay)) - 1))),
              "dv": int(min(4095, max(0, round(4096 * (1 - c.exp_tc))))), "vth": VTH, "scale_per_mV": s}
    b = s * (1 - c.exp_tc) * c.R * c.i_offset
    bexp = 0 if b == 0 else int(min(7, max(0, math.ceil(math.log2(abs(b) / 4095)))))
    params.update(bias_mant=int(np.clip(round(b / 2**bexp), -4096, 4095)), bias_exp=bexp)
    arrays, inputs, errors = {}, [], []
    n_post = pop.size
    for k, proj in enumerate(projections):
        syn = graph.expand(proj)
        sign = -1 if proj.receptor == "inhibitory" else 1
        jump = s * (1 - c.exp_tc) * c.R * c.init[proj.receptor] * syn.weight / 2**6
        top = float(np.abs(jump).max()) if len(jump) else 0.0
        wexp = 0 if top == 0 else int(min(7, max(-8, math.ceil(math.log2(top / 255)))))
        for d in np.unique(syn.delay):
            sel = syn.delay == d
            W = np.zeros((n_post, graph.populations[proj.pre].size), dtype=np.int64)
            np.add.at(W, (syn.post[sel], syn.pre[sel]), np.rint(jump[sel] / 2**wexp).astype(np.int64))
            W = np.clip(W, 0, 255) * sign
            key = f"i{len(inputs)}"
            steps, idx = spikes[proj.pre]
            shifted = steps + int(d) - 1
            keep = shifted < n_steps
            arrays[f"{key}.weights"] = W
            arrays[f"{key}.steps"], arrays[f"{key}.idx"] = shifted[keep], idx[keep]
            # the population's own spikes come back live through a Dense, not from a replay
            inputs.append({"n": graph.populations[proj.pre].size, "weight_exp": wexp, "sign": sign,
                           "projection": proj.label, "self": proj.pre == proj.post})
        q = np.clip(np.rint(jump / 2**wexp), 0, 255) * 2**wexp
        errors.append((proj.label, float(np.abs(q - jump).max() / top) if top else 0.0, wexp))
    return params, {"arrays": arrays, "inputs": inputs}, errors


def _alone(graph: Graph, name: str, model, spikes) -> tuple[Graph, dict]:
    """Population ``name`` (with ``model``) fed by replays of its pre populations' spikes."""
    pops = {name: Population(name, graph.populations[name].shape, model)}
    events = {}
    projs = []
    for p in graph.projections:
        if p.post != name:
            continue
        if p.pre != name and p.pre not in pops:
            shape = graph.populations[p.pre].shape
            pops[p.pre] = Population(p.pre, shape, SpikeSource())
            steps, idx = spikes[p.pre]
            w = shape[-1]
            events[p.pre] = make_events(idx % w, idx // w, np.rint(steps * graph.dt * 1000).astype(np.int64),
                                        np.ones(len(idx)))
        projs.append(Projection(p.pre, p.post, p.connector, p.receptor, p.weight, p.delay, p.name,
                                p.recurrent or p.pre == name))
    return Graph(pops, projs, graph.dt, f"{graph.name}:{name}"), events


def _agreement(a, b, n: int) -> tuple[float, float]:
    """(fraction of identical (step, neuron) spikes, cosine of spike counts per neuron)."""
    sa = set(zip(a[0].tolist(), a[1].tolist()))
    sb = set(zip(b[0].tolist(), b[1].tolist()))
    same = len(sa & sb) / max(len(sa | sb), 1)
    ca, cb = np.bincount(a[1], minlength=n), np.bincount(b[1], minlength=n)
    na, nb = np.linalg.norm(ca), np.linalg.norm(cb)
    cos = 1.0 if na == nb == 0 else (0.0 if na == 0 or nb == 0 else float(ca @ cb / (na * nb)))
    return same, cos


def loihi_report(graph: Graph, events, duration_ms: float, timeout_s: float = 900.0) -> dict:
    """Per population: the Lava process that can take it, the changes needed, and the measured costs."""
    from backends import compile

    python = lava_python()
    if python is None:
        raise GraphError("the Loihi report runs Lava's fixed-point models in .venv-lava, which is not set up",
                         fix=SETUP)
    ref = compile(graph, "reference").run(events, duration_ms)
    n_steps = int(round(duration_ms / graph.dt))
    spikes = ref.spikes
    rows, job, arrays, measured = [], [], {}, {}
    for name, pop in graph.populations.items():
        row = {"population": name, "model": pop.model.kind, "neurons": pop.size, "spikes": len(ref.spikes[name][0])}
        rows.append(row)
        if pop.is_source:
            row.update(process="io source (RingBuffer / injector)", changes=[])
            continue
        process, missing = LOIHI.get(pop.model.kind, (None, f"Lava has no fixed-point {pop.model.kind} process"))
        if process is None:
            row.update(process="none: a custom model", changes=[missing])
            continue
        lagged = [p for p in graph.projections if p.post == name and p.pre == name and p.delay != graph.dt]
        row.update(process=process, changes=changes_needed(pop, graph))
        if lagged or any(len(graph.populations[p.pre].shape) > 2 for p in graph.projections if p.post == name):
            row["note"] = "not measured: a recurrent delay > 1 step or a 3-D pre population"
            continue
        model = changed_model(pop, graph)
        sub, sub_events = _alone(graph, name, pop.model, spikes)
        replayed = compile(sub, "reference").run(sub_events, duration_ms).spikes[name]
        if not all(np.array_equal(a, b) for a, b in zip(replayed, ref.spikes[name])):
            raise GraphError(f"replaying the inputs of {name!r} does not reproduce its spikes",
                             fix="report this network: the replay is the report's baseline")
        changed_sub, _ = _alone(graph, name, model, spikes)
        changed = compile(changed_sub, "reference").run(sub_events, duration_ms).spikes[name]
        key = f"p{len(job)}"
        params, data, errors = _quantised(changed_sub.populations[name], model, changed_sub,
                                          changed_sub.projections, spikes, n_steps)
        for k, v in data["arrays"].items():
            arrays[f"{key}.{k}"] = v
        job.append({"key": key, "name": name, "n": pop.size, "inputs": data["inputs"],
                    **{k: params[k] for k in ("du", "dv", "vth", "bias_mant", "bias_exp")}})
        measured[name] = (key, changed)
        row.update(params=params, weight_errors=errors, changed_spikes=len(changed[0]),
                   change_cost=_agreement(ref.spikes[name], changed, pop.size))
    if job:
        out = _run_lava(python, {"n_steps": n_steps, "populations": job}, arrays, timeout_s)
        for row in rows:
            if row["population"] in measured:
                key, changed = measured[row["population"]]
                got = out[key]
                row.update(loihi_spikes=len(got[0]), quantisation_cost=_agreement(changed, got, row["neurons"]))
    return {"graph": graph.name, "duration_ms": duration_ms, "rows": rows,
            "projections": [(p.label, p.connector.kind) for p in graph.projections]}


def _run_lava(python, meta, arrays, timeout_s) -> dict:
    work = Path(tempfile.mkdtemp(prefix="snn_loihi_"))
    try:
        np.savez(work / "loihi.npz", meta=np.array(json.dumps(meta)), **arrays)
        proc = subprocess.Popen([str(python), str(RUNNER), str(work)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _, err = proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            err = f"no result within {timeout_s:g} s"
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if proc.returncode != 0:
            raise GraphError("Lava's fixed-point run failed:\n" + "\n".join((err or "").strip().splitlines()[-12:]),
                             fix="see the message above")
        out = {}
        for p in meta["populations"]:
            with np.load(work / f"{p['key']}.out_0.npz") as z:
                out[p["key"]] = (z["times"].copy(), z["indices"].copy())
        return out
    finally:
        shutil.rmtree(work, ignore_errors=True)


def format_report(rep: dict) -> str:
    lines = [f"Loihi report for {rep['graph']!r}: Lava 0.10.0's fixed-point (bit-accurate Loihi) processes, "
             f"{rep['duration_ms']:g} ms of input", "",
             f"{'population':<16}{'model':<12}{'neurons':>8}  {'Lava process':<34}{'spikes':>8}"
             f"{'changed':>9}{'Loihi':>8}  {'changes: same/cos':>18}  {'8-bit: same/cos':>16}"]
    for r in rep["rows"]:
        ch = r.get("change_cost")
        q = r.get("quantisation_cost")
        lines.append(f"{r['population']:<16}{r['model']:<12}{r['neurons']:>8,}  {r['process']:<34}{r['spikes']:>8,}"
                     f"{r.get('changed_spikes', ''):>9}{r.get('loihi_spikes', ''):>8}  "
                     f"{(f'{ch[0]:.3f} / {ch[1]:.3f}' if ch else ''):>18}  "
                     f"{(f'{q[0]:.3f} / {q[1]:.3f}' if q else ''):>16}")
    lines += ["", "what must change or stay custom:"]
    for r in rep["rows"]:
        for c in r.get("changes", []):
            lines.append(f"  {r['population']}: {c}")
        if "note" in r:
            lines.append(f"  {r['population']}: {r['note']}")
    lines += ["", "quantisation (per measured population): du, dv, vth, bias; the largest 8-bit weight error "
                  "relative to the largest weight of each projection:"]
    for r in rep["rows"]:
        if "params" in r:
            p = r["params"]
            worst = max((e for _, e, _ in r["weight_errors"]), default=0.0)
            lines.append(f"  {r['population']}: du {p['du']}, dv {p['dv']}, vth {p['vth']} (<<6), bias "
                         f"{p['bias_mant']}<<{p['bias_exp']}; weights: worst {100 * worst:.2f} % over "
                         f"{len(r['weight_errors'])} projection(s)")
    lines += ["", "same: identical (step, neuron) spikes / all spikes of either; cos: cosine of spike counts "
                  "per neuron. 'changes' compares our float64 population with the changes against the original; "
                  "'8-bit' Lava's fixed-point models against the changed float64 population, on the same "
                  "replayed input."]
    return "\n".join(lines)
