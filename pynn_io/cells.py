"""PyNN's standard cell and synapse types as the front end offers them, and the IR model each becomes.

A cell type here is PyNN's own class (its parameters, defaults, units, receptors), with identity
translations: the front end keeps parameters under their PyNN names and turns them into an IR model
at compile time through the table :data:`CELLS`. sPyNNaker's meanings win where PyNN's and
sPyNNaker's differ, since the studies to port are sPyNNaker scripts: ``Izhikevich`` is sPyNNaker's
``IZK_curr_exp`` (exponential current synapses, ``tau_syn_E``/``tau_syn_I`` = 5 ms), not PyNN's
delta-synapse model, and inhibitory current weights may be given positive (sPyNNaker) or negative
(PyNN's rule): the IR takes the magnitude either way. Every other standard type is refused by name
when a script instantiates it (:func:`refused_types`), never approximated.
"""

from __future__ import annotations

from dataclasses import dataclass

from pyNN import standardmodels
from pyNN.standardmodels import build_translations, cells as std, synapses as std_synapses

from snn_graph.models import LIF, TDE, AlphaLIF, CondLIF, DeltaLIF, Izhikevich as IRIzhikevich, SpikeSource

from .errors import Refused


def _identity(names) -> dict:
    return build_translations(*[(n, n) for n in names])


def _as_is(cls) -> type:
    """PyNN's own standard type, its parameters kept under their names (identity translations)."""
    return type(cls.__name__, (cls,), {"__doc__": cls.__doc__, "__module__": __name__,
                                       "translations": _identity(cls.default_parameters)})


IF_curr_exp = _as_is(std.IF_curr_exp)
IF_curr_delta = _as_is(std.IF_curr_delta)
IF_curr_alpha = _as_is(std.IF_curr_alpha)
IF_cond_exp = _as_is(std.IF_cond_exp)
SpikeSourceArray = _as_is(std.SpikeSourceArray)


class Izhikevich(std.Izhikevich):
    """sPyNNaker's ``Izhikevich`` (``IZK_curr_exp``): PyNN's Izhikevich (2003) cell with exponentially
    decaying current synapses (``tau_syn_E``, ``tau_syn_I``), stepped by sPyNNaker's midpoint rule."""

    default_parameters = {**std.Izhikevich.default_parameters, "tau_syn_E": 5.0, "tau_syn_I": 5.0}
    units = {**std.Izhikevich.units, "tau_syn_E": "ms", "tau_syn_I": "ms"}
    voltage_based_synapses = False
    translations = _identity(default_parameters)


class IF_curr_exp_sEMD(standardmodels.StandardCellType):
    """sPyNNaker's ``extra_models.IF_curr_exp_sEMD``: the Time-Difference Encoder of the pinball
    study. ``excitatory`` is the facilitation input (``tau_syn_E``), ``excitatory2`` the trigger
    (``tau_syn_E2``); the trigger's current, gated by the facilitation current latched at its onset
    and ``scaling_factor``, drives the membrane (snn_graph.models.TDE)."""

    default_parameters = {"tau_m": 20.0, "cm": 1.0, "v_rest": -65.0, "v_reset": -65.0, "v_thresh": -50.0,
                          "tau_syn_E": 5.0, "tau_syn_E2": 5.0, "tau_syn_I": 5.0, "tau_refrac": 0.1,
                          "i_offset": 0.0, "scaling_factor": 1.0}
    recordable = ["spikes", "v"]
    conductance_based = False
    receptor_types = ("excitatory", "excitatory2", "inhibitory")
    default_initial_values = {"v": -65.0, "isyn_exc": 0.0, "isyn_exc2": 0.0, "isyn_inh": 0.0,
                              "multiplicator": 0.0, "exc2_old": 0.0}
    units = {"v": "mV", "isyn_exc": "nA", "isyn_exc2": "nA", "isyn_inh": "nA", "multiplicator": "nA",
             "exc2_old": "nA", "v_rest": "mV", "v_reset": "mV", "v_thresh": "mV", "cm": "nF", "tau_m": "ms",
             "tau_syn_E": "ms", "tau_syn_E2": "ms", "tau_syn_I": "ms", "tau_refrac": "ms", "i_offset": "nA",
             "scaling_factor": ""}
    translations = _identity(default_parameters)


class SpikeSourcePoisson(std.SpikeSourcePoisson):
    """Spikes of a Poisson process, drawn by the front end per step (probability ``rate * dt``) from the
    run's seeded generator (``setup(seed=...)``), so that every target gets the same spikes."""

    translations = _identity(std.SpikeSourcePoisson.default_parameters)


class StaticSynapse(std_synapses.StaticSynapse):
    """PyNN's fixed-weight synapse. Its weights are checked by the front end (one sign per projection,
    none negative on an excitatory receptor), not by PyNN's current-based sign rule, which sPyNNaker
    scripts do not follow."""

    translations = _identity(std_synapses.StaticSynapse.default_parameters)
    parameter_checks = {}

    def _get_minimum_delay(self):
        from .simulator import state

        return state.dt if state.min_delay == "auto" else state.min_delay


@dataclass(frozen=True)
class CellRow:
    """How one cell type becomes an IR model: the model, its receptors, and its state variables."""

    model: type
    receptors: dict  # PyNN receptor -> IR receptor
    initial: dict  # PyNN state variable -> IR parameter (every other state variable starts at 0, refused otherwise)


_LIF_RECEPTORS = {"excitatory": "excitatory", "inhibitory": "inhibitory"}

#: cell type -> its IR model; a type not here is not offered by the front end
CELLS: dict[type, CellRow] = {
    IF_curr_exp: CellRow(LIF, _LIF_RECEPTORS, {"v": "v_init"}),
    IF_curr_delta: CellRow(DeltaLIF, _LIF_RECEPTORS, {"v": "v_init"}),
    IF_cond_exp: CellRow(CondLIF, _LIF_RECEPTORS, {"v": "v_init"}),
    IF_curr_alpha: CellRow(AlphaLIF, _LIF_RECEPTORS, {"v": "v_init"}),
    Izhikevich: CellRow(IRIzhikevich, _LIF_RECEPTORS, {"v": "v_init", "u": "u_init"}),
    IF_curr_exp_sEMD: CellRow(TDE, {"excitatory": "facilitation", "excitatory2": "trigger",
                                    "inhibitory": "inhibitory"}, {"v": "v_init"}),
    SpikeSourceArray: CellRow(SpikeSource, {}, {}),
    SpikeSourcePoisson: CellRow(SpikeSource, {}, {}),
}

#: why a standard type is refused, by the kind of thing it is
_WHY = {
    "cond": "the IR's one conductance-based model is IF_cond_exp (exponential conductances, sPyNNaker's)",
    "cell": "the IR has no such neuron model (its models: IF_curr_exp, IF_curr_alpha, IF_curr_delta, IF_cond_exp, "
            "IF_curr_exp_sEMD, Izhikevich, SpikeSourceArray, SpikeSourcePoisson)",
    "source": "the IR's spike sources are SpikeSourceArray and SpikeSourcePoisson",
    "synapse": "the IR's synapses are static: plasticity and stochastic or electrical synapses are not modelled",
}


def _refusal(name: str, why: str):
    def __init__(self, *args, **kwargs):
        raise Refused(f"{name} is not supported by snn-compile: {why}",
                      fix="use a supported type (docs/pynn.md lists them) or run this part on a PyNN simulator")
    return __init__


def refused_types() -> dict[str, type]:
    """Every standard cell and synapse type of PyNN that the front end does not offer, each a
    subclass of PyNN's own whose instantiation raises :class:`Refused` naming it."""
    offered = {c.__name__ for c in CELLS} | {"StaticSynapse"}
    out = {}
    for module, kind in ((std, "cell"), (std_synapses, "synapse")):
        for name, cls in vars(module).items():
            if name in offered or name.startswith("_") or not isinstance(cls, type) or \
                    not issubclass(cls, standardmodels.StandardModelType) or cls.__module__ != module.__name__:
                continue
            if kind == "cell" and name.startswith("SpikeSource"):
                kind_of = "source"
            elif kind == "cell" and getattr(cls, "conductance_based", False) is True:
                kind_of = "cond"
            else:
                kind_of = kind
            why = _WHY[kind_of]
            out[name] = type(name, (cls,), {"__init__": _refusal(name, why), "__doc__": f"Refused: {why}."})
    return out
