"""Builder of the sP network and of the variants the paper sweeps.

``build_pinball()`` with its defaults is exactly ``pinball.yaml`` (a test
holds them together); ``build_pinball(rf_size=5, sigma_deg=10)`` gives the
characterisation variants (RF size 3/5/7/9/11, angular sigma 10/30/50/150).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from snn_graph import (LIF, TDE, Conv2d, GaussianAngular, GaussianKernel, Graph, LateralInhibition, Neighbour,
                       Population, PopulationToOne, Projection, SpikeSource, SumPool2d)

#: Preferred direction (deg, 0 = right, 90 = up) -> pixel step (dx, dy) of the
#: motion it detects between two neighbouring receptive fields.
DIRECTIONS: dict[int, tuple[int, int]] = {
    0: (1, 0), 45: (1, -1), 90: (0, -1), 135: (-1, -1),
    180: (-1, 0), 225: (-1, 1), 270: (0, 1), 315: (1, 1),
}


def ds_name(angle: int) -> str:
    return f"ds_{angle}"


DS_POPULATIONS = [ds_name(a) for a in DIRECTIONS]


def pair_offsets(dx: int, dy: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """Offsets (within a TDE pair cell) of the cell the motion reaches first
    (facilitation) and second (trigger)."""
    first = (max(-dx, 0), max(-dy, 0))
    return first, (first[0] + dx, first[1] + dy)


# sPyNNaker's published sEMD example, the start DESIGN.md records as working.
_BASE = dict(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0)


@dataclass(frozen=True)
class PinballParams:
    rf_size: int = 3
    sigma_deg: float = 30.0
    input_size: int = 128
    kernel_sigma: float = 0.8
    filter_map: LIF = LIF(**_BASE, tau_syn_E=5.0, tau_syn_I=20.0)
    segment_map: LIF = LIF(**_BASE, tau_syn_E=20.0, tau_syn_I=20.0)
    tde: TDE = TDE(**_BASE, tau_syn_E=20.0, tau_syn_E2=20.0, tau_syn_I=20.0, scaling_factor=100.0)
    readout: LIF = LIF(**{**_BASE, "v_reset": -60.0}, tau_syn_E=20.0, tau_syn_I=20.0)
    # the ds_wta units: a near-perfect integrator (tau_m 1 s) with fast, strong lateral inhibition counts its
    # DS population's spikes instead of racing to threshold; the fastest such unit that still answers within
    # the paper's 21.7 ms reaction time (`snn-pinball tune --stage wta`, experiments/tune.py)
    wta: LIF = LIF(**{**_BASE, "v_reset": -60.0, "tau_m": 1000.0}, tau_syn_E=20.0, tau_syn_I=1.0)
    filter_weight: float = 1.5  # x normalised Gaussian kernel
    segment_weight: float = 0.45  # per filter-map cell of a receptive field
    facilitation_weight: float = 0.2
    trigger_weight: float = 0.2
    wta_weight: float = 0.02  # per TDE -> its WTA unit (chosen by `snn-pinball tune --stage wta`)
    readout_gain: float = 25.0  # x w_ij / N_i (50 saturates the readout at 1000 px/s)
    wta_inhibition: float = 5.0
    readout_inhibition: float = 0.3
    delay_filter: float = 1.0
    delay_segment: float = 1.0
    delay_facilitation: float = 2.0
    delay_trigger: float = 1.0
    delay_readout: float = 1.0
    delay_wta: float = 1.0  # DS -> ds_wta
    delay_wta_inhibition: float = 1.0  # ds_wta lateral inhibition


def segment_geometry(n_in: int, rf: int) -> tuple[int, tuple[int, int]]:
    """Cells per side and (before, after) padding so rf x rf blocks tile n_in."""
    n = math.ceil(n_in / rf)
    pad = n * rf - n_in
    return n, (pad // 2, pad - pad // 2)


def build_pinball(params: PinballParams | None = None, **overrides) -> Graph:
    p = replace(params or PinballParams(), **overrides)
    n_in = p.input_size
    n_filter = n_in // 2
    n_seg, (pb, pa) = segment_geometry(n_filter, p.rf_size)
    pops = {
        "input": Population("input", (n_in, n_in), SpikeSource(polarity="positive")),
        "filter_map": Population("filter_map", (n_filter, n_filter), p.filter_map),
        "segment_map": Population("segment_map", (n_seg, n_seg), p.segment_map),
    }
    projs = [
        Projection("input", "filter_map", Conv2d(GaussianKernel(3, p.kernel_sigma), (2, 2), (1, 1, 1, 1)),
                   "excitatory", p.filter_weight, p.delay_filter, "input->filter_map"),
        Projection("filter_map", "segment_map", SumPool2d((p.rf_size, p.rf_size), (pb, pa, pb, pa)),
                   "excitatory", p.segment_weight, p.delay_segment, "filter_map->segment_map"),
    ]
    for angle, (dx, dy) in DIRECTIONS.items():
        name = ds_name(angle)
        pops[name] = Population(name, (n_seg - abs(dy), n_seg - abs(dx)), p.tde)
        fac, trig = pair_offsets(dx, dy)
        projs += [
            Projection("segment_map", name, Neighbour(*fac), "facilitation", p.facilitation_weight,
                       p.delay_facilitation, f"segment_map->{name}:facilitation"),
            Projection("segment_map", name, Neighbour(*trig), "trigger", p.trigger_weight,
                       p.delay_trigger, f"segment_map->{name}:trigger"),
        ]
    pops["ds_wta"] = Population("ds_wta", (len(DIRECTIONS),), p.wta)
    pops["angle_readout"] = Population("angle_readout", (36,), p.readout)
    for k, angle in enumerate(DIRECTIONS):
        name = ds_name(angle)
        projs += [
            Projection(name, "ds_wta", PopulationToOne(k), "excitatory", p.wta_weight, p.delay_wta,
                       f"{name}->ds_wta"),
            Projection(name, "angle_readout", GaussianAngular(p.sigma_deg, float(angle), len(DIRECTIONS)),
                       "excitatory", p.readout_gain, p.delay_readout, f"{name}->angle_readout"),
        ]
    projs += [
        Projection("ds_wta", "ds_wta", LateralInhibition(), "inhibitory", p.wta_inhibition,
                   p.delay_wta_inhibition, "ds_wta:lateral_inhibition", recurrent=True),
        Projection("angle_readout", "angle_readout", LateralInhibition(), "inhibitory", p.readout_inhibition,
                   p.delay_readout, "angle_readout:lateral_inhibition", recurrent=True),
    ]
    meta = {"paper": "Can Spiking Neural Networks play pinball?", "rf_size": p.rf_size,
            "sigma_deg": p.sigma_deg, "directions_deg": list(DIRECTIONS)}
    return Graph(pops, projs, 1.0, "pinball", meta)


#: The paper's network (pinball.yaml at RF 3x3).
PAPER = PinballParams()

#: The low-latency network (pinball_lowlatency.yaml): same architecture and neuron counts, timing and
#: WTA parameters chosen by ``snn-pinball tune`` (experiments/tune.py; docs/tuning.md): a faster filter
#: map (tau_syn_E 2, weight x3 to keep its drive), faster segment and trigger currents (tau_syn_E 5,
#: tau_syn_E2 5; segment weight x4 to keep a burst per passage), a fast angle readout (tau_m 5,
#: tau_syn_E 1, tau_syn_I 2, gain 2400) and its own WTA weights.
LOW_LATENCY = replace(
    PAPER,
    filter_map=replace(PAPER.filter_map, tau_syn_E=2.0),
    filter_weight=4.5,
    segment_map=replace(PAPER.segment_map, tau_syn_E=5.0),
    segment_weight=1.8,
    tde=replace(PAPER.tde, tau_syn_E=20.0, tau_syn_E2=5.0),
    readout=replace(PAPER.readout, tau_m=5.0, tau_syn_E=1.0, tau_syn_I=2.0),
    readout_inhibition=0.3,
    readout_gain=2400.0,
    wta=replace(PAPER.wta, tau_m=1000.0, tau_syn_E=20.0, tau_syn_I=1.0),
    wta_weight=0.05,
    wta_inhibition=5.0,
)

NETWORKS: dict[str, PinballParams] = {"paper": PAPER, "lowlatency": LOW_LATENCY}


def network_params(name: str | None) -> PinballParams:
    """The parameters of a named network ("paper", "lowlatency"); None is the paper's."""
    if name is None:
        return PAPER
    if name not in NETWORKS:
        from snn_graph import GraphError

        raise GraphError(f"unknown network {name!r}", fix=f"use one of: {', '.join(NETWORKS)}")
    return NETWORKS[name]
