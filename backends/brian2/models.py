"""The Brian2 target's table of models: per model kind, the variables and the statements of its step.

A row gives a NeuronGroup's state variables beyond v, the refractory timer and the currents (with
their initial values), its constants (Brian2 variable -> what it holds, its value from snn_graph's
``Constants``), and the statements of step 2 of DESIGN.md (drive, membrane, threshold, reset) as
Brian2 abstract code. :mod:`.program` wraps them in the arrival and the decay that every model shares.
Each row transcribes the rule of the same name in ``backends/reference/semantics.py`` (``RULES``).

Exactness: every statement is one binary operation (so Brian2's symbolic rewriting cannot
reassociate a sum or a product) and a branch is an exact select ``x * s + y * (1 - s)``, s in {0, 1}.
All values are dimensionless numbers in PyNN units. Statements set ``spiked``, the group's threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

from snn_graph.errors import GraphError
from snn_graph.models import LATCH_THRESHOLD, Izhikevich

#: our receptor -> Brian2 current variable
RECEPTOR_VARIABLE = {"excitatory": "I_exc", "inhibitory": "I_inh", "facilitation": "I_fac", "trigger": "I_trig"}


@dataclass(frozen=True)
class Brian2Model:
    constants: dict  # variable -> (what it holds, value from Constants); float unless named in ``integers``
    state: dict  # variable -> initial value from Constants (v, refract and the currents excluded)
    code: tuple  # statements: the drive, membrane, threshold (sets spiked) and reset
    integers: tuple = ()
    synapse: str = "exponential"  # or "alpha": sPyNNaker's alpha synapse (program._update_code writes its steps)


_LIF_CONSTANTS = {
    "R": ("membrane resistance tau_m/cm (MOhm)", lambda c: c.R),
    "exp_tc": ("exp(-dt/tau_m)", lambda c: c.exp_tc),
    "v_rest": ("resting potential (mV)", lambda c: c.v_rest),
    "v_reset": ("reset potential (mV)", lambda c: c.v_reset),
    "v_thresh": ("threshold (mV)", lambda c: c.v_thresh),
    "i_offset": ("bias current (nA)", lambda c: c.i_offset),
    "T_refract": ("refractory steps ceil(tau_refrac/dt)", lambda c: c.T_refract),
}

#: the LIF membrane of ``current``: closed form outside the refractory period, threshold, reset
_LIF_MEMBRANE = (
    "t_ir = current * R",
    "alpha = t_ir + v_rest",
    "active = int(refract <= 0)",
    "t_gap = alpha - v",
    "t_leak = exp_tc * t_gap",
    "v_new = alpha - t_leak",
    "t_a = v_new * active",
    "t_b = v * (1 - active)",
    "v = t_a + t_b",
    "refract = refract - (1 - active)",
    "spiked = v >= v_thresh",
    "fired = int(spiked)",
    "t_r = v_reset * fired",
    "t_k = v * (1 - fired)",
    "v = t_r + t_k",
    "refract = T_refract * fired + refract * (1 - fired)",
)

_LIF = Brian2Model(_LIF_CONSTANTS, {}, ("t_in = I_exc - I_inh", "current = t_in + i_offset") + _LIF_MEMBRANE,
                   ("T_refract",))

_TDE = Brian2Model(
    {**_LIF_CONSTANTS, "scaling_factor": ("sEMD output scaling", lambda c: c.scaling_factor)},
    {"m": lambda c: 0.0, "trig_old": lambda c: 0.0},
    (
        f"arm = int(I_trig >= {LATCH_THRESHOLD!r}) * int(m == 0) * int(trig_old == 0)",
        "m_keep = m * (1 - arm)",
        "m_new = I_fac * arm",
        "m = m_keep + m_new",
        f"m = m * int(I_trig >= {LATCH_THRESHOLD!r})",
        # a copy, not an alias: numpy code generation reads variables as views, and I_trig is
        # written back after its decay
        "trig_old = clip(I_trig, -inf, inf)",
        "tm = I_trig * m",
        "drive = tm * scaling_factor",
        "t_in = drive - I_inh",
        "current = t_in + i_offset",
    ) + _LIF_MEMBRANE,
    ("T_refract",),
)

_IZH = Brian2Model(
    {"a": ("recovery rate a (1/ms)", lambda c: c.a), "b": ("recovery sensitivity b", lambda c: c.b),
     "d": ("recovery jump at a spike d", lambda c: c.d), "v_reset": ("reset potential c (mV)", lambda c: c.v_reset),
     "v_thresh": ("threshold (mV)", lambda c: c.v_thresh), "i_offset": ("bias current (nA)", lambda c: c.i_offset),
     "h_dt": ("step length dt (ms)", lambda c: c.dt),
     "h_tq": ("step after a spike, 1.85 dt (ms)", lambda c: c.dt * Izhikevich.TQ_OFFSET)},
    {"u": lambda c: c.u_init, "h": lambda c: c.dt},
    (
        "t_in = I_exc - I_inh",
        "current = t_in + i_offset",
        "p_1 = 140.0 + current",
        "pre = p_1 - u",
        "q_1 = 0.04 * v",
        "q_2 = 5.0 + q_1",
        "q_3 = q_2 * v",
        "alpha = pre + q_3",
        "e_1 = h * alpha",
        "e_2 = e_1 * 0.5",
        "eta = v + e_2",
        "b_1 = b * v",
        "b_2 = b_1 - u",
        "b_3 = h * b_2",
        "b_4 = b_3 * a",
        "beta = b_4 * 0.5",
        "g_1 = 0.04 * eta",
        "g_2 = 5.0 + g_1",
        "g_3 = g_2 * eta",
        "k_1 = pre - beta",
        "k_2 = k_1 + g_3",
        "k_3 = h * k_2",
        "v_new = v + k_3",
        "n_1 = -u",
        "n_2 = n_1 - beta",
        "n_3 = b * eta",
        "n_4 = n_2 + n_3",
        "a_h = a * h",
        "n_5 = a_h * n_4",
        "u_new = u + n_5",
        "spiked = v_new >= v_thresh",
        "fired = int(spiked)",
        "t_r = v_reset * fired",
        "t_k = v_new * (1 - fired)",
        "v = t_r + t_k",
        "u_d = u_new + d",
        "t_u = u_d * fired",
        "t_w = u_new * (1 - fired)",
        "u = t_u + t_w",
        "h_a = h_tq * fired",
        "h_b = h_dt * (1 - fired)",
        "h = h_a + h_b",
    ),
)

_COND = Brian2Model(
    {**_LIF_CONSTANTS, "e_rev_E": ("excitatory reversal potential (mV)", lambda c: c.e_rev_E),
     "e_rev_I": ("inhibitory reversal potential (mV)", lambda c: c.e_rev_I)},
    {},
    (
        "d_exc = e_rev_E - v",
        "c_exc = I_exc * d_exc",
        "d_inh = e_rev_I - v",
        "n_inh = -I_inh",
        "c_inh = n_inh * d_inh",
        "t_in = c_exc - c_inh",
        "current = t_in + i_offset",
    ) + _LIF_MEMBRANE,
    ("T_refract",),
)

_ALPHA = Brian2Model(_LIF_CONSTANTS, {f"{v}_{r}": (lambda c: 0.0) for r in ("I_exc", "I_inh") for v in ("lin", "exp", "q")},
                     _LIF.code, ("T_refract",), synapse="alpha")

MODELS: dict[str, Brian2Model] = {"LIF": _LIF, "DeltaLIF": _LIF, "TDE": _TDE, "Izhikevich": _IZH, "CondLIF": _COND,
                                  "AlphaLIF": _ALPHA}


def model_of(pop) -> Brian2Model:
    """The row of ``pop``'s model, or a clear error naming this table."""
    if pop.model.kind not in MODELS:
        raise GraphError(f"population {pop.name!r}: model {pop.model.kind!r} has no Brian2 lowering",
                         fix=f"add a row to MODELS in backends/brian2/models.py (known: {', '.join(MODELS)})")
    return MODELS[pop.model.kind]
