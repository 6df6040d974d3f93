"""The conformance suite: its cases exercise what they say, it passes exact targets and fails a
target that computes differently."""

import math

import numpy as np
import pytest

from snn_graph.errors import GraphError

from backends import TARGETS, compile
from backends.conformance import CASES
from backends.lava import lava_python
from snn_compile.cli import main


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_every_case_drives_every_population(case):
    graph, events, duration = case.build()
    rec = compile(graph, "reference").run(events, duration)
    silent = [p for p, n in rec.counts().items() if n == 0]
    assert not silent, f"{case.name}: populations that never spike compare nothing: {silent}"


def test_tde_latch_case_spikes_only_when_facilitation_arrives_first_or_with_the_trigger():
    graph, events, duration = next(c for c in CASES if c.name == "tde_latch").build()
    rec = compile(graph, "reference").run(events, duration)
    # neuron k: trigger sent k - 6 steps after facilitation, arriving one step later (delay 2 vs 1)
    per_neuron = np.bincount(rec.spikes["tde"][1], minlength=19)
    assert per_neuron[:5].sum() == 0  # the trigger arrives first: no spike
    assert (per_neuron[5:] > 0).all()  # with or after the facilitation: spikes, fewer for long intervals
    assert per_neuron[-1] < per_neuron[6]


#: the targets the registry says are exact (backends/__init__.py), but the reference itself
EXACT = [t.name for t in TARGETS.values() if t.exact and t.name != "reference"]


def test_the_registry_names_the_exact_targets():
    assert EXACT == ["torch", "norse", "brian2", "lava"]


@pytest.mark.parametrize("target", EXACT)
def test_exact_targets_conform(target, capsys):
    if target == "lava" and lava_python() is None:
        pytest.skip("no .venv-lava: run make lava-env where a Python 3.10 is installed")
    assert main(["--conformance", target]) == 0
    assert f"11 of 11 cases pass: {target} conforms" in capsys.readouterr().out


def test_a_target_that_computes_otherwise_fails(capsys):
    """The board's arithmetic moves spikes on three of the graphs (docs/spinnaker.md says why) and
    leaves the refractory bursts and the delta jumps exact; it has no Izhikevich (refused, and so the
    graph of neurons starting apart, which has Izhikevich cells); nor conductances, injected currents or alpha synapses (refused)."""
    assert main(["--conformance", "reference:fixed"]) == 1
    out = capsys.readouterr().out
    verdicts = {line.split()[0]: line.split()[3] if "refused" in line.split() else line.split()[4]
                for line in out.splitlines()[2:-1]}
    assert verdicts == {"every_connector": "FAIL", "tde_latch": "FAIL", "bursts_refractory": "pass",
                        "flush_delays": "FAIL", "delta_channels_sparse": "pass",
                        "izhikevich_regimes": "refused", "initial_state": "refused", "conductances": "refused", "injected_currents": "refused",
                        "alpha_synapses": "refused", "exact_threshold": "refused"}, out
    assert "2 of 11 cases pass" in out and "conforms" not in out


def test_a_refused_graph_counts_as_a_failure(capsys, monkeypatch):
    from backends import conformance
    from snn_graph.errors import GraphError

    real = conformance.compile

    def refusing(graph, target, **options):
        if target == "torch" and any(p.model.kind == "DeltaLIF" for p in graph.populations.values()):
            raise GraphError("no DeltaLIF here", fix="none")
        return real(graph, target, **options)

    monkeypatch.setattr(conformance, "compile", refusing)
    assert main(["--conformance", "torch"]) == 1
    out = capsys.readouterr().out
    assert "refused" in out and "9 of 11 cases pass" in out and "conforms" not in out


def test_one_moved_spike_in_any_population_fails_its_case(capsys, monkeypatch):
    """A target that is the reference but for one spike of one population per case: in even cases one spike
    one step late, in odd cases one spike on the next neuron, always in the last population that spikes
    (so the sources and the first layers agree). Every case must fail, with a cosine that says how close."""
    from dataclasses import replace

    from backends import conformance

    real = conformance.compile
    seen = []

    class OneSpikeOff:
        def __init__(self, graph):
            self.graph, self.case = graph, len(seen)
            seen.append(graph.name)

        def run(self, events, duration):
            rec = real(self.graph, "reference").run(events, duration)
            name = [p for p, (t, _) in rec.spikes.items() if len(t)][-1]
            t, i = (a.copy() for a in rec.spikes[name])
            k = len(t) // 2
            if self.case % 2 == 0:
                t[k] += 1  # that spike, one step late
            else:
                i[k] = (i[k] + 1) % self.graph.populations[name].size
            return replace(rec, spikes={**rec.spikes, name: (t, i)})

    monkeypatch.setattr(conformance, "compile",
                        lambda graph, target, **o: OneSpikeOff(graph) if target == "torch" else real(graph, target, **o))
    assert main(["--conformance", "torch"]) == 1
    out = capsys.readouterr().out
    rows = out.splitlines()[2:-1]
    assert len(rows) == len(seen) == 11
    assert all(" FAIL cos " in r for r in rows), out
    assert sum(float(r.split(" FAIL cos ")[1].split()[0]) > 0.99 for r in rows) >= 5, out  # one spike of many
    assert out.splitlines()[-1] == "0 of 11 cases pass", out


@pytest.mark.parametrize("kernel", ["engine", "cpu", "torch"])
def test_every_torch_kernel_conforms(kernel):
    """The conformance cases through each torch path, not only the default one (the fused window kernel
    and the tensor cells are exact paths too, and otherwise only pinball-scale tests would run them).
    Injected currents run on the tensor path only, alpha synapses off the compiled engine: the kernels
    refuse them by name (auto picks the tensor path for them)."""
    pytest.importorskip("numba")
    for case in CASES:
        graph, events, duration = case.build()
        want = compile(graph, "reference").run(events, duration)
        if graph.currents and kernel != "torch":
            with pytest.raises(GraphError, match="injected currents run on the tensor path"):
                compile(graph, "torch", kernel=kernel)
            assert compile(graph, "torch").kernel == "torch"
            continue
        if kernel == "engine" and any(p.model.kind == "AlphaLIF" for p in graph.populations.values()):
            with pytest.raises(GraphError, match="'AlphaLIF' has no branch in the compiled engine"):
                compile(graph, "torch", kernel=kernel)  # its six synapse values do not fit the engine's slots
            assert compile(graph, "torch").kernel == "torch"
            continue
        got = compile(graph, "torch", kernel=kernel).run(events, duration)
        for pop in want.spikes:
            assert np.array_equal(want.times(pop), got.times(pop)), (case.name, pop)
            assert np.array_equal(want.indices(pop), got.indices(pop)), (case.name, pop)


@pytest.mark.parametrize("target", ["torch", "norse", "brian2"])
def test_recorded_membranes_are_the_references_bit_for_bit(target):
    """Every case's v after every step, recorded by the target, is the reference's; split into two packages
    (step, step) it is the same as one run (checked on the cases whose state goes beyond v and the currents:
    split runs of the others are the conformance of step() itself, tests/test_torch.py, tests/test_brian2.py)."""
    for case in CASES:
        graph, events, duration = case.build()
        names = [n for n, p in graph.populations.items() if not p.is_source]
        ref = compile(graph, "reference", record_v=names).run(events, duration)
        prog = compile(graph, target, record_v=names)
        whole = prog.run(events, duration)
        for n in names:
            assert whole.v[n].shape == (round(duration / graph.dt), graph.populations[n].size)
            assert np.array_equal(whole.v[n], ref.v[n]), (case.name, n)
        if case.name not in ("tde_latch", "izhikevich_regimes", "injected_currents", "alpha_synapses"):
            continue
        half = duration // 2
        prog.reset()
        early = {k: e[e["t"] < half * 1000] for k, e in events.items()} if isinstance(events, dict) else \
            events[events["t"] < half * 1000]
        late = {k: e[e["t"] >= half * 1000] for k, e in events.items()} if isinstance(events, dict) else \
            events[events["t"] >= half * 1000]
        parts = [prog.step(early, half), prog.step(late, duration - half)]
        for n in names:
            assert np.array_equal(np.concatenate([p.v[n] for p in parts]), ref.v[n]), (case.name, n)


def _hand_threshold_steps(n_steps: int, v0: float, dt=1.0, tau_m=1.0, cm=0.25, v_rest=-60.0, v_reset=-70.0,
                          v_thresh=-50.0, tau_refrac=2.0, i_offset=2.5, real=float) -> list:
    """DESIGN.md's LIF step for one neuron without input, in plain arithmetic of ``real`` (Python's float,
    or np.float32): alpha = I R + v_rest, v <- alpha - exp(-dt/tau_m) (alpha - v) outside the refractory
    period, a spike where v >= v_thresh, reset and ceil(tau_refrac / dt) refractory steps."""
    alpha = real(real(i_offset) * real(tau_m / cm) + real(v_rest))
    e, thr, reset = real(math.exp(-dt / tau_m)), real(v_thresh), real(v_reset)
    v, refract, out = real(v0), 0, []
    for step in range(n_steps):
        if refract <= 0:
            v = real(alpha - real(e * real(alpha - v)))
        else:
            refract -= 1
        if v >= thr:
            out.append(step)
            v, refract = reset, math.ceil(tau_refrac / dt)
    return out


#: every exact path and the models it takes: the torch target's three kernels (the fused CPU kernel: LIF and TDE;
#: the tensor path: AlphaLIF too) and the norse target
PATHS = [("torch", {"kernel": "engine"}, ("lif", "tde", "cond", "delta")),
         ("torch", {"kernel": "cpu"}, ("lif", "tde")),
         ("torch", {"kernel": "torch"}, ("lif", "tde", "cond", "delta", "alpha")),
         ("norse", {}, ("lif", "tde", "cond", "delta", "alpha"))]
PATH_IDS = ["engine", "cpu", "torch", "norse"]


@pytest.mark.parametrize("target, options, models", PATHS, ids=PATH_IDS)
def test_membranes_landing_on_the_threshold_fire_on_every_path(target, options, models):
    """The exact_threshold case: every model's spikes are the hand calculation's, which lands v exactly on
    v_thresh again and again, on the reference and on each exact path (:data:`PATHS`), with the models each
    takes. A ``>`` for ``>=`` in any of them leaves these cells silent."""
    from backends.conformance import exact_threshold

    graph, events, duration = exact_threshold(models)
    program = compile(graph, target, **options)
    if options.get("kernel") == "cpu":
        assert all(stage.fused for stage in program.stages if stage.blocks), "the fused kernel steps them"
    want = {0: _hand_threshold_steps(300, -50.0), 1: _hand_threshold_steps(300, -50.0 - 1e-9)}
    assert want[0][:2] == [0, 39] and want[1][0] > 0 and len(want[0]) == len(want[1]) == 8
    ref = compile(graph, "reference").run(events, duration)
    got = program.run(events, duration)
    for m in models:
        steps, idx = ref.spikes[m]
        for k in (0, 1):
            assert steps[idx == k].tolist() == want[k], (m, k)
        assert np.array_equal(got.spikes[m][0], steps) and np.array_equal(got.spikes[m][1], idx), (m, options)
    assert got.same_spikes(ref)


@pytest.mark.parametrize("target, options, models", PATHS, ids=PATH_IDS)
def test_float32_runs_in_float32_on_every_path(target, options, models):
    """dtype float32 is float32 arithmetic on each kernel: on the exact_threshold case it gives the float32
    hand calculation, which differs from float64's (one nanovolt below the threshold is the threshold itself
    in float32, and a membrane converges onto it in fewer steps: every 18 steps, not 39)."""
    import torch

    from backends.conformance import exact_threshold

    graph, events, duration = exact_threshold(models)
    want = _hand_threshold_steps(300, -50.0 - 1e-9, real=np.float32)
    assert want[:3] == [0, 18, 36] and want != _hand_threshold_steps(300, -50.0 - 1e-9)
    program = compile(graph, target, dtype="float32", **options)
    assert program.dtype == torch.float32
    got = program.run(events, duration)
    for m in models:
        steps, idx = got.spikes[m]
        assert steps[idx == 0].tolist() == steps[idx == 1].tolist() == want, (m, options)
    if target == "norse":  # every state tensor of every cell is float32 (the refractory counter an integer)
        state = program.state.cells
        assert {t.dtype for s in state.values() for t in torch.utils._pytree.tree_leaves(s)} == \
            {torch.float32, torch.int64}


def _two_spikes_each(name="tiny", dt=1.0):
    """A source pixel spiking at 2, 10 and 30 ms into two DeltaLIF cells 10 mV under threshold, each spike a
    20 mV jump: by hand, each cell fires once per input spike, 6 spikes in 50 ms (50 steps of 1 ms, 100 of
    0.5 ms), 3 neurons."""
    from snn_graph import AllToAll, DeltaLIF, Graph, Population, Projection, SpikeSource, make_events

    pops = {"px": Population("px", (1, 1), SpikeSource()),
            "cells": Population("cells", (2,), DeltaLIF(cm=1.0, tau_m=20.0, tau_refrac=1.0, v_rest=-60.0,
                                                        v_reset=-60.0, v_thresh=-50.0))}
    graph = Graph(pops, [Projection("px", "cells", AllToAll(), "excitatory", 20.0, 1.0)], dt, name)
    return graph, make_events([0, 0, 0], [0, 0, 0], [2000, 10000, 30000], [1, 1, 1]), 50.0


def test_the_conformance_table_line_for_line_with_each_verdict(monkeypatch):
    """The command's table for three one-graph cases on a stand-in target: one that is the reference (at dt 0.5:
    100 steps), one that
    drops one spike of six (counts per neuron [3] and [3, 3] against [3] and [3, 2]: cosine 24 / (27 x 22)^0.5 =
    0.985 by hand), one that refuses. The spike column counts the cells' spikes, not the source's."""
    import re

    from backends import conformance

    real = conformance.compile

    class StandIn:
        def __init__(self, graph):
            self.graph = graph

        def run(self, events, duration):
            rec = real(self.graph, "reference").run(events, duration)
            if self.graph.name == "drops":
                t, i = rec.spikes["cells"]
                return type(rec)(**{**rec.__dict__, "spikes": {**rec.spikes, "cells": (t[1:], i[1:])}})
            return rec

    def target(graph, name, **options):
        if name != "torch":
            return real(graph, name, **options)
        if graph.name == "refuses":
            raise GraphError("no DeltaLIF on this target", fix="none")
        return StandIn(graph)

    monkeypatch.setattr(conformance, "compile", target)
    cases = tuple(conformance.Case(n, f"what {n} is", lambda n=n, dt=dt: _two_spikes_each(n, dt))
                  for n, dt in (("same", 0.5), ("drops", 1.0), ("refuses", 1.0)))
    out = []
    assert conformance.run_conformance("torch", out.append, cases) == 1
    assert out[0] == "conformance of torch against the reference (3 canonical graphs)"
    assert out[1] == "case                     neurons  steps   spikes  result          time  what"
    assert re.fullmatch(r"same                           3    100        6  pass        +\d+\.\d\ds  what same is",
                        out[2]), out[2]
    assert re.fullmatch(r"drops                          3     50        6  FAIL cos 0\.985 +\d+\.\d\ds  what drops is",
                        out[3]), out[3]
    assert out[4] == ("refuses" + " " * 17 + "       3     50" + " " * 11 + "refused" + " " * 15
                      + "no DeltaLIF on this target")
    assert out[5:] == ["1 of 3 cases pass"]
    out = []
    assert conformance.run_conformance("torch", out.append, cases[:1]) == 0
    assert out[-1] == "1 of 1 cases pass: torch conforms"


def test_the_spinnaker_target_is_refused_with_where_its_conformance_is_checked():
    from backends import conformance

    with pytest.raises(GraphError) as e:
        conformance.run_conformance("spinnaker", print)
    assert (e.value.what, e.value.fix) == (
        "the spinnaker target executes only on a board; here its conformance is structural",
        "run tests/test_spinnaker.py, or --target spinnaker --map")
