"""``import snn_compile.pynn as sim``: the PyNN API, compiled by snn-compile for any of its targets.

The thin face of the PyNN front end (:mod:`pynn_io`, which builds the IR): it adds the compiler
(``backends.compile``) and ``setup(..., target=...)`` with the target's options. Everything else is
``pynn_io``'s — PyNN's own names, units and error classes::

    import snn_compile.pynn as sim
    sim.setup(timestep=1.0, target="torch", dtype="float64")
    cells = sim.Population(100, sim.IF_curr_exp(tau_m=10.0), label="cells")
    ...
    sim.run(1000.0)
    block = cells.get_data()  # a neo Block, as pyNN.nest gives it
"""

from __future__ import annotations

import warnings

import backends
import pynn_io
from pynn_io import *  # noqa: F401,F403 - the PyNN API
from pynn_io import control as _control
from pynn_io.errors import PyNNError, Refused
from snn_graph.errors import suggest


def _compile(graph, target, **options):
    t = backends.TARGETS[target]
    for option, what in (("record_v", "v"), ("record_syn", "gsyn_exc / gsyn_inh")):
        if option in options and option not in t.option_names():
            recorders = [n for n, t in backends.TARGETS.items() if option in t.option_names()]
            raise Refused(f"recording {what} on target {target!r}: it does not record it ({', '.join(recorders)} do)",
                          fix=f"record 'spikes' only, or run on one of {', '.join(recorders)}")
    return backends.compile(graph, target, **options)


pynn_io.state.compiler = _compile


def setup(timestep=None, min_delay="auto", max_delay="auto", target=None, seed=0, dialect=None, **extra_params):
    """PyNN's ``setup``, plus ``target`` (reference, torch, brian2, lava, spinnaker; default reference) and
    that target's options (``dtype``, ``device``, ``precision``, ``codegen``, ...) as keywords; ``seed``
    seeds the Poisson sources; ``dialect`` ("spynnaker", the default, or "pynn") chooses whose meanings
    the calls have where sPyNNaker's and PyNN's differ (docs/pynn.md). Keywords of other simulators'
    ``setup`` (sPyNNaker's ``n_boards_required``, NEST's ``spike_precision``, ...) are ignored with a
    warning. Under ``snn-compile STUDY.py`` the command line's target and flags win."""
    if extra_params.get("spike_precision", "on_grid") != "on_grid":
        raise Refused(f"spike_precision={extra_params['spike_precision']!r}: every target steps on a grid of dt, and "
                      "spikes are times of steps", fix="leave spike_precision out (or 'on_grid')")
    forced = pynn_io.state.target_default
    target = forced[0] if forced else (target or "reference")
    if target not in backends.TARGETS:
        raise PyNNError(f"unknown target {target!r}", fix=suggest(target, backends.TARGETS))
    names = backends.TARGETS[target].option_names()
    options = {k: v for k, v in extra_params.items() if k in names}
    if forced:
        options.update(forced[1])
    ignored = sorted(k for k in extra_params if k not in names)
    if ignored:
        warnings.warn(f"setup(): {', '.join(ignored)} ignored (not an option of target {target!r}: "
                      f"{', '.join(names)})", stacklevel=2)
    return _control.setup(timestep, min_delay, max_delay, target=target, options=options, seed=seed,
                          dialect=dialect)


def set_number_of_neurons_per_core(cell_type, n):
    """sPyNNaker's placement hint: how many neurons a core holds. Nothing to simulate here; the SpiNNaker
    target's mapping decides its own (``--target spinnaker --map``)."""
    warnings.warn(f"set_number_of_neurons_per_core({getattr(cell_type, '__name__', cell_type)}, {n}) ignored: "
                  "a board placement hint", stacklevel=2)


#: what other simulators' modules have and this one does not, and why (module attributes a script may ask for)
NOT_OFFERED = {
    "external_devices": "sPyNNaker's live injection and output need a board: snn-pinball live runs the loop here",
    "IF_curr_exp_sEMD": "it is an extra model: sim.extra_models.IF_curr_exp_sEMD",
}


class _NotOffered(Refused, AttributeError):
    """A name the module lacks: hasattr() says False, a script that uses it gets this error's message."""


def __getattr__(name):
    if name.startswith("__"):
        raise AttributeError(name)
    raise _NotOffered(f"snn_compile.pynn has no {name!r}" + (f": {NOT_OFFERED[name]}" if name in NOT_OFFERED else ""),
                      fix="docs/pynn.md lists what the front end offers")
