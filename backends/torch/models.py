"""The torch target's table of models: what each of its three paths needs of a model kind.

One row per model kind of ``snn_graph.models``; each path finds a model here and nowhere else:

- the Norse-style cells (:mod:`.cells`, ``kernel="torch"`` and CUDA): the step function, the initial
  state of a block, and the per-neuron constants beyond the common ones (``Params`` fields);
- the fused window kernel (:mod:`.cpu_kernel`, ``kernel="cpu"``): its branch, or None where it has
  none (a stage with such a block is stepped by the cells instead, exactly as well);
- the event-driven engine (:mod:`.engine`, the CPU default): its branch (one of ``ENGINE_BRANCHES``)
  and the initial values of the state slots it uses beyond v and the currents.

Each row's arithmetic is the rule of the same name in ``backends/reference/semantics.py``
(``RULES``), operation for operation. Populations of kinds that share a row share blocks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from snn_graph.errors import GraphError

from . import cells


#: the engine's branches, in the order of its codes (0: a source); engine.py's loop has one per name
ENGINE_BRANCHES = ("source", "LIF", "TDE", "Izhikevich", "CondLIF")


@dataclass(frozen=True)
class TorchModel:
    name: str  # the block kind: kinds with one row share blocks
    step: Callable  # cells: (inputs per receptor, state, Params) -> (spikes, state)
    initial: Callable  # cells: (block, batch) -> the block's state at a reset
    params: dict  # Params field -> its constant (from snn_graph Constants), beyond the common ones
    kernel: str | None  # the fused window kernel's branch ("LIF", "TDE"), None: no branch there
    engine: str | None  # the engine's branch (ENGINE_BRANCHES); None: the tensor path runs it (auto picks it)
    engine_state: dict = None  # engine state slot (4, 5) -> its initial value from Constants (else 0)
    engine_state_names: dict = None  # engine state slot -> the state variable a population may start per neuron

    @property
    def engine_code(self) -> int:
        return ENGINE_BRANCHES.index(self.engine)


_LIF = TorchModel("LIF", cells.lif_step, lambda b, batch: cells.lif_state(b.v_init, batch, len(b.receptors)),
                  {}, "LIF", "LIF")

MODELS: dict[str, TorchModel] = {
    "LIF": _LIF,
    "DeltaLIF": _LIF,  # the LIF step with one-step currents (its constants say so)
    "TDE": TorchModel("TDE", cells.tde_step, lambda b, batch: cells.tde_state(b.v_init, batch),
                      {"scaling_factor": lambda c: c.scaling_factor}, "TDE", "TDE"),
    "CondLIF": TorchModel("CondLIF", cells.cond_step,
                          lambda b, batch: cells.lif_state(b.v_init, batch, len(b.receptors)),
                          {"e_rev_E": lambda c: c.e_rev_E, "e_rev_I": lambda c: c.e_rev_I}, None, "CondLIF"),
    "AlphaLIF": TorchModel("AlphaLIF", cells.alpha_step, lambda b, batch: cells.alpha_state(b.v_init, batch), {},
                           None, None),
    "Izhikevich": TorchModel("Izhikevich", cells.izh_step,
                             lambda b, batch: cells.izh_state(b.params, b.v_init, batch),
                             {"a": lambda c: c.a, "b": lambda c: c.b, "d": lambda c: c.d, "dt": lambda c: c.dt,
                              "u_init": lambda c: c.u_init},
                             None, "Izhikevich", {4: lambda c: c.u_init, 5: lambda c: c.dt}, {4: "u"}),  # u, h
}


def model_of(pop) -> TorchModel:
    """The row of ``pop``'s model, or a clear error naming this table."""
    if pop.model.kind not in MODELS:
        raise GraphError(f"population {pop.name!r}: model {pop.model.kind!r} has no torch lowering",
                         fix=f"add a row to MODELS in backends/torch/models.py (known: {', '.join(MODELS)})")
    return MODELS[pop.model.kind]
