"""The Norse target's table of models: one row per model kind of ``snn_graph.models``.

A row names the functional step (:mod:`.functional`, each the reference rule of the same name), the
state a population starts in, and the constants it takes beyond the LIF's. :class:`NeuronCell` is a
population as a Norse cell (``norse.torch.module.snn.SNNCell``): ``cell(input, state) -> (z, state)``
with ``input`` the summed arriving weights per receptor, ``state=None`` its initial state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
from norse.torch.module.snn import SNNCell

from snn_graph.errors import GraphError

from . import functional as F


@dataclass(frozen=True)
class NorseModel:
    step: Callable  # (input per receptor, state, LIFParameters, dt) -> (z, state)
    state: Callable  # (v0, u0, zeros per receptor, rho0, dt) -> the state at a reset (v0, u0: (batch, n))
    params: tuple = ()  # LIFParameters fields beyond the LIF's, each a Constants attribute of that name


def _lif_state(v, u, zeros, rho, dt):
    return F.LIFState(v, zeros, rho)


_LIF = NorseModel(F.lif_step, _lif_state)

MODELS: dict[str, NorseModel] = {
    "LIF": _LIF,
    "DeltaLIF": _LIF,  # one-step currents: decay 0, init 1/((1 - exp_tc) R) (its constants)
    "CondLIF": NorseModel(F.cond_step, _lif_state, ("e_rev_E", "e_rev_I")),
    "TDE": NorseModel(F.tde_step, lambda v, u, zeros, rho, dt: F.TDEState(v, zeros, rho, zeros[0], zeros[0]),
                      ("scaling_factor",)),
    "AlphaLIF": NorseModel(F.alpha_step, lambda v, u, zeros, rho, dt: F.AlphaState(v, zeros, rho, zeros, zeros, zeros)),
    "Izhikevich": NorseModel(F.izhikevich_step,
                             lambda v, u, zeros, rho, dt: F.IzhikevichState(v, zeros, u, torch.full_like(v, dt)),
                             ("a", "b", "d")),
}


def model_of(pop) -> NorseModel:
    """The row of ``pop``'s model, or a clear error naming this table."""
    if pop.model.kind not in MODELS:
        raise GraphError(f"population {pop.name!r}: model {pop.model.kind!r} has no Norse lowering",
                         fix=f"add a row to MODELS in backends/norse/models.py (known: {', '.join(MODELS)})")
    return MODELS[pop.model.kind]


class NeuronCell(SNNCell):
    """One population of the graph as a Norse cell, stepping by its model's row; the IR's constants as
    tensors of ``dtype`` (``p``), each neuron's initial v (and u) as buffers."""

    def __init__(self, pop, dt: float, dtype, device, method: str = "super", alpha: float = 100.0):
        row = model_of(pop)
        c = pop.constants(dt)

        def t(x, kind=dtype):
            return torch.as_tensor(x, dtype=kind, device=device)

        receptors = pop.model.receptors
        p = F.LIFParameters(init=tuple(t(c.init[r]) for r in receptors),
                            decay=tuple(t(c.decay[r]) for r in receptors),
                            R=t(c.R), v_leak=t(c.v_rest), exp_tc=t(c.exp_tc), v_th=t(c.v_thresh),
                            v_reset=t(c.v_reset), i_offset=t(c.i_offset), rho_reset=t(c.T_refract, torch.int64),
                            method=method, alpha=alpha, **{k: t(getattr(c, k)) for k in row.params})
        super().__init__(row.step, self.initial_state, p, dt=dt)
        self.name, self.kind, self.n, self.receptors = pop.name, pop.model.kind, pop.size, receptors
        self.register_buffer("v0", t(pop.initial_array("v", c.v_init)))
        self.register_buffer("u0", t(pop.initial_array("u", c.u_init)))
        self._state = row.state

    def initial_state(self, input: tuple):
        """The state at a reset for the batch of ``input`` (any tensor of it gives the batch size)."""
        batch = input[0].shape[0]
        v = self.v0.expand(batch, -1).clone()
        zeros = tuple(torch.zeros_like(v) for _ in self.receptors)
        rho = torch.zeros(v.shape, dtype=torch.int64, device=v.device)
        return self._state(v, self.u0.expand(batch, -1).clone(), zeros, rho, self.dt)

    def extra_repr(self) -> str:
        return f"{self.name}: {self.kind}, {self.n} neurons, dt={self.dt} ms, method={self.p.method}"
