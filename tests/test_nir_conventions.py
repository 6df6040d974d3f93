"""The NIR conventions one by one, against hand calculations from NIR's equations and each framework's
step rule (nir_io/conventions.py's docstring states both).

NIR (time in s): CubaLIF ``tau_syn dI/dt = -I + w_in S``, ``tau_mem dv/dt = (v_leak - v) + r I``;
LIF ``tau dv/dt = (v_leak - v) + r S``; IF ``dv/dt = r S``. Under ``dirac`` a spike of weight W is an
impulse: I jumps by ``W w_in / tau_syn``, a LIF's v by ``W r / tau``, an IF's by ``W r``. Under
``per-step`` (snnTorch, Norse) it is a pulse of height 1 over one step, integrated by forward Euler: a
decay of ``1 - dt / tau`` per step and a jump of ``dt / tau`` times the input.

The IR's current-based step (DESIGN.md): a weight w adds ``w init`` to the current, which then decays by
``exp(-dt / tau_syn)``; a DeltaLIF weight moves v by w; v relaxes to ``v_rest + R I`` by ``exp(-dt / tau_m)``.
"""

import math

import numpy as np
import pytest

from nir_io.conventions import (IF_TAU_MS, NIRError, cubalif_to_lif, delta_to_lif, if_to_delta, isclose,
                                lif_to_cubalif, lif_to_delta, uniform)
from snn_graph import LIF, DeltaLIF

DT_MS = 1.0


def arrays(**values):
    return {k: np.array([v], dtype=np.float64) for k, v in values.items()}


def cubalif(**change):
    return arrays(**{"tau_syn": 5e-3, "tau_mem": 20e-3, "r": 2.0, "v_leak": -1.0, "v_threshold": 1.5,
                     "v_reset": -0.5, "w_in": 3.0, **change})


def exp_init(tau_ms, dt_ms=DT_MS):
    """The IR receptor's per-step decay and init, written out (DESIGN.md's closed form)."""
    decay = math.exp(-dt_ms / tau_ms)
    return decay, tau_ms / dt_ms * (1.0 - decay)


# --------------------------------------------------------------------------- import: CubaLIF -> LIF

def test_a_dirac_cubalif_keeps_its_time_constants_and_jumps_by_w_in_over_tau_syn():
    params, w, bias = cubalif_to_lif(cubalif(), DT_MS, "dirac", "n", "f.nir")
    assert {k: float(v[0]) for k, v in params.items()} == dict(
        tau_m=20.0, cm=10.0,  # cm = tau_m / r: 20 ms / 2 MOhm
        v_rest=-1.0, v_reset=-0.5, v_thresh=1.5, tau_refrac=0.0, tau_syn_E=5.0, tau_syn_I=5.0)
    assert float(w[0]) == pytest.approx(3.0 / 5e-3, rel=1e-15)  # W w_in / tau_syn per unit weight: 600
    # a spike every step of weight ``bias`` holds the current at NIR's steady w_in b (for b = 1)
    decay, init = exp_init(5.0)
    assert float(bias[0]) * init / (1.0 - decay) == pytest.approx(3.0, rel=1e-12)
    assert float(bias[0]) == pytest.approx(0.6, rel=1e-12)  # w_in dt / tau_syn: 3 x 1 ms / 5 ms


def test_a_per_step_cubalif_decays_by_forward_eulers_factor_and_its_first_step_is_the_frameworks():
    params, w, bias = cubalif_to_lif(cubalif(), DT_MS, "per-step", "n", "f.nir")
    tau_syn, tau_m = float(params["tau_syn_E"][0]), float(params["tau_m"][0])
    assert math.exp(-DT_MS / tau_syn) == pytest.approx(1 - 1e-3 / 5e-3, rel=1e-14)  # 0.8
    assert math.exp(-DT_MS / tau_m) == pytest.approx(1 - 1e-3 / 20e-3, rel=1e-14)  # 0.95
    assert float(params["tau_syn_I"][0]) == tau_syn
    assert float(params["cm"][0]) == pytest.approx(tau_m / 2.0, rel=1e-15)
    # the framework's current after one unit pulse: dt / tau_syn w_in = 0.2 x 3; ours: w init
    _, init = exp_init(tau_syn)
    assert float(w[0]) * init == pytest.approx(0.6, rel=1e-12)
    assert float(bias[0]) == float(w[0])  # the framework adds b to the current as it adds W x


def test_a_per_step_time_constant_of_one_step_or_less_is_refused_and_just_above_is_taken():
    for tau in (1e-3, 0.5e-3):
        for field in ("tau_syn", "tau_mem"):
            with pytest.raises(NIRError) as e:
                cubalif_to_lif(cubalif(**{field: tau}), DT_MS, "per-step", "layer1", "f.nir")
            assert e.value.what == (f"node 'layer1': {field} {tau:g} s is not longer than the step 0.001 s: "
                                    f"forward Euler's decay 1 - dt/tau would be <= 0")
            assert e.value.fix == "pass a smaller --nir-dt, or --nir-spike dirac"
            assert e.value.where.file == "f.nir"
    params, _, _ = cubalif_to_lif(cubalif(tau_syn=1.001e-3), DT_MS, "per-step", "n", "f.nir")
    assert math.exp(-DT_MS / float(params["tau_syn_E"][0])) == pytest.approx(1 - 1 / 1.001, rel=1e-9)
    # under dirac the same time constants are kept as they are
    params, _, _ = cubalif_to_lif(cubalif(tau_syn=1e-3), DT_MS, "dirac", "n", "f.nir")
    assert float(params["tau_syn_E"][0]) == 1.0


@pytest.mark.parametrize("convert, p, kind", [
    (cubalif_to_lif, cubalif(r=0.0), "CubaLIF"),
    (lif_to_delta, arrays(tau=10e-3, r=0.0, v_leak=0.0, v_threshold=1.0, v_reset=0.0), "LIF"),
    (if_to_delta, arrays(r=0.0, v_threshold=1.0, v_reset=0.0), "IF")])
def test_a_resistance_of_zero_is_refused_for_each_neuron_type(convert, p, kind):
    for spike in ("dirac", "per-step"):
        with pytest.raises(NIRError) as e:
            convert(p, DT_MS, spike, "layer2", "g.nir")
        assert e.value.what == f"node 'layer2': {kind} r must be > 0, got 0"
        assert e.value.fix == "a neuron with r <= 0 ignores its input"
        assert e.value.where.file == "g.nir"
    p = {**p, "r": np.array([1e-9])}  # just above: taken
    convert(p, DT_MS, "dirac", "layer2", "g.nir")


def test_a_cubalif_with_different_neurons_converts_each_neuron():
    p = cubalif(tau_syn=5e-3, w_in=3.0)
    p["w_in"] = np.array([3.0, 6.0])
    p["r"] = np.array([2.0, 4.0])
    p = {k: np.broadcast_to(v, (2,)).astype(np.float64) for k, v in p.items()}
    params, w, bias = cubalif_to_lif(p, DT_MS, "dirac", "n", "f.nir")
    assert w.tolist() == pytest.approx([600.0, 1200.0], rel=1e-15)
    assert bias.tolist() == pytest.approx([0.6, 1.2], rel=1e-12)
    assert params["cm"].tolist() == [10.0, 5.0]


# --------------------------------------------------------------------------- import: LIF and IF -> DeltaLIF

def lif(**change):
    return arrays(**{"tau": 10e-3, "r": 4.0, "v_leak": -2.0, "v_threshold": 1.0, "v_reset": -3.0, **change})


def test_a_dirac_lif_jumps_by_r_over_tau_and_its_bias_holds_v_at_v_leak_plus_r_b():
    params, w, bias = lif_to_delta(lif(), DT_MS, "dirac", "n", "f.nir")
    assert {k: float(v[0]) for k, v in params.items()} == dict(
        tau_m=10.0, cm=2.5, v_rest=-2.0, v_reset=-3.0, v_thresh=1.0, tau_refrac=0.0)
    assert float(w[0]) == pytest.approx(4.0 / 10e-3, rel=1e-15)  # 400
    # a jump j every step holds v at v_leak + j / (1 - exp(-dt / tau)); NIR's constant b holds it at v_leak + r b
    assert float(bias[0]) / (1 - math.exp(-0.1)) == pytest.approx(4.0, rel=1e-12)


def test_a_per_step_lif_decays_by_forward_eulers_factor_and_jumps_by_r_dt_over_tau():
    params, w, bias = lif_to_delta(lif(), DT_MS, "per-step", "n", "f.nir")
    assert math.exp(-DT_MS / float(params["tau_m"][0])) == pytest.approx(0.9, rel=1e-14)
    assert float(w[0]) == pytest.approx(4.0 * 1e-3 / 10e-3, rel=1e-14)  # 0.4
    assert float(bias[0]) == pytest.approx(0.4, rel=1e-12)  # (1 - 0.9) r
    with pytest.raises(NIRError, match="tau 0.001 s is not longer than the step"):
        lif_to_delta(lif(tau=1e-3), DT_MS, "per-step", "n", "f.nir")


def test_an_if_gets_the_long_membrane_time_constant_and_jumps_by_r_or_r_dt():
    p = arrays(r=2.0, v_threshold=1.0, v_reset=-0.25)
    params, w, bias = if_to_delta(p, DT_MS, "dirac", "n", "f.nir")
    assert {k: float(v[0]) for k, v in params.items()} == dict(
        tau_m=IF_TAU_MS, cm=1.0, v_rest=0.0, v_reset=-0.25, v_thresh=1.0, tau_refrac=0.0)
    assert float(w[0]) == 2.0  # dv = W r
    assert float(bias[0]) == pytest.approx(2e-3, rel=1e-15)  # dv/dt = r b over one step of 1e-3 s
    params, w, bias = if_to_delta(p, 0.5, "per-step", "n", "f.nir", if_tau_ms=500.0)
    assert float(params["tau_m"][0]) == 500.0
    assert float(w[0]) == pytest.approx(2.0 * 0.5e-3, rel=1e-15)
    assert float(bias[0]) == pytest.approx(1e-3, rel=1e-15)
    assert p["r"].tolist() == [2.0]  # the file's own array is not changed


# --------------------------------------------------------------------------- export

EXPORT = dict(cm=0.5, tau_m=20.0, tau_refrac=0.0, v_rest=-65.0, v_reset=-65.0, v_thresh=-50.0)


def test_the_exact_profile_writes_a_lif_as_a_cubalif_with_its_constant_current_in_v_leak():
    model = LIF(**{**EXPORT, "v_reset": -70.0, "tau_refrac": 2.0}, tau_syn_E=5.0, tau_syn_I=5.0, i_offset=0.1)
    p, factor = lif_to_cubalif("pop", model, DT_MS, "exact")
    assert p == pytest.approx(dict(tau_syn=5e-3, tau_mem=20e-3, r=40.0, v_leak=-65.0 + 40.0 * 0.1,
                                   v_threshold=-50.0, v_reset=-70.0, w_in=5e-3), rel=1e-14)
    assert factor == 1.0


def test_the_norse_profile_steps_like_norses_euler_update():
    """Norse: i += dt / tau_syn (w_in x - i), v += dt / tau_mem (r i - v), dt = our step; its zero is v_rest."""
    model = LIF(**EXPORT, tau_syn_E=5.0, tau_syn_I=5.0)
    p, factor = lif_to_cubalif("pop", model, DT_MS, "norse")
    decay, init = exp_init(5.0)
    assert 1 - 1e-3 / p["tau_syn"] == pytest.approx(decay, rel=1e-14)
    assert 1 - 1e-3 / p["tau_mem"] == pytest.approx(math.exp(-1 / 20.0), rel=1e-14)
    assert (p["r"], p["v_leak"], p["v_reset"], p["w_in"]) == (40.0, 0.0, 0.0, 1.0)
    assert p["v_threshold"] == 15.0
    # one spike of IR weight 1: our current jumps by init, Norse's by dt / tau_syn times the NIR weight
    assert 1e-3 / p["tau_syn"] * factor == pytest.approx(init, rel=1e-12)


def test_the_snntorch_profile_uses_snntorchs_step_and_its_unit_r_and_w_in():
    """snnTorch hard-codes dt = 1e-4 s and reads alpha = 1 - dt / tau_syn, beta = 1 - dt / tau_mem; r and w_in
    are written as tau / dt, so that r dt / tau = 1."""
    model = LIF(**EXPORT, tau_syn_E=5.0, tau_syn_I=5.0)
    p, factor = lif_to_cubalif("pop", model, DT_MS, "snntorch")
    decay, init = exp_init(5.0)
    beta = math.exp(-1 / 20.0)
    assert 1 - 1e-4 / p["tau_syn"] == pytest.approx(decay, rel=1e-12)
    assert 1 - 1e-4 / p["tau_mem"] == pytest.approx(beta, rel=1e-12)
    assert p["r"] * 1e-4 / p["tau_mem"] == pytest.approx(1.0, rel=1e-14)
    assert p["w_in"] * 1e-4 / p["tau_syn"] == pytest.approx(1.0, rel=1e-14)
    assert (p["v_leak"], p["v_reset"], p["v_threshold"]) == (0.0, 0.0, 15.0)
    # snnTorch's membrane takes the current as it is; ours takes (1 - beta) R of it
    assert factor == pytest.approx(init * (1 - beta) * 40.0, rel=1e-14)


def test_a_delta_lif_is_written_per_profile_with_its_jump_in_the_weight():
    model = DeltaLIF(**EXPORT, i_offset=0.2)
    p, factor = delta_to_lif("pop", model, DT_MS, "exact")
    assert p == pytest.approx(dict(tau=20e-3, r=40.0, v_leak=-65.0 + 8.0, v_threshold=-50.0, v_reset=-65.0),
                              rel=1e-14)
    assert factor == pytest.approx(20e-3 / 40.0, rel=1e-14)  # NIR's dirac jump W r / tau is our w
    plain = DeltaLIF(**EXPORT)
    beta = math.exp(-1 / 20.0)
    p, factor = delta_to_lif("pop", plain, DT_MS, "norse")  # v += dt / tau (W x - v): r is ignored
    assert 1 - 1e-3 / p["tau"] == pytest.approx(beta, rel=1e-14)
    assert (p["r"], p["v_leak"], p["v_reset"], p["v_threshold"]) == (1.0, 0.0, 0.0, 15.0)
    assert 1e-3 / p["tau"] * factor == pytest.approx(1.0, rel=1e-12)
    p, factor = delta_to_lif("pop", plain, DT_MS, "snntorch")
    assert 1 - 1e-4 / p["tau"] == pytest.approx(beta, rel=1e-12)
    assert p["r"] * 1e-4 / p["tau"] == pytest.approx(1.0, rel=1e-14)
    assert (p["v_leak"], p["v_reset"], p["v_threshold"], factor) == (0.0, 0.0, 15.0, 1.0)


# --------------------------------------------------------------------------- one value per population

def test_uniform_takes_one_value_within_a_millionth_and_refuses_the_rest():
    assert uniform(np.array([2.0, 2.0, 2.0]), "tau", "n", "f.nir") == 2.0
    assert uniform(np.array([[1.0], [1.0 + 9e-7]]), "tau", "n", "f.nir") == 1.0  # the first, within 1e-6
    assert uniform(np.zeros(3), "v_leak", "n", "f.nir") == 0.0
    assert uniform(np.array([1e6, 1e6 + 1.0]), "tau", "n", "f.nir") == 1e6  # exactly a millionth apart: taken
    with pytest.raises(NIRError, match=r"tau differs across its neurons \(2 values, 1\.\.1\)"):
        uniform(np.array([1.0, 1.0 + 2e-6]), "tau", "n", "f.nir")  # two millionths apart
    with pytest.raises(NIRError) as e:
        uniform(np.array([1.0, 1.0 + 2e-6, 3.0]), "tau", "conv1", "f.nir")
    assert e.value.what == ("node 'conv1': tau differs across its neurons (3 values, 1..3); an IR population holds "
                            "one value")
    assert e.value.fix == "give every neuron of a layer the same value, or split the layer into several nodes"
    assert e.value.where.file == "f.nir"
    with pytest.raises(NIRError) as e:
        uniform(np.array([]), "r", "conv1", "f.nir")
    assert (e.value.what, e.value.fix) == ("node 'conv1': r is empty", "give the node at least one neuron")
    for bad in ([1.0, np.nan], [np.inf, np.inf]):
        with pytest.raises(NIRError) as e:
            uniform(np.array(bad), "r", "conv1", "f.nir")
        assert (e.value.what, e.value.fix) == ("node 'conv1': r is not finite", "check the exporting framework's "
                                                                                  "values")
    with pytest.raises(NIRError, match="differs"):
        uniform(np.array([0.0, 1e-9]), "v_leak", "n", "f.nir")  # around zero no relative slack


def test_isclose_is_relative_to_a_millionth_of_a_millionth():
    assert isclose(1.0, 1.0 + 5e-13) and not isclose(1.0, 1.0 + 5e-12)
    assert isclose(0.0, 0.0) and not isclose(0.0, 1e-200)


@pytest.mark.parametrize("profile, who", [("norse", "Norse"), ("snntorch", "snnTorch")])
def test_a_per_step_profile_lists_everything_its_framework_cannot_hold_and_how_to_write_it(profile, who):
    model = LIF(cm=0.5, tau_m=20.0, tau_refrac=1.5, v_rest=-65.0, v_reset=-70.0, v_thresh=-50.0, i_offset=0.1,
                tau_syn_E=5.0, tau_syn_I=6.0)
    with pytest.raises(NIRError) as e:
        lif_to_cubalif("pop", model, DT_MS, profile)
    assert e.value.what == (f"population 'pop' cannot be written for {who}: v_reset (-70) != v_rest (-65); {who} "
                            f"resets to its zero; i_offset 0.1 != 0; {who} has no constant current; tau_refrac 1.5 "
                            f"ms is 2 step(s); {who} has no refractory period; tau_syn_E != tau_syn_I; {who} has one "
                            f"synaptic time constant")
    assert e.value.fix == ("set tau_refrac: 0, v_reset = v_rest, i_offset: 0 and one tau_syn, or use --nir-profile "
                           "exact")
    with pytest.raises(NIRError) as e:
        delta_to_lif("pop", DeltaLIF(**{**EXPORT, "tau_refrac": 1.0}), DT_MS, profile)
    assert e.value.what == (f"population 'pop' cannot be written for {who}: tau_refrac 1 ms is 1 step(s); {who} has "
                            f"no refractory period")
