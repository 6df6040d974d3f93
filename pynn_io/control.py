"""setup, run, reset, end and the state queries of the PyNN API, over :data:`pynn_io.simulator.state`."""

from __future__ import annotations

import gc

from pyNN import common
from pyNN.recording import get_io

from . import simulator
from .errors import PyNNError

state = simulator.state
#: ms: sPyNNaker's machine time step, PyNN's default
DEFAULT_TIMESTEP = {"spynnaker": 1.0, "pynn": 0.1}


def setup(timestep=None, min_delay="auto", max_delay="auto", target="reference", options=None, seed=0,
          dialect=None, **extra_params):
    """Start a new network: ``timestep`` (ms; sPyNNaker's 1.0, or PyNN's 0.1 in the ``pynn`` dialect),
    the ``target`` it compiles for at the first ``run()`` and that target's ``options``; ``seed`` seeds
    the SpikeSourcePoisson spikes (the same on every target); ``dialect`` ("spynnaker" or "pynn")
    whose meanings the calls have where the two differ (docs/pynn.md)."""
    dialect = state.default_dialect if dialect is None else dialect
    if dialect not in ("spynnaker", "pynn"):
        raise PyNNError(f"unknown dialect {dialect!r}", fix="use dialect='spynnaker' or dialect='pynn'")
    if timestep is None:
        timestep = DEFAULT_TIMESTEP[dialect]
    if not (isinstance(timestep, (int, float)) and timestep > 0):
        raise PyNNError(f"timestep must be a positive number of ms, got {timestep!r}", fix="setup(timestep=1.0)")
    common.setup(timestep, min_delay, **dict(extra_params, max_delay=max_delay))
    state.clear()
    _freeze_heap()
    state.dt = float(timestep)
    state.min_delay, state.max_delay = min_delay, max_delay
    state.target, state.options, state.seed, state.dialect = target, dict(options or {}), int(seed), dialect
    return 0


def _freeze_heap() -> None:
    """Moves the objects alive at ``setup()`` (numpy, torch, PyNN, the script's imports) out of the cyclic
    collector's sight until ``end()`` (``gc.freeze``): a network's tens of thousands of new objects (one
    ``ID`` per neuron, one spike-time ``Sequence`` per source) otherwise set off collections that walk that
    whole heap again and again (about 0.16 s of the pinball deployment script's 0.24 s before its first
    ``run()``: the collector on against off). A network set up before, and not ended, is collected first."""
    if gc.get_freeze_count():
        gc.unfreeze()
        gc.collect()
    gc.freeze()


def end(compatible_output=True):
    """Write what ``record(..., to_file=...)`` asked for; the heap frozen at ``setup()`` is handed back to the
    cyclic collector."""
    for population, variables, filename in state.write_on_end:
        population.write_data(get_io(filename), variables)
    state.write_on_end = []
    gc.unfreeze()


run, run_until = common.build_run(simulator)
run_for = run
reset = common.build_reset(simulator)
initialize = common.initialize


def get_current_time():
    return state.t


def get_time_step():
    return state.dt


def get_min_delay():
    """``setup(min_delay=...)``, or with "auto" the shortest delay of the network (one step without any)."""
    if state.min_delay != "auto":
        return state.min_delay
    delays = [prj._delay.min() for prj in state.projections if len(prj)]
    return float(min(delays)) if delays else state.dt


def get_max_delay():
    return state.max_delay


def num_processes():
    return 1


def rank():
    return 0
