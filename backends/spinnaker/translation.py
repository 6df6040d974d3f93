"""The declarative translation from the IR's names and units to sPyNNaker's.

One table says, per IR model, which PyNN cell type it becomes, how each
parameter is called there and in which unit, and which PyNN receptor each IR
receptor is. The generator reads only this table; nothing else in the
backend knows a PyNN name.

Units: the IR already uses PyNN's (ms, nF, mV, nA), so every unit factor is 1;
the column is kept so that a model in other units would change one line.
Weights: nA for current synapses; for ``IF_curr_delta`` see :func:`weight_factor`.
sPyNNaker wants positive magnitudes, the receptor gives the sign
(pyNN.nest would want negative inhibitory weights: ``WEIGHT_SIGN`` = -1 there).
Delays: IR delays are whole steps; PyNN delays are ms (``steps * dt``).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Param:
    """One parameter: its PyNN name, the factor from IR unit to PyNN unit, and the unit."""

    pynn: str
    factor: float = 1.0
    unit: str = ""


@dataclass(frozen=True)
class CellType:
    """An IR model as a PyNN cell type of ``pyNN.spiNNaker``."""

    pynn: str  # attribute path under the ``sim`` module, e.g. "extra_models.IF_curr_exp_sEMD"
    params: dict = field(default_factory=dict)  # IR name -> Param
    initial: dict = field(default_factory=dict)  # IR name -> PyNN state variable (initial value)
    receptors: dict = field(default_factory=dict)  # IR receptor -> PyNN receptor_type
    # receptor order of sPyNNaker's synapse type (ring buffer index)
    synapse_order: tuple = ()
    delta: bool = False  # a delta synapse: the PyNN weight is nA ms (see weight_factor)


_LIF_PARAMS = {
    "tau_m": Param("tau_m", 1.0, "ms"),
    "cm": Param("cm", 1.0, "nF"),
    "v_rest": Param("v_rest", 1.0, "mV"),
    "v_reset": Param("v_reset", 1.0, "mV"),
    "v_thresh": Param("v_thresh", 1.0, "mV"),
    "tau_refrac": Param("tau_refrac", 1.0, "ms"),
    "tau_syn_E": Param("tau_syn_E", 1.0, "ms"),
    "tau_syn_I": Param("tau_syn_I", 1.0, "ms"),
    "i_offset": Param("i_offset", 1.0, "nA"),
}

CELL_TYPES: dict[str, CellType] = {
    "SpikeSource": CellType("SpikeSourceArray"),
    "LIF": CellType(
        "IF_curr_exp", _LIF_PARAMS, {"v_init": "v"},
        {"excitatory": "excitatory", "inhibitory": "inhibitory"},
        ("excitatory", "inhibitory"),
    ),
    "DeltaLIF": CellType(
        "IF_curr_delta", {k: v for k, v in _LIF_PARAMS.items() if not k.startswith("tau_syn")}, {"v_init": "v"},
        {"excitatory": "excitatory", "inhibitory": "inhibitory"},
        ("excitatory", "inhibitory"), delta=True,
    ),
    "TDE": CellType(
        "extra_models.IF_curr_exp_sEMD",
        {**_LIF_PARAMS, "tau_syn_E2": Param("tau_syn_E2", 1.0, "ms"),
         "scaling_factor": Param("scaling_factor", 1.0, "")},
        {"v_init": "v"},
        {"facilitation": "excitatory", "trigger": "excitatory2", "inhibitory": "inhibitory"},
        ("excitatory", "excitatory2", "inhibitory"),
    ),
    "AlphaLIF": CellType(  # sPyNNaker's IF_curr_alpha (synapse_types_alpha_impl.h)
        "IF_curr_alpha", _LIF_PARAMS, {"v_init": "v"},
        {"excitatory": "excitatory", "inhibitory": "inhibitory"},
        ("excitatory", "inhibitory"),
    ),
    "CondLIF": CellType(  # sPyNNaker's IF_cond_exp (input_type_conductance.h); weights in µS
        "IF_cond_exp",
        {**_LIF_PARAMS, "e_rev_E": Param("e_rev_E", 1.0, "mV"), "e_rev_I": Param("e_rev_I", 1.0, "mV")},
        {"v_init": "v"},
        {"excitatory": "excitatory", "inhibitory": "inhibitory"},
        ("excitatory", "inhibitory"),
    ),
    "Izhikevich": CellType(  # sPyNNaker's IZK_curr_exp; its threshold is fixed at 30 mV there too
        "Izhikevich",
        {"a": Param("a", 1.0, "1/ms"), "b": Param("b", 1.0, ""), "c": Param("c", 1.0, "mV"),
         "d": Param("d", 1.0, "mV/ms"), "i_offset": Param("i_offset", 1.0, "nA"),
         "tau_syn_E": Param("tau_syn_E", 1.0, "ms"), "tau_syn_I": Param("tau_syn_I", 1.0, "ms")},
        {"v_init": "v", "u_init": "u"},
        {"excitatory": "excitatory", "inhibitory": "inhibitory"},
        ("excitatory", "inhibitory"),
    ),
}

#: sPyNNaker takes weight magnitudes for every receptor (of IF_cond_exp too: conductances are positive).
WEIGHT_SIGN: dict[str, int] = {"excitatory": 1, "inhibitory": 1, "facilitation": 1, "trigger": 1}

#: The live injection population replaces a SpikeSource in live mode.
LIVE_SOURCE = "external_devices.SpikeInjector"


def cell_type(kind: str, population: str | None = None) -> CellType:
    if kind not in CELL_TYPES:
        from snn_graph.errors import GraphError

        raise GraphError((f"population {population!r}: " if population else "") +
                         f"model {kind!r} has no SpiNNaker translation",
                         fix=f"add it to backends/spinnaker/translation.py (known: {', '.join(CELL_TYPES)})")
    return CELL_TYPES[kind]


def pynn_parameters(pop) -> tuple[dict, dict]:
    """(cell parameters, initial values) of an IR population in PyNN names and units."""
    ct = cell_type(pop.model.kind)
    params, initial = {}, {}
    values = pop.model.to_dict()
    for name, p in ct.params.items():
        params[p.pynn] = float(values[name]) * p.factor
    for name, state in ct.initial.items():
        v = values.get(name)
        if v is None and name == "v_init":
            v = values["v_rest"]  # IR: None means start at rest
        initial[state] = float(v)
    return params, initial


def weight_factor(pop, dt: float) -> float:
    """IR weight -> PyNN weight of a projection onto ``pop``. 1 for current synapses (nA both sides).
    ``IF_curr_delta`` on sPyNNaker adds ``weight / dt`` to the closed-form membrane step, so an IR
    delta weight ``w`` (mV moved) is written as ``w * init * dt`` with the model's own ``init``."""
    if not cell_type(pop.model.kind).delta:
        return 1.0
    c = pop.constants(dt)
    return c.init["excitatory"] * dt


def pynn_receptor(pop, receptor: str) -> str:
    return cell_type(pop.model.kind).receptors[receptor]
