"""The conformance suite: small canonical graphs every target must run exactly like the reference.

``snn-compile --conformance TARGET`` runs each case on TARGET and on the reference and prints a
pass/fail table. A case is a graph, its input and a duration, chosen to exercise one rule of
DESIGN.md where ports go wrong: every connector, per-synapse delays, recurrence across models,
the TDE latch (arming, no recapture, deafness until the flush, re-arming), neurons bursting
every step at threshold drive, refractory edges (fractional tau_refrac, inputs arriving during
it), currents decaying to the flush, DeltaLIF jumps, polarity channels and Sparse weights, the
Izhikevich regimes, neurons of one population starting apart, conductance inputs, injected currents, alpha synapses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from snn_graph import (LIF, TDE, AllToAll, AlphaLIF, CondLIF, Conv2d, DeltaLIF, FromList, GaussianAngular, Graph, Izhikevich,
                       LateralInhibition,
                       Neighbour, OneToOne, Population, PopulationToOne, Projection, Sparse, SpikeSource, StepCurrent,
                       SumPool2d,
                       make_events)

from . import compile
from snn_graph import GraphError

from .equivalence import cosine, parse_spec

BASE = dict(cm=0.25, tau_m=10.0, tau_refrac=2.0, v_rest=-60.0, v_reset=-70.0, v_thresh=-50.0)


def noise(rate_hz: float, duration_ms: float, width: int, height: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = rng.poisson(rate_hz * width * height * duration_ms / 1000.0)
    return make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                       np.sort(rng.integers(0, int(duration_ms * 1000), n)), rng.integers(0, 2, n))


def every_connector() -> Graph:
    """Every connector, per-synapse delays, a LIF <-> TDE loop and a bias-driven population."""
    rng = np.random.default_rng(5)
    pops = {
        "input": Population("input", (8, 8), SpikeSource(polarity="both")),
        "conv": Population("conv", (4, 4), LIF(**BASE, tau_syn_E=5.0, tau_syn_I=10.0)),
        "pool": Population("pool", (2, 2), LIF(**BASE, tau_syn_E=8.0, tau_syn_I=10.0)),
        "mix": Population("mix", (4, 4), LIF(**BASE, tau_syn_E=4.0, tau_syn_I=6.0)),
        "tde": Population("tde", (4, 3), TDE(**BASE, tau_syn_E=15.0, tau_syn_E2=5.0, tau_syn_I=10.0,
                                             scaling_factor=50.0)),
        "wta": Population("wta", (4,), LIF(**{**BASE, "v_reset": -60.0}, tau_syn_E=20.0, tau_syn_I=20.0)),
        "readout": Population("readout", (12,), LIF(**BASE, tau_syn_E=20.0, tau_syn_I=20.0)),
        "bias": Population("bias", (3,), LIF(**BASE, i_offset=0.3)),
    }
    kernel = tuple(tuple(r) for r in rng.random((3, 3)).round(3))
    from_list = tuple((int(i), int(j), float(w), float(d)) for i, j, w, d in
                      zip(rng.integers(0, 64, 60), rng.integers(0, 16, 60), rng.random(60).round(3),
                          rng.integers(1, 5, 60)))
    projs = [
        Projection("input", "conv", Conv2d(kernel, (2, 2), (1, 0, 1, 0)), "excitatory", 1.2, 1.0),
        Projection("conv", "pool", SumPool2d((2, 2)), "excitatory", 0.5, 2.0),
        Projection("input", "mix", FromList(from_list), "excitatory", 0.8, 1.0),
        Projection("conv", "mix", AllToAll(), "excitatory", 0.05, 3.0),
        Projection("mix", "tde", Neighbour(0, 0), "facilitation", 0.3, 2.0),
        Projection("mix", "tde", Neighbour(1, 0), "trigger", 0.3, 1.0),
        Projection("tde", "mix", AllToAll(), "inhibitory", 0.02, 1.0, recurrent=True),  # a LIF <-> TDE loop
        Projection("pool", "tde", AllToAll(), "inhibitory", 0.02, 2.0),  # a TDE's third receptor
        Projection("mix", "mix", LateralInhibition(), "inhibitory", 0.05, 1.0, recurrent=True),
        Projection("tde", "wta", PopulationToOne(1), "excitatory", 0.2, 1.0),
        Projection("pool", "wta", OneToOne(), "excitatory", 0.6, 1.0),
        Projection("wta", "wta", LateralInhibition(), "inhibitory", 0.4, 1.0, recurrent=True),
        Projection("wta", "readout", GaussianAngular(40.0, 90.0, 4), "excitatory", 6.0, 1.0),
        Projection("bias", "readout", AllToAll(), "excitatory", 0.1, 4.0),
    ]
    return Graph(pops, projs, 1.0, "small")


def _tde_latch() -> tuple[Graph, np.ndarray, float]:
    """Facilitation and trigger pairs at every interval from -6 to +12 steps, then a second trigger
    while the current is still above the latch threshold (no recapture) and after the flush (re-arm);
    a copy of the TDEs also takes inhibition (its third receptor) at the third pair of every even neuron."""
    tde = TDE(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0, tau_syn_E=20.0,
              tau_syn_E2=3.0, tau_syn_I=20.0, scaling_factor=100.0)
    n = 19
    pops = {"fac": Population("fac", (n,), SpikeSource()), "trig": Population("trig", (n,), SpikeSource()),
            "inh": Population("inh", (n,), SpikeSource()), "tde": Population("tde", (n,), tde),
            "tde_inh": Population("tde_inh", (n,), tde)}
    projs = [Projection("fac", "tde", OneToOne(), "facilitation", 0.2, 1.0),
             Projection("trig", "tde", OneToOne(), "trigger", 0.2, 2.0),
             # the same pairs into TDEs that also take inhibition (their third receptor)
             Projection("fac", "tde_inh", OneToOne(), "facilitation", 0.2, 1.0),
             Projection("trig", "tde_inh", OneToOne(), "trigger", 0.2, 2.0),
             Projection("inh", "tde_inh", OneToOne(), "inhibitory", 0.05, 1.0)]
    fac_x, fac_t, trig_x, trig_t, inh_x, inh_t = [], [], [], [], [], []
    for k, interval in enumerate(range(-6, 13)):
        for t0 in (10, 60, 140):  # the third pair comes long after the flush: the latch re-arms
            fac_x.append(k), fac_t.append(t0)
            trig_x.append(k), trig_t.append(t0 + interval)
            trig_x.append(k), trig_t.append(t0 + interval + 4)  # a second trigger: no recapture
        if k % 2 == 0:
            inh_x.append(k), inh_t.append(140 + max(interval, 0))
    ev = {"fac": make_events(fac_x, np.zeros(len(fac_x)), np.array(fac_t) * 1000 + 10, np.ones(len(fac_x))),
          "trig": make_events(trig_x, np.zeros(len(trig_x)), np.clip(np.array(trig_t), 0, None) * 1000 + 10,
                              np.ones(len(trig_x))),
          "inh": make_events(inh_x, np.zeros(len(inh_x)), np.array(inh_t) * 1000 + 10, np.ones(len(inh_x)))}
    for k in ev:
        ev[k] = ev[k][np.argsort(ev[k]["t"], kind="stable")]
    return Graph(pops, projs, 1.0, "tde_latch"), ev, 260.0


def _bursts_and_refractory() -> tuple[Graph, np.ndarray, float]:
    """Bias currents from just below to far above threshold drive; tau_refrac 0 (a spike every
    step), a fractional 1.5 ms (two steps) and 3 ms; inputs that arrive during refractoriness."""
    pops = {"input": Population("input", (6,), SpikeSource())}
    projs = []
    for k, refrac in enumerate((0.0, 1.5, 3.0)):
        for j, i_off in enumerate((0.3999, 0.4001, 2.0, 40.0)):
            name = f"r{k}_{j}"
            pops[name] = Population(name, (2,), LIF(cm=0.25, tau_m=10.0, tau_refrac=refrac, v_rest=-60.0,
                                                    v_reset=-60.0, v_thresh=-50.0, tau_syn_E=2.0, tau_syn_I=2.0,
                                                    i_offset=i_off))
            projs.append(Projection("input", name, AllToAll(), "excitatory", 0.5, 1.0))
            projs.append(Projection("input", name, AllToAll(), "inhibitory", 0.3, 3.0))
    # a long refractory period that outlasts the synaptic currents: the neuron sits at rest, quiet and
    # refractory, and must count the period down all the same (kicks 30 to 33 steps after each spike)
    pops["kick"] = Population("kick", (1,), SpikeSource())
    pops["long_refrac"] = Population("long_refrac", (4,), LIF(cm=0.25, tau_m=10.0, tau_refrac=30.0, v_rest=-60.0,
                                                              v_reset=-60.0, v_thresh=-50.0, tau_syn_E=0.5,
                                                              tau_syn_I=0.5))
    projs.append(Projection("kick", "long_refrac", AllToAll(), "excitatory", 8.0, 1.0))
    kicks = [10 + 40 * i + d for i, d in enumerate((0, 30, 31, 32, 33))]
    kicks = sorted(set(kicks + [k + 31 + j for j, k in enumerate(kicks)]))
    ev = {"input": noise(300.0, 300.0, 6, 1, 3),
          "kick": make_events(np.zeros(len(kicks)), np.zeros(len(kicks)), np.array(kicks) * 1000 + 10,
                              np.ones(len(kicks)))}
    return Graph(pops, projs, 1.0, "bursts_refractory"), ev, 300.0


def _flush_and_long_delays() -> tuple[Graph, np.ndarray, float]:
    """Tiny weights, slow synapses, delays of 0.5 to 16 ms (1 to 32 steps), dt 0.5 ms; input for the first
    100 ms only, so that in the silence after it every neuron's currents decay to the 2**-15 flush (inhibitory
    at 138 ms, excitatory at 385 to 422 ms) while the membrane, 0.01 mV under threshold at rest, still fires on
    them."""
    rng = np.random.default_rng(11)
    rows = tuple((int(i), int(j), float(w), float(d)) for i, j, w, d in
                 zip(rng.integers(0, 10, 80), rng.integers(0, 5, 80), rng.random(80) * 1e-3,
                     rng.integers(1, 33, 80) * 0.5))
    pops = {"input": Population("input", (10,), SpikeSource()),
            "slow": Population("slow", (5,), LIF(cm=0.05, tau_m=30.0, tau_refrac=0.5, v_rest=-60.0, v_reset=-62.0,
                                                 v_thresh=-59.99, tau_syn_E=40.0, tau_syn_I=7.0))}
    projs = [Projection("input", "slow", FromList(rows), "excitatory", 1.0, 0.5),
             Projection("input", "slow", AllToAll(), "inhibitory", 2e-4, 8.0)]
    return Graph(pops, projs, 0.5, "flush_delays"), noise(200.0, 100.0, 10, 1, 5), 500.0


def delta_channels_sparse() -> tuple[Graph, np.ndarray, float]:
    """DeltaLIF jumps, a polarity-channels source, Sparse weights with per-synapse delays, a loop."""
    rng = np.random.default_rng(1)
    base = dict(cm=0.5, tau_m=12.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-65.0, v_thresh=-50.0)
    pops = {"input": Population("input", (2, 4, 4), SpikeSource("channels")),
            "a": Population("a", (3, 3), DeltaLIF(**base)),
            "b": Population("b", (5,), LIF(**base, tau_syn_E=3.0, tau_syn_I=6.0)),
            "c": Population("c", (4,), DeltaLIF(**{**base, "i_offset": 0.2}))}
    projs = [Projection("input", "a", Sparse(rng.integers(0, 32, 200), rng.integers(0, 9, 200), rng.random(200) * 4),
                        "excitatory", 1.0, 1.0),
             Projection("input", "a", Sparse(rng.integers(0, 32, 50), rng.integers(0, 9, 50), rng.random(50),
                                             rng.integers(1, 4, 50).astype(float)), "inhibitory", 2.0, 1.0),
             Projection("a", "b", AllToAll(), "excitatory", 0.8, 1.0),
             Projection("b", "c", AllToAll(), "excitatory", 3.0, 1.0),
             Projection("c", "a", AllToAll(), "inhibitory", 1.0, 1.0, recurrent=True)]
    return Graph(pops, projs, 1.0, "delta_channels_sparse"), noise(300.0, 300.0, 4, 4, 3), 300.0


def izhikevich_regimes() -> tuple[Graph, np.ndarray, float]:
    """Izhikevich's regular spiking, intrinsically bursting, chattering, fast spiking and low-threshold
    regimes (bursts make the 1.85 dt steps after spikes), driven by bias and noise through both
    receptors; Izhikevich -> LIF -> Izhikevich and a recurrent inhibition."""
    regimes = {"rs": (0.02, 0.2, -65.0, 8.0), "ib": (0.02, 0.2, -55.0, 4.0), "ch": (0.02, 0.2, -50.0, 2.0),
               "fs": (0.1, 0.2, -65.0, 2.0), "lts": (0.02, 0.25, -65.0, 2.0)}
    pops = {"input": Population("input", (6,), SpikeSource())}
    projs = []
    for k, (name, (a, b, c, d)) in enumerate(regimes.items()):
        pops[name] = Population(name, (3,), Izhikevich(a=a, b=b, c=c, d=d, i_offset=(0.0, 4.0, 10.0)[k % 3],
                                                       tau_syn_E=3.0, tau_syn_I=6.0,
                                                       v_init=-70.0 + 2 * k, u_init=-14.0 + k))
        projs.append(Projection("input", name, AllToAll(), "excitatory", 4.0 + k, 1.0))
        projs.append(Projection("input", name, PopulationToOne(2) if k % 2 else AllToAll(), "inhibitory", 1.5, 2.0 + k))
    pops["lif"] = Population("lif", (3,), LIF(**BASE, tau_syn_E=5.0, tau_syn_I=5.0))
    projs += [Projection("rs", "lif", AllToAll(), "excitatory", 0.6, 1.0),
              Projection("lif", "fs", AllToAll(), "excitatory", 6.0, 2.0),
              Projection("fs", "ch", AllToAll(), "inhibitory", 2.0, 1.0),
              Projection("ch", "ch", LateralInhibition(), "inhibitory", 1.0, 1.0, recurrent=True)]
    return Graph(pops, projs, 1.0, "izhikevich_regimes"), noise(80.0, 400.0, 6, 1, 7), 400.0


def initial_state() -> tuple[Graph, np.ndarray, float]:
    """Neurons of one population that start apart (a PyNN script's random initial v): LIF and TDE cells
    from below rest to above threshold (spiking in step 0), Izhikevich cells at their own v and u, driven
    by noise so that each neuron's start shows in when it first fires."""
    pops = {"input": Population("input", (6,), SpikeSource()),
            "lif": Population("lif", (6,), LIF(**BASE, tau_syn_E=4.0, tau_syn_I=4.0),
                              initial={"v": [-72.0, -66.0, -60.0, -55.5, -50.5, -45.0]}),
            "tde": Population("tde", (2,), TDE(**BASE, tau_syn_E=10.0, tau_syn_E2=3.0),
                              initial={"v": [-51.0, -69.0]}),
            "izh": Population("izh", (4,), Izhikevich(tau_syn_E=3.0, i_offset=4.0),
                              initial={"v": [-75.0, -65.0, -55.0, 25.0], "u": [-16.0, -13.0, -10.0, 2.0]})}
    projs = [Projection("input", "lif", OneToOne(), "excitatory", 0.8, 1.0),
             Projection("input", "izh", PopulationToOne(3), "excitatory", 3.0, 1.0),
             Projection("input", "tde", AllToAll(), "facilitation", 0.3, 1.0),
             Projection("input", "tde", AllToAll(), "trigger", 0.3, 4.0),
             Projection("izh", "lif", AllToAll(), "inhibitory", 0.5, 1.0, recurrent=True)]
    return Graph(pops, projs, 1.0, "initial_state"), noise(60.0, 200.0, 6, 1, 11), 200.0


def conductances() -> tuple[Graph, np.ndarray, float]:
    """CondLIF: conductances driving towards their reversal potentials from each neuron's own v (the
    driving force changes sign below e_rev_I), refractory, a bias, and a recurrent inhibition through
    a LIF."""
    pops = {"input": Population("input", (6,), SpikeSource()),
            "cond": Population("cond", (4,), CondLIF(tau_m=10.0, cm=0.25, v_rest=-65.0, v_thresh=-52.0, tau_syn_E=3.0,
                                                     tau_syn_I=7.0, tau_refrac=1.5, e_rev_I=-80.0, i_offset=0.1),
                               initial={"v": [-85.0, -60.0, -55.0, -66.0]}),
            "lif": Population("lif", (2,), LIF())}
    projs = [Projection("input", "cond", AllToAll(), "excitatory", 0.02, 1.0),
             Projection("input", "cond", AllToAll(), "inhibitory", 0.01, 2.0),
             Projection("cond", "lif", AllToAll(), "excitatory", 2.0, 1.0),
             Projection("lif", "cond", AllToAll(), "inhibitory", 0.05, 1.0, recurrent=True)]
    return Graph(pops, projs, 1.0, "conductances"), noise(100.0, 300.0, 6, 1, 3), 300.0


def injected_currents() -> tuple[Graph, np.ndarray, float]:
    """Step currents (PyNN's DC, step, AC and noisy sources) on part of a LIF, a TDE, an Izhikevich and a
    CondLIF population: switching on, off, negative, summed where two reach one neuron, over a bias."""
    ac = np.round(0.6 * np.sin(np.arange(40, 120) * 0.2), 6)
    pops = {"input": Population("input", (4,), SpikeSource()),
            "lif": Population("lif", (4,), LIF(**BASE, tau_syn_E=4.0, tau_syn_I=4.0, i_offset=0.05)),
            "tde": Population("tde", (2,), TDE(**BASE, tau_syn_E=10.0, tau_syn_E2=3.0)),
            "izh": Population("izh", (2,), Izhikevich(tau_syn_E=3.0)),
            "cond": Population("cond", (2,), CondLIF(**BASE, tau_syn_E=3.0, tau_syn_I=5.0))}
    projs = [Projection("input", "lif", OneToOne(), "excitatory", 0.3, 1.0),
             Projection("input", "tde", AllToAll(), "facilitation", 0.3, 1.0),
             Projection("input", "tde", AllToAll(), "trigger", 0.3, 3.0),
             Projection("lif", "izh", AllToAll(), "excitatory", 2.0, 1.0),
             Projection("lif", "cond", AllToAll(), "excitatory", 0.01, 1.0)]
    currents = [StepCurrent("lif", [20, 60], [0.4, 0.0], neurons=[0, 1], name="dc"),
                StepCurrent("lif", [30, 50, 90], [0.2, -0.3, 0.1], neurons=[1, 3], name="steps"),
                StepCurrent("tde", np.arange(40, 121), np.append(ac, 0.0), name="ac"),
                StepCurrent("izh", [10, 70], [9.0, 3.0], neurons=[1], name="dc_izh"),
                StepCurrent("cond", [15, 100], [0.5, 0.0], name="dc_cond")]
    return Graph(pops, projs, 1.0, "injected_currents", currents=currents), noise(40.0, 150.0, 4, 1, 5), 150.0


def alpha_synapses() -> tuple[Graph, np.ndarray, float]:
    """AlphaLIF: sPyNNaker's alpha synapse, single inputs and bursts (the last input held, the exponential
    bumped), both receptors, dt 0.5 ms, into a LIF and back."""
    pops = {"input": Population("input", (5,), SpikeSource()),
            "alpha": Population("alpha", (3,), AlphaLIF(**BASE, tau_syn_E=2.0, tau_syn_I=4.0)),
            "lif": Population("lif", (2,), LIF(**BASE))}
    projs = [Projection("input", "alpha", AllToAll(), "excitatory", 1.2, 0.5),
             Projection("input", "alpha", PopulationToOne(1), "inhibitory", 0.8, 1.5),
             Projection("alpha", "lif", AllToAll(), "excitatory", 1.5, 0.5),
             Projection("lif", "alpha", AllToAll(), "inhibitory", 0.3, 1.0, recurrent=True)]
    return Graph(pops, projs, 0.5, "alpha_synapses"), noise(60.0, 200.0, 5, 1, 9), 200.0


#: the models of the exact_threshold case (AlphaLIF, which the compiled engine does not take, only in its test)
THRESHOLD_MODELS = {"lif": LIF, "tde": TDE, "cond": CondLIF, "delta": DeltaLIF, "alpha": AlphaLIF}


def exact_threshold(models=("lif", "tde", "cond", "delta")) -> tuple[Graph, np.ndarray, float]:
    """Membranes that land exactly on v_thresh (where ``v >= v_thresh`` and ``v > v_thresh`` part): in each
    model, the bias holds alpha = i_offset R + v_rest = v_thresh exactly (2.5 nA x 4 MOhm), and with tau_m =
    dt the closed form's factor exp(-1) < 1/2 rounds a membrane one ulp below alpha up onto it: v converges
    onto the threshold exactly, after every reset. Neuron 0 starts on the threshold (a spike in step 0),
    neuron 1 one nanovolt below (its first spike some steps later); both fire again and again. With
    ``v > v_thresh`` none would fire. Their spikes drive a LIF beside the input's noise. The four models
    of the case run on the compiled engine (torch's default kernel here)."""
    on = dict(BASE, tau_m=1.0, i_offset=2.5)
    start = {"v": [BASE["v_thresh"], BASE["v_thresh"] - 1e-9]}
    pops = {"input": Population("input", (4,), SpikeSource()),
            **{m: Population(m, (2,), THRESHOLD_MODELS[m](**on), initial=start) for m in models},
            "out": Population("out", (1,), LIF(**BASE))}
    projs = [Projection("input", "out", AllToAll(), "excitatory", 0.3, 1.0)]
    projs += [Projection(m, "out", AllToAll(), "excitatory", 4.0, 1.0) for m in models]
    graph = Graph(pops, projs, 1.0, "exact_threshold", metadata={"allow_unreached": True})
    return graph, noise(20.0, 300.0, 4, 1, 5), 300.0


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    build: Callable[[], tuple[Graph, object, float]]


CASES = (
    Case("every_connector", "every connector, per-synapse delays, LIF <-> TDE loop, bias",
         lambda: (every_connector(), noise(150.0, 400.0, 8, 8, 2), 400.0)),
    Case("tde_latch", "TDE latch: 19 fac/trig intervals, no recapture, flush then re-arm, inhibition", _tde_latch),
    Case("bursts_refractory", "threshold drive, spikes every step, fractional and long refractory", _bursts_and_refractory),
    Case("flush_delays", "every current decays to the 2^-15 flush, delays up to 32 steps, dt 0.5 ms",
         _flush_and_long_delays),
    Case("delta_channels_sparse", "DeltaLIF jumps, polarity channels, Sparse weights", delta_channels_sparse),
    Case("izhikevich_regimes", "Izhikevich RS/IB/CH/FS/LTS, bursts, both receptors, a LIF between",
         izhikevich_regimes),
    Case("initial_state", "per-neuron initial v (and u): below rest to above threshold, LIF, TDE, Izhikevich",
         initial_state),
    Case("conductances", "CondLIF: conductance inputs at each neuron's v, reversal below v, refractory, bias",
         conductances),
    Case("injected_currents", "step currents on, off, negative, summed, every step (AC), on four models",
         injected_currents),
    Case("alpha_synapses", "AlphaLIF: sPyNNaker's alpha synapse, single inputs and bursts, both receptors, dt 0.5",
         alpha_synapses),
    Case("exact_threshold", "membranes landing exactly on v_thresh (>= fires, > would not): LIF, TDE, CondLIF, "
         "DeltaLIF", exact_threshold),
)


def run_conformance(spec: str, out=print, cases=CASES) -> int:
    """Run every case on the target ``spec`` (e.g. ``lava``, ``torch:float32``) and the reference;
    print the table; 0 when every case passes (identical spikes), else 1."""
    label, name, options = parse_spec(spec)
    if name == "spinnaker":
        raise GraphError("the spinnaker target executes only on a board; here its conformance is structural",
                         fix="run tests/test_spinnaker.py, or --target spinnaker --map")
    out(f"conformance of {label} against the reference ({len(cases)} canonical graphs)")
    out(f"{'case':<24}{'neurons':>8}{'steps':>7}{'spikes':>9}  {'result':<12}{'time':>8}  what")
    failed = 0
    for case in cases:
        graph, events, duration = case.build()
        ref = compile(graph, "reference").run(events, duration)
        t0 = time.perf_counter()
        steps = int(round(duration / graph.dt))
        try:
            rec = compile(graph, name, **options).run(events, duration)
        except GraphError as e:
            failed += 1
            out(f"{case.name:<24}{graph.n_neurons:>8}{steps:>7}{'':>9}  {'refused':<12}{'':>8}  {e.what}")
            continue
        wall = time.perf_counter() - t0
        same = all(np.array_equal(ref.spikes[p][0], rec.spikes[p][0]) and
                   np.array_equal(ref.spikes[p][1], rec.spikes[p][1]) for p in ref.spikes)
        n_ref = sum(len(ref.spikes[p][0]) for p in ref.spikes if not graph.populations[p].is_source)
        if same:
            result = "pass"
        else:
            failed += 1
            rates = [(np.bincount(ref.spikes[p][1], minlength=graph.populations[p].size),
                      np.bincount(rec.spikes[p][1], minlength=graph.populations[p].size)) for p in ref.spikes]
            cos = cosine(np.concatenate([a for a, _ in rates]), np.concatenate([b for _, b in rates]))
            result = f"FAIL cos {cos:.3f}"
        out(f"{case.name:<24}{graph.n_neurons:>8}{steps:>7}{n_ref:>9,}  {result:<12}{wall:>7.2f}s  {case.what}")
    out(f"{len(cases) - failed} of {len(cases)} cases pass" + ("" if failed else f": {label} conforms"))
    return 1 if failed else 0
