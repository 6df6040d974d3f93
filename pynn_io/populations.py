"""PyNN's Population, PopulationView and Assembly over the front end's state.

Parameters are kept per neuron under their PyNN names (as ``pyNN.mock`` keeps them); the IR model a
population becomes is decided at compile time (:mod:`pynn_io.build`). Setting a parameter or an
initial value is a change to the network (``state.declare``).
"""

from __future__ import annotations

import numpy as np
from pyNN import common, errors
from pyNN.parameters import ParameterSpace, Sequence, simplify
from pyNN.standardmodels import StandardCellType

from . import simulator
from .cells import CELLS, SpikeSourceArray, SpikeSourcePoisson
from .errors import PyNNError, Refused, script_line
from .recording import Recorder


class Assembly(common.Assembly):
    _simulator = simulator


def _reverse(pop, names, native):
    """PyNN parameters (identity translations) from a view's or population's native values."""
    return pop.celltype.reverse_translate(native(*pop.celltype.get_native_names(*names)))


def _set_values(pop, parameter_space, idx) -> None:
    """Set parameters of ``pop``'s neurons ``idx``. A spike source's times and rates are its input, not the
    compiled network: they may change between runs; anything else is a change to the network."""
    state = simulator.state
    if isinstance(pop.celltype, (SpikeSourceArray, SpikeSourcePoisson)):
        state.sources_changed = True
    else:
        state.declare(f"setting {', '.join(parameter_space.keys())} of {pop.label!r}")
    for n, value in parameter_space.items():
        if isinstance(idx, slice):
            pop._parameters[n] = value
        else:
            pop._parameters[n][idx] = value
    check_spike_times(pop)


def check_spike_times(pop) -> None:
    """A SpikeSourceArray's times in order, as PyNN's simulators require (InvalidParameterValueError)."""
    if not isinstance(pop.celltype, SpikeSourceArray):
        return
    value = pop._parameters["spike_times"]
    for k, seq in enumerate([value] if isinstance(value, Sequence) else value):
        t = np.asarray(seq.value, dtype=np.float64)
        if len(t) > 1 and (np.diff(t) < 0).any():
            raise InvalidSpikeTimes(f"SpikeSourceArray {pop.label!r}: the spike times of neuron {k} are not in order "
                                    f"({', '.join(f'{x:g}' for x in t[:6])}{', ...' if len(t) > 6 else ''})",
                                    fix="sort each neuron's spike times")


class InvalidSpikeTimes(PyNNError, errors.InvalidParameterValueError):
    """Spike times out of order: PyNN's own error class, with the script's line."""


class PopulationView(common.PopulationView):
    _assembly_class = Assembly
    _simulator = simulator

    def _get_parameters(self, *names):
        return _reverse(self, names, self._get_native_parameters)

    def _in_population(self):
        """The population this view selects from, and the view's neurons' indices in it."""
        return self.grandparent, self.index_in_grandparent(np.arange(self.size))

    def _get_native_parameters(self, *names):
        pop, idx = self._in_population()
        return ParameterSpace({n: simplify(pop._parameters[n][idx]) for n in names}, shape=(self.size,))

    def _set_parameters(self, parameter_space):
        parameter_space.evaluate(simplify=False)
        pop, idx = self._in_population()
        _set_values(pop, parameter_space, idx)

    def _set_initial_value_array(self, variable, initial_values):
        pop, idx = self._in_population()
        pop._store_initial(variable, initial_values, idx)

    def _get_view(self, selector, label=None):
        return PopulationView(self, selector, label)


class Population(common.Population):
    __doc__ = common.Population.__doc__
    _simulator = simulator
    _recorder_class = Recorder
    _assembly_class = Assembly

    def _create_cells(self):
        state = simulator.state
        if not isinstance(self.celltype, StandardCellType) or type(self.celltype) not in CELLS:
            raise Refused(f"cell type {type(self.celltype).__name__} is not one snn-compile offers",
                          fix="use a cell type of snn_compile.pynn (docs/pynn.md lists them)")
        state.declare(f"creating population {self.label!r}")
        self._ir_name = state.unique_name(self.label)
        self._where = script_line()
        ids = np.arange(state.id_counter, state.id_counter + self.size)
        self.all_cells = np.array([simulator.ID(i) for i in ids], dtype=simulator.ID)
        self._mask_local = np.ones(self.size, dtype=bool)
        # translated without PyNN's deep copy of the parameters (for a 128x128 SpikeSourceArray, 16k Sequences
        # copied one by one: 0.4 s), then the evaluated arrays copied, so that populations sharing a cell type
        # object never share their values
        space = self.celltype.translate(self.celltype.parameter_space, copy=False)
        space.shape = (self.size,)
        space.evaluate(simplify=False)
        self._parameters = {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in space.as_dict().items()}
        self._initial = {k: np.full(self.size, float(v)) for k, v in self.celltype.default_initial_values.items()}
        check_spike_times(self)
        for cell in self.all_cells:
            cell.parent = self
        state.id_counter += self.size
        state.populations.append(self)

    def _set_initial_value_array(self, variable, initial_values):
        self._store_initial(variable, initial_values, slice(None))

    def _store_initial(self, variable, initial_values, idx):
        simulator.state.declare(f"initializing {variable} of {self.label!r}")
        if variable not in self._initial:
            raise Refused(f"{type(self.celltype).__name__} has no state variable {variable!r}",
                          fix=f"its state variables are: {', '.join(self._initial) or 'none'}")
        try:
            values = initial_values.evaluate(simplify=False) if hasattr(initial_values, "evaluate") else initial_values
            self._initial[variable][idx] = np.asarray(values, dtype=np.float64)
        except ValueError as e:
            raise PyNNError(f"initial {variable} of {self.label!r}: {str(e).splitlines()[0]}",
                            fix=f"give one value, or one per neuron ({len(self._initial[variable][idx])})") from None

    def _get_view(self, selector, label=None):
        return PopulationView(self, selector, label)

    def _get_parameters(self, *names):
        return _reverse(self, names, self._get_native_parameters)

    def _get_native_parameters(self, *names):
        return ParameterSpace({n: simplify(self._parameters[n]) for n in names}, shape=(self.size,))

    def _set_parameters(self, parameter_space):
        parameter_space.evaluate(simplify=False)
        _set_values(self, parameter_space, slice(None))
