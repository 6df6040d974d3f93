"""Neuron models of the IR.

Each model is a frozen dataclass of its parameters in PyNN units
(ms, nF, mV, nA). ``constants(dt)`` turns them into the discrete-time
constants that every backend uses; no backend re-derives them.

Discrete-time update at step t (sPyNNaker ``neuron_impl_standard.h``):

1. ``I_r += (sum of weights arriving at t) * init_r``
2. drive: LIF and DeltaLIF ``I_exc``; TDE the sEMD latch (see :class:`TDE`);
   if ``refract <= 0``: ``I = drive - I_inh + i_offset``,
   ``alpha = I*R + v_rest``, ``v <- alpha - exp_tc*(alpha - v)``;
   else ``refract -= 1``.
   ``v >= v_thresh`` -> spike, ``v = v_reset``, ``refract = T_refract``.
3. ``I_r <- I_r * decay_r``; ``|I_r| < 2**-15`` becomes exactly 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

from .errors import GraphError, suggest

#: One unit of sPyNNaker's S16.15 ``accum``: currents below it are flushed to 0.
FLUSH_THRESHOLD = 2.0**-15
#: The board's value of the literal ``0.001k`` in the sEMD latch (33 * 2**-15).
LATCH_THRESHOLD = 33 * 2.0**-15


@dataclass(frozen=True)
class Constants:
    """Discrete-time constants of one population, computed once in float64."""

    dt: float
    decay: dict  # receptor -> exp(-dt/tau_r)
    init: dict  # receptor -> (tau_r/dt) * (1 - decay_r)
    exp_tc: float
    R: float
    T_refract: int
    v_rest: float
    v_reset: float
    v_thresh: float
    v_init: float
    i_offset: float
    scaling_factor: float = 0.0
    # CondLIF: the reversal potentials the conductances drive towards
    e_rev_E: float = 0.0
    e_rev_I: float = 0.0
    # Izhikevich: recovery rate and sensitivity, its jump at a spike, its initial value
    a: float = 0.0
    b: float = 0.0
    d: float = 0.0
    u_init: float = 0.0


def _exp_receptor(tau: float, dt: float) -> tuple[float, float]:
    decay = math.exp(-dt / tau)
    return decay, (tau / dt) * (1.0 - decay)


@dataclass(frozen=True)
class SpikeSource:
    """Fed from outside: one spike per neuron per step at most.

    ``polarity`` selects which event-camera events drive it:
    ``positive`` (ON), ``negative`` (OFF) or ``both``.
    """

    polarity: str = "both"

    kind: ClassVar[str] = "SpikeSource"
    receptors: ClassVar[tuple[str, ...]] = ()
    POLARITIES: ClassVar[tuple[str, ...]] = ("positive", "negative", "both", "channels")

    def __post_init__(self):
        if self.polarity not in self.POLARITIES:
            raise GraphError(
                f"unknown polarity {self.polarity!r}",
                fix=f"use one of {', '.join(self.POLARITIES)}",
            )

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class LIF:
    """PyNN ``IF_curr_exp``: leaky integrate-and-fire, exponential current synapses.

    ``tau_m dv/dt = (v_rest - v) + R (I_exc - I_inh + i_offset)``, ``R = tau_m/cm``,
    integrated by sPyNNaker's closed form per step:
    ``alpha = I R + v_rest``, ``v <- alpha - exp(-dt/tau_m) (alpha - v)``.
    Currents decay as ``I_r <- I_r exp(-dt/tau_syn_r)``.
    """

    tau_m: float = 20.0
    cm: float = 1.0
    v_rest: float = -65.0
    v_reset: float = -65.0
    v_thresh: float = -50.0
    tau_refrac: float = 0.1
    tau_syn_E: float = 5.0
    tau_syn_I: float = 5.0
    i_offset: float = 0.0
    v_init: float | None = None  # None: start at v_rest

    kind: ClassVar[str] = "LIF"
    receptors: ClassVar[tuple[str, ...]] = ("excitatory", "inhibitory")
    RECEPTOR_TAU: ClassVar[dict] = {"excitatory": "tau_syn_E", "inhibitory": "tau_syn_I"}
    POSITIVE: ClassVar[tuple[str, ...]] = ("tau_m", "cm", "tau_syn_E", "tau_syn_I")

    def __post_init__(self):
        for name in self.POSITIVE:
            if not getattr(self, name) > 0:
                raise GraphError(
                    f"{self.kind} parameter {name} must be > 0, got {getattr(self, name)}",
                    fix=f"give {name} a positive value",
                )
        if self.tau_refrac < 0:
            raise GraphError(
                f"tau_refrac must be >= 0, got {self.tau_refrac}", fix="use tau_refrac >= 0"
            )
        if self.v_reset >= self.v_thresh:
            raise GraphError(
                f"v_reset ({self.v_reset}) >= v_thresh ({self.v_thresh}): the neuron would fire every step",
                fix="set v_reset below v_thresh",
            )

    def tau(self, receptor: str) -> float:
        return getattr(self, self.RECEPTOR_TAU[receptor])

    def constants(self, dt: float) -> Constants:
        decay, init = {}, {}
        for r in self.receptors:
            decay[r], init[r] = _exp_receptor(self.tau(r), dt)
        return Constants(
            dt=dt,
            decay=decay,
            init=init,
            exp_tc=math.exp(-dt / self.tau_m),
            R=self.tau_m / self.cm,
            # Guard against 1.0/0.1 style round-off before the ceiling.
            T_refract=int(math.ceil(round(self.tau_refrac / dt, 9))),
            v_rest=self.v_rest,
            v_reset=self.v_reset,
            v_thresh=self.v_thresh,
            v_init=self.v_rest if self.v_init is None else self.v_init,
            i_offset=self.i_offset,
            scaling_factor=getattr(self, "scaling_factor", 0.0),
            e_rev_E=getattr(self, "e_rev_E", 0.0),
            e_rev_I=getattr(self, "e_rev_I", 0.0),
        )

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        if d.get("v_init") is None:
            d.pop("v_init", None)
        return d


@dataclass(frozen=True)
class TDE(LIF):
    """sPyNNaker ``IF_curr_exp_sEMD``: a Time-Difference Encoder.

    Receptors: ``facilitation`` (PyNN "excitatory", tau_syn_E),
    ``trigger`` (PyNN "excitatory2", tau_syn_E2), ``inhibitory``.
    Each step, before the membrane update (the latch of
    ``synapse_types_get_excitatory_input``)::

        if I_trig >= 0.001k and m == 0 and trig_old == 0:  m = I_fac
        elif I_trig < 0.001k:                              m = 0
        trig_old = I_trig
        drive = I_trig * m * scaling_factor

    The facilitation current itself injects nothing.
    """

    tau_syn_E2: float = 5.0
    scaling_factor: float = 1.0

    kind: ClassVar[str] = "TDE"
    receptors: ClassVar[tuple[str, ...]] = ("facilitation", "trigger", "inhibitory")
    RECEPTOR_TAU: ClassVar[dict] = {
        "facilitation": "tau_syn_E",
        "trigger": "tau_syn_E2",
        "inhibitory": "tau_syn_I",
    }
    POSITIVE: ClassVar[tuple[str, ...]] = ("tau_m", "cm", "tau_syn_E", "tau_syn_E2", "tau_syn_I")


@dataclass(frozen=True)
class CondLIF(LIF):
    """PyNN ``IF_cond_exp`` as sPyNNaker runs it: the LIF with exponentially decaying conductances.

    The receptors' values are conductances ``g_r`` (µS; they arrive, decay and flush as the LIF's
    currents do), turned into currents with this step's v before the membrane update
    (``input_type_conductance.h``)::

        I = g_exc (e_rev_E - v) - (-g_inh) (e_rev_I - v) + i_offset

    then the LIF's closed form. Weights are µS. The board stores conductances with 10 more fraction
    bits than currents (weights x 1024, shifted back by ``input_type_get_input_value``); this float rule
    flushes them at the currents' 2**-15, the board at 2**-25 µS (docs/pynn.md).
    """

    e_rev_E: float = 0.0
    e_rev_I: float = -70.0

    kind: ClassVar[str] = "CondLIF"


@dataclass(frozen=True)
class AlphaLIF(LIF):
    """PyNN ``IF_curr_alpha`` as sPyNNaker runs it (``synapse_types_alpha_impl.h``): the LIF with alpha-shaped
    current synapses. Per receptor three values, a linear term ``lin``, an exponential ``exp`` and the last
    input ``q``; a step whose summed weight ``w`` is positive sets ``q = w``, ``exp <- exp decay + 1``,
    ``lin <- (lin + w dt/tau^2) (1 - 1/exp)`` (the new exp); the receptor's current is ``lin exp``; after
    the membrane update ``lin <- lin + q dt/tau^2``, ``exp <- exp decay`` (flushed below 2**-15). One input
    alone gives the current ``w (dt/tau^2) n decay^n`` n steps after it (0 in its own step): PyNN's alpha
    shape, peaking at ``w / (e tau)`` at t = tau, where NEST's peaks at ``w``; several inputs approximate
    a sum of alphas (the last input's q drives lin). The PyNN front end offers the model in the sPyNNaker
    dialect (docs/pynn.md). ``init[r]`` holds ``dt/tau_r^2``."""

    tau_syn_E: float = 0.5  # PyNN's and sPyNNaker's IF_curr_alpha defaults
    tau_syn_I: float = 0.5

    kind: ClassVar[str] = "AlphaLIF"

    def constants(self, dt: float) -> Constants:
        import dataclasses

        c = LIF.constants(self, dt)
        return dataclasses.replace(c, init={r: dt / self.tau(r) ** 2 for r in self.receptors})


@dataclass(frozen=True)
class DeltaLIF:
    """PyNN ``IF_curr_delta``: leaky integrate-and-fire with instantaneous synapses.

    A spike of weight ``w`` (mV) moves v by ``w`` in the step it arrives; between
    spikes v relaxes to ``v_rest + R i_offset`` with ``tau_m``. It is the LIF update
    above with currents that last one step: ``decay_r = 0`` and
    ``init_r = 1 / ((1 - exp_tc) R)``, so that the closed form's step
    ``(1 - exp_tc) R I`` is ``w``. sPyNNaker's ``IF_curr_delta`` divides the summed
    weight by dt before the same closed form, so the SpiNNaker translation writes
    ``w * init * dt`` (nA ms) as the PyNN weight and the board steps v by ``w`` too.
    NIR's ``LIF`` and ``IF`` import as this model.
    """

    tau_m: float = 20.0
    cm: float = 1.0
    v_rest: float = -65.0
    v_reset: float = -65.0
    v_thresh: float = -50.0
    tau_refrac: float = 0.1
    i_offset: float = 0.0
    v_init: float | None = None

    kind: ClassVar[str] = "DeltaLIF"
    receptors: ClassVar[tuple[str, ...]] = ("excitatory", "inhibitory")
    POSITIVE: ClassVar[tuple[str, ...]] = ("tau_m", "cm")

    __post_init__ = LIF.__post_init__
    to_dict = LIF.to_dict

    def constants(self, dt: float) -> Constants:
        exp_tc = math.exp(-dt / self.tau_m)
        R = self.tau_m / self.cm
        init = 1.0 / ((1.0 - exp_tc) * R)
        return Constants(
            dt=dt,
            decay={r: 0.0 for r in self.receptors},
            init={r: init for r in self.receptors},
            exp_tc=exp_tc,
            R=R,
            T_refract=int(math.ceil(round(self.tau_refrac / dt, 9))),
            v_rest=self.v_rest,
            v_reset=self.v_reset,
            v_thresh=self.v_thresh,
            v_init=self.v_rest if self.v_init is None else self.v_init,
            i_offset=self.i_offset,
        )


@dataclass(frozen=True)
class Izhikevich:
    """PyNN ``Izhikevich`` as sPyNNaker runs it (``IZK_curr_exp``): exponential current synapses.

    ``dv/dt = 0.04 v^2 + 5 v + 140 - u + I``, ``du/dt = a (b v - u)``, ``I = I_exc - I_inh + i_offset``,
    integrated by sPyNNaker's midpoint step (``neuron_model_izh_impl.h``, ``rk2_kernel_midpoint``) of
    length ``h``::

        pre = 140 + I - u;  alpha = pre + (5 + 0.04 v) v;  eta = v + (h alpha) / 2
        beta = (h (b v - u) a) / 2
        v <- v + h (pre - beta + (5 + 0.04 eta) eta);  u <- u + (a h) (-u - beta + b eta)

    ``h`` is dt, except in the step after a spike: ``1.85 dt`` (the board's ``SIMPLE_TQ_OFFSET``).
    ``v >= 30`` (sPyNNaker's fixed threshold) -> spike, ``v = c``, ``u += d``; no refractory period.
    Currents arrive, decay and flush as the LIF's. Units: mV, ms, nA as in PyNN (``I`` enters dv/dt
    as mV/ms).

    As for every model, this float64 rule takes the board's scheme with the real numbers its literals
    stand for: the core's ``MAGIC_MULTIPLIER`` (1311 / 2**15 = 0.040008544921875) and
    ``SIMPLE_TQ_OFFSET`` (60620 / 2**15 = 1.8499755859375) are the S16.15 words of 0.04 and 1.85, as its
    ``expk`` tables are the words of ``exp``; the board's own words are the fixed-point mode's business.
    """

    a: float = 0.02
    b: float = 0.2
    c: float = -65.0
    d: float = 2.0
    i_offset: float = 0.0
    v_init: float = -70.0
    u_init: float = -14.0
    tau_syn_E: float = 5.0
    tau_syn_I: float = 5.0

    kind: ClassVar[str] = "Izhikevich"
    receptors: ClassVar[tuple[str, ...]] = ("excitatory", "inhibitory")
    RECEPTOR_TAU: ClassVar[dict] = LIF.RECEPTOR_TAU
    POSITIVE: ClassVar[tuple[str, ...]] = ("tau_syn_E", "tau_syn_I")
    #: sPyNNaker's IZK_curr_exp threshold (``ThresholdTypeStatic(30.0)``), not a parameter there either
    V_THRESH: ClassVar[float] = 30.0
    #: the step after a spike is this many dt long (``SIMPLE_TQ_OFFSET`` of neuron_model_izh_impl.h)
    TQ_OFFSET: ClassVar[float] = 1.85

    def __post_init__(self):
        for name in self.POSITIVE:
            if not getattr(self, name) > 0:
                raise GraphError(f"{self.kind} parameter {name} must be > 0, got {getattr(self, name)}",
                                 fix=f"give {name} a positive value")
        if self.c >= self.V_THRESH:
            raise GraphError(f"Izhikevich c ({self.c}) >= the threshold {self.V_THRESH:g} mV: the neuron would "
                             "fire every step", fix="set c below 30 mV")

    tau = LIF.tau
    to_dict = LIF.to_dict

    def constants(self, dt: float) -> Constants:
        decay, init = {}, {}
        for r in self.receptors:
            decay[r], init[r] = _exp_receptor(self.tau(r), dt)
        return Constants(dt=dt, decay=decay, init=init, exp_tc=0.0, R=0.0, T_refract=0, v_rest=0.0,
                         v_reset=self.c, v_thresh=self.V_THRESH, v_init=self.v_init, i_offset=self.i_offset,
                         a=self.a, b=self.b, d=self.d, u_init=self.u_init)


#: Model name in YAML -> class. Backends dispatch on ``kind``.
MODELS: dict[str, type] = {m.kind: m for m in (SpikeSource, LIF, TDE, DeltaLIF, Izhikevich, CondLIF, AlphaLIF)}


def make_model(kind: str, params: dict):
    """Build a model from its YAML name and parameter mapping, with clear errors."""
    if not isinstance(kind, str) or kind not in MODELS:
        raise GraphError(f"unknown model {kind!r}", fix=suggest(kind, MODELS))
    cls = MODELS[kind]
    known = [f.name for f in fields(cls)]
    for key in params:
        if key not in known:
            raise GraphError(
                f"unknown {kind} parameter {key!r}", fix=suggest(key, known)
            )
    values = {}
    for f in fields(cls):
        if f.name not in params:
            continue
        v = params[f.name]
        if f.type in ("float", "float | None"):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise GraphError(
                    f"{kind} parameter {f.name} must be a finite number, got {v!r}",
                    fix=f"write {f.name}: <number>",
                )
            v = float(v)
        elif f.type == "str" and not isinstance(v, str):
            raise GraphError(f"{kind} parameter {f.name} must be a name, got {v!r}",
                             fix=f"write {f.name}: <name>")
        values[f.name] = v
    return cls(**values)


ALL_RECEPTORS = ("excitatory", "inhibitory", "facilitation", "trigger")

#: the names ``snn_graph`` exports: the constants, ``Constants``, every model class, the table and its builder
__all__ = ["FLUSH_THRESHOLD", "LATCH_THRESHOLD", "Constants", "MODELS", "make_model", "ALL_RECEPTORS",
           *(m.__name__ for m in MODELS.values())]
