"""PyNN's current sources, lowered to the IR's step currents (``snn_graph.StepCurrent``).

Each source keeps its parameters under their PyNN names; ``inject_into`` notes the neurons it reaches.
The build lowers every (source, population) pair to a StepCurrent, with sPyNNaker's timing
(``current_source_*.h``): a source is on in the steps ``round(start / dt) <= t < round(stop / dt)``; a
step source holds ``amplitudes[k]`` from step ``round(times[k] / dt)``; an AC source gives
``offset + amplitude sin(2 pi frequency (t - start) + phase)`` (phase in degrees, t - start counted
from the source's first step); a noisy source a new ``mean + stdev N(0, 1)`` every ``round(dt_noise / dt)``
steps, drawn by the front end from the run's seed (so the same on every target, not the board's draws).
AC and noisy sources change every step or few, so their steps are lowered up to the end of each run.
"""

from __future__ import annotations

import numpy as np
from pyNN.parameters import ParameterSpace, Sequence
from pyNN.standardmodels import build_translations, electrodes as std

from snn_graph.graph import StepCurrent

from . import simulator
from .errors import PyNNError, script_line

#: an end time this large (PyNN's default stop of 1e12 ms) means "never"
NEVER = 1e11


class _Source:
    """What every front-end current source shares: its parameters, its targets, its lowering."""

    def __init__(self, **parameters):
        object.__setattr__(self, "_targets", [])  # (population, neuron indices)
        object.__setattr__(self, "_where", script_line())
        super().__init__(**parameters)
        simulator.state.current_sources.append(self)

    def set_native_parameters(self, parameters):
        """New parameters: input, not the compiled network, so they may change between runs (from the next
        run's first step on, as a board's or NEST's source would)."""
        parameters.evaluate(simplify=True)
        self.parameter_space.update(**{k: v for k, v in parameters.items()})
        self.check()

    def check(self) -> None:
        """Refuse parameters no simulator takes (PyNN's ValueError, at the script's line)."""

    def get_native_parameters(self):
        space = ParameterSpace({k: v for k, v in self.parameter_space.items()}, self.get_schema(), (1,))
        space.evaluate(simplify=True)
        return space

    def get_parameters(self):
        """The parameters by name, sequences as arrays (as pyNN.nest gives them)."""
        return {k: np.asarray(self._value(k), dtype=np.float64) if isinstance(self._value(k), (list, np.ndarray))
                else self._value(k) for k in self.parameter_space.keys()}

    def _value(self, name):
        v = self.parameter_space[name]
        v = v.base_value if hasattr(v, "base_value") else v
        if isinstance(v, np.ndarray) and v.shape == (1,):
            v = v[0]
        return v.value if isinstance(v, Sequence) else v

    def inject_into(self, cells):
        from .build import members  # the build's own reading of a Population, View or Assembly

        simulator.state.declare(f"injecting a {type(self).__name__}")
        if isinstance(cells, (list, tuple)) or hasattr(cells, "parent") and not hasattr(cells, "size"):
            ids = list(cells) if isinstance(cells, (list, tuple)) else [cells]
            by_pop: dict = {}
            for i in ids:
                by_pop.setdefault(id(i.parent), (i.parent, []))[1].append(i.parent.id_to_index(i))
            targets = [(pop, np.asarray(idx, dtype=np.int64)) for pop, idx in by_pop.values()]
        else:
            targets = members(cells)
        for pop, _ in targets:
            if not pop.celltype.injectable:
                raise PyNNError(f"a current injected into {pop.label!r}, a {type(pop.celltype).__name__}: it takes no "
                                "current", fix="inject into a population of a neuron model")
        self._targets.extend(targets)

    def record(self):
        """The injected current, as the simulators record it: its value in every step of the run."""
        object.__setattr__(self, "_recorded", True)

    def _get_data(self):
        if not getattr(self, "_recorded", False):
            raise PyNNError(f"{type(self).__name__}.get_data() before record()", fix="call source.record() first")
        state = simulator.state
        n = state.steps
        steps, amps = self.lower(state.dt, n + 1, np.random.default_rng([state.seed, 1 << 20,
                                                                         state.current_sources.index(self)]))
        values = StepCurrent("recorded", steps, amps).values(0, n + 1)
        return np.arange(n + 1) * state.dt, values

    def lower(self, dt: float, until: int, rng) -> tuple[np.ndarray, np.ndarray]:
        """(change steps, amplitudes) of this source for steps below ``until``."""
        raise NotImplementedError

    def _window(self, dt: float, until: int) -> tuple[int, int]:
        start = int(round(self._value("start") / dt))
        stop = self._value("stop")
        end = until if stop >= NEVER else min(until, int(round(stop / dt)))
        return start, end


class DCSource(_Source, std.DCSource):
    __doc__ = std.DCSource.__doc__
    translations = build_translations(*[(n, n) for n in std.DCSource.default_parameters])

    def lower(self, dt, until, rng):
        start, stop = self._window(dt, 1 << 62)
        if stop <= start:
            return np.zeros(0, np.int64), np.zeros(0)
        steps = [start] if stop >= 1 << 62 else [start, stop]
        amps = [float(self._value("amplitude"))] + ([] if len(steps) == 1 else [0.0])
        return np.array(steps), np.array(amps)


class StepCurrentSource(_Source, std.StepCurrentSource):
    __doc__ = std.StepCurrentSource.__doc__
    translations = build_translations(*[(n, n) for n in std.StepCurrentSource.default_parameters])

    def __init__(self, **parameters):
        super().__init__(**parameters)
        self.check()

    def check(self):
        times = np.asarray(self._value("times"), dtype=np.float64).reshape(-1)
        amps = np.asarray(self._value("amplitudes"), dtype=np.float64).reshape(-1)
        if len(times) != len(amps):
            raise PyNNError(f"StepCurrentSource: {len(times)} times but {len(amps)} amplitudes", fix="give one "
                            "amplitude per time")
        if len(times) and times.min() < 0:
            raise PyNNError("StepCurrentSource: a negative time", fix="give times in ms from 0")
        if len(times) > 1 and (np.diff(times) <= 0).any():
            raise PyNNError("StepCurrentSource: the times are not increasing", fix="sort them, each once")
        # on the grid, as every simulator takes them: the nearest step, the later amplitude where two meet
        steps = np.round(times / simulator.state.dt).astype(np.int64)
        last = np.append(steps[1:] != steps[:-1], True)
        self.parameter_space.update(times=Sequence(steps[last] * simulator.state.dt), amplitudes=Sequence(amps[last]))

    def lower(self, dt, until, rng):
        times = np.asarray(self._value("times"), dtype=np.float64).reshape(-1)  # on the grid already (check)
        return np.round(times / dt).astype(np.int64), np.asarray(self._value("amplitudes"), dtype=np.float64)


class ACSource(_Source, std.ACSource):
    __doc__ = std.ACSource.__doc__
    translations = build_translations(*[(n, n) for n in std.ACSource.default_parameters])

    def lower(self, dt, until, rng):
        start, stop = self._window(dt, until)
        t = np.arange(start, max(start, stop))
        amp, offset, f, phase = (float(self._value(k)) for k in ("amplitude", "offset", "frequency", "phase"))
        values = offset + amp * np.sin(2 * np.pi * f * (t - start) * dt / 1000.0 + np.deg2rad(phase))
        return np.append(t, stop), np.append(values, 0.0)


class NoisyCurrentSource(_Source, std.NoisyCurrentSource):
    __doc__ = std.NoisyCurrentSource.__doc__
    translations = build_translations(*[(n, n) for n in std.NoisyCurrentSource.default_parameters])

    def check(self):
        dt, every = simulator.state.dt, self._value("dt")
        k = every / dt
        if not k >= 1 - 1e-9 or abs(k - round(k)) > 1e-9:
            raise PyNNError(f"NoisyCurrentSource: dt {every:g} ms is not a whole number of steps of {dt:g} ms",
                            fix=f"give dt a multiple of the timestep, {dt:g} ms or more")

    def __init__(self, **parameters):
        super().__init__(**parameters)
        self.check()

    def lower(self, dt, until, rng):
        start, stop = self._window(dt, until)
        every = int(round(self._value("dt") / dt))
        t = np.arange(start, max(start, stop), every)
        values = self._value("mean") + self._value("stdev") * rng.standard_normal(len(t))
        return np.append(t, stop), np.append(values, 0.0)


SOURCES = {c.__name__: c for c in (DCSource, StepCurrentSource, ACSource, NoisyCurrentSource)}
