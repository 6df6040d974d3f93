import re
from pathlib import Path

import pytest

from pinball_model import PINBALL_YAML, build_pinball, load_pinball
from snn_graph import ConnectorError, GraphError, dumps, load, loads
from snn_graph.errors import Location

GOOD = """\
format: snn-graph/1
name: small
dt: 1.0
populations:
  input:
    shape: [8, 8]
    model: SpikeSource
  layer:
    shape: [4, 4]
    model: LIF
    params:
      tau_m: 10.0
      cm: 0.25
  tde:
    shape: [4, 3]
    model: TDE
projections:
  - pre: input
    post: layer
    receptor: excitatory
    connector: {type: SumPool2d, size: 2}
    weight: 0.5
    delay: 1.0
  - pre: layer
    post: tde
    receptor: facilitation
    connector: {type: Neighbour, dx: 0, dy: 0}
    weight: 0.2
    delay: 2.0
"""


def line_of(text, needle):
    return next(i for i, l in enumerate(text.splitlines(), 1) if needle in l)


def error_for(tmp_path, text):
    f = tmp_path / "net.yaml"
    f.write_text(text)
    with pytest.raises(GraphError) as e:
        load(f)
    return str(e.value), str(f)


def test_good_file_loads():
    g = loads(GOOD, "small.yaml")
    assert g.n_neurons == 64 + 16 + 12
    assert g.layer_order() == ["input", "layer", "tde"]


def test_pinball_yaml_equals_the_builder_and_round_trips():
    g = load_pinball()
    assert g == build_pinball()
    text = dumps(g)
    again = loads(text)
    assert again == g
    assert dumps(again) == text


@pytest.mark.parametrize("change, needle, message", [
    # unknown top-level key
    (lambda t: t.replace("dt: 1.0", "dt: 1.0\nneurons: 3"), "neurons: 3", "unknown top-level key 'neurons'"),
    # unknown model key, pointing at the key's own line
    (lambda t: t.replace("tau_m: 10.0", "tau_mem: 10.0"), "tau_mem", "unknown LIF parameter 'tau_mem'"),
    # unknown model
    (lambda t: t.replace("model: TDE", "model: HH_cond_exp"), "model: HH_cond_exp", "unknown model 'HH_cond_exp'"),
    # unknown population in a projection
    (lambda t: t.replace("post: layer", "post: layr"), "post: layr", "unknown post population 'layr'"),
    # a connector whose shapes do not fit: 2x2 blocks do not tile a 7-wide input
    (lambda t: t.replace("shape: [8, 8]", "shape: [8, 7]"), "type: SumPool2d", "do not tile"),
    # negative and zero delays, a delay that is not a whole number of steps
    (lambda t: t.replace("delay: 2.0", "delay: -1.0"), "delay: -1.0", "not positive"),
    (lambda t: t.replace("delay: 2.0", "delay: 0"), "delay: 0", "not positive"),
    (lambda t: t.replace("delay: 2.0", "delay: 1.5"), "delay: 1.5", "not a whole number of steps"),
    # a receptor the model does not have
    (lambda t: t.replace("receptor: excitatory", "receptor: trigger"), "receptor: trigger",
     "receptor 'trigger' does not exist on LIF"),
    # a negative weight (weights are magnitudes)
    (lambda t: t.replace("weight: 0.5", "weight: -0.5"), "weight: -0.5", "negative weight"),
    # unknown connector argument
    (lambda t: t.replace("size: 2}", "size: 2, stride: 2}"), "type: SumPool2d", "unknown SumPool2d argument"),
    # a parameter that is not a number: a plain float and an optional one (v_init may be left out)
    (lambda t: t.replace("tau_m: 10.0", "tau_m: fast"), "tau_m: fast", "LIF parameter tau_m must be a finite number"),
    (lambda t: t.replace("tau_m: 10.0", "v_init: low"), "v_init: low", "LIF parameter v_init must be a finite number"),
    (lambda t: t.replace("tau_m: 10.0", "v_init: true"), "v_init: true", "LIF parameter v_init must be a finite number"),
    # the second projection's own line (a list item) for what is missing from it, a flag that is not a flag
    (lambda t: t.replace("  - pre: layer\n    post: tde", "  - post: tde"), "- post: tde", "projection has no pre"),
    (lambda t: t.replace("delay: 2.0", "delay: 2.0\n    recurrent: maybe"), "recurrent: maybe",
     "recurrent must be true or false"),
    # the network's name, its metadata and a population's params of the wrong kind
    (lambda t: t.replace("name: small", "name: [small]"), "name: [small]", "the network's name must be text"),
    (lambda t: t + "metadata: [1, 2]\n", "metadata: [1, 2]", "metadata must be a mapping"),
    (lambda t: t.replace("    params:\n      tau_m: 10.0\n      cm: 0.25", "    params: 10.0"), "params: 10.0",
     "params must be a mapping"),
])
def test_bad_input_names_file_line_what_and_fix(tmp_path, change, needle, message):
    text = change(GOOD)
    msg, fname = error_for(tmp_path, text)
    assert message in msg
    assert msg.startswith(f"{fname}:{line_of(text, needle)}:"), msg
    assert "Fix:" in msg


def test_yaml_syntax_error_names_the_line(tmp_path):
    text = GOOD.replace("    model: SpikeSource", "    model: [SpikeSource")
    msg, fname = error_for(tmp_path, text)
    assert msg.startswith(fname + ":") and "YAML syntax error" in msg
    line = int(re.match(rf"{re.escape(fname)}:(\d+):", msg).group(1))
    assert abs(line - line_of(text, "model: [SpikeSource")) <= 2
    assert "Fix:" in msg


def test_undeclared_cycle_is_refused_and_recurrent_accepted():
    cyc = GOOD + """\
  - pre: layer
    post: layer
    receptor: inhibitory
    connector: {type: LateralInhibition}
    weight: 0.1
"""
    with pytest.raises(GraphError, match="not declared recurrent"):
        loads(cyc, "c.yaml")
    assert len(loads(cyc + "    recurrent: true\n").projections) == 3


def test_population_nothing_reaches_is_refused():
    text = GOOD.replace("projections:", "  orphan: {shape: [2], model: LIF}\nprojections:")
    with pytest.raises(GraphError, match="'orphan' is reached by no input"):
        loads(text)
    biased = text.replace("orphan: {shape: [2], model: LIF}", "orphan: {shape: [2], model: LIF, params: {i_offset: 1.0}}")
    assert "orphan" in loads(biased).populations
    # a population that only a biased one drives can fire too (the biased one's spikes reach it)
    fed = biased.replace("projections:", "  follower: {shape: [2], model: LIF}\nprojections:") + """\
  - pre: orphan
    post: follower
    receptor: excitatory
    connector: {type: OneToOne}
    weight: 1.0
"""
    assert "follower" in loads(fed).populations
    with pytest.raises(GraphError, match="'orphan' is reached by no input"):  # neither can fire
        loads(fed.replace("params: {i_offset: 1.0}", "params: {i_offset: 0.0}"))


def test_duplicate_keys_and_merge_keys(tmp_path):
    msg, _ = error_for(tmp_path, GOOD.replace("      cm: 0.25", "      cm: 0.25\n      cm: 0.5"))
    assert "duplicate key 'cm'" in msg
    # A merge key may be overridden: that is not a duplicate.
    g = load_pinball()
    assert g.populations["segment_map"].model.tau_syn_E == 20.0
    assert g.populations["filter_map"].model.tau_syn_E == 5.0


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(GraphError, match="cannot read network file"):
        load(tmp_path / "nope.yaml")


def test_connector_errors_are_connector_errors():
    with pytest.raises(ConnectorError):
        loads(GOOD.replace("shape: [4, 3]", "shape: [4, 5]"))


def test_pinball_yaml_is_shipped_with_the_package():
    assert PINBALL_YAML.exists() and Path(PINBALL_YAML).suffix == ".yaml"


def test_metadata_round_trips_and_short_lists_stay_inline():
    """A graph's metadata is written and read back as it was; shapes and other short lists of numbers are
    written inline ([8, 8]), as a person writes them."""
    text = GOOD + "metadata:\n  study: pinball\n  window_ms: [5, 10]\n  kernel: [1, 2, 3, 4, 5, 6, 7, 8, 9]\n" \
        "  long: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n"
    g = loads(text)
    assert g.metadata == {"study": "pinball", "window_ms": [5, 10], "kernel": list(range(1, 10)),
                          "long": list(range(1, 11))}
    out = dumps(g)
    assert loads(out).metadata == g.metadata and "shape: [8, 8]" in out and "window_ms: [5, 10]" in out
    # up to nine numbers (a 3 x 3 kernel) on one line; a longer list one item a line
    assert "kernel: [1, 2, 3, 4, 5, 6, 7, 8, 9]\n" in out and "  long:\n  - 1\n  - 2\n" in out


def test_the_model_errors_a_user_meets_say_what_and_how_word_for_word():
    """An unknown model or parameter suggests the nearest name; a name-valued parameter given a number, an
    Izhikevich synaptic time constant of 0, and a reset at the spike threshold are refused with the value
    given and the fix."""
    from snn_graph.models import Izhikevich, make_model

    with pytest.raises(GraphError) as e:
        make_model("LIFF", {})
    assert e.value.what == "unknown model 'LIFF'" and e.value.fix.startswith("did you mean 'LIF'?")
    with pytest.raises(GraphError) as e:
        make_model("LIF", {"tau_n": 5.0})
    assert e.value.what == "unknown LIF parameter 'tau_n'" and e.value.fix.startswith("did you mean 'tau_m'?")
    with pytest.raises(GraphError) as e:
        make_model("SpikeSource", {"polarity": 3})
    assert (e.value.what, e.value.fix) == ("SpikeSource parameter polarity must be a name, got 3",
                                           "write polarity: <name>")
    assert make_model("LIF", {"tau_m": 7}).tau_m == 7.0  # a whole number is a number
    for name in ("tau_syn_E", "tau_syn_I"):
        with pytest.raises(GraphError) as e:
            Izhikevich(**{name: 0.0})
        assert (e.value.what, e.value.fix) == (f"Izhikevich parameter {name} must be > 0, got 0.0",
                                               f"give {name} a positive value")
    with pytest.raises(GraphError) as e:
        Izhikevich(c=30.0)
    assert e.value.what.endswith("fire every step") and e.value.fix == "set c below 30 mV"
    from snn_graph import LIF, SpikeSource

    cases = [(lambda: SpikeSource(polarity="on"), "unknown polarity 'on'",
              "use one of positive, negative, both, channels"),
             (lambda: LIF(tau_m=-1.0), "LIF parameter tau_m must be > 0, got -1.0", "give tau_m a positive value"),
             (lambda: LIF(cm=0.0), "LIF parameter cm must be > 0, got 0.0", "give cm a positive value"),
             (lambda: LIF(tau_refrac=-0.5), "tau_refrac must be >= 0, got -0.5", "use tau_refrac >= 0"),
             (lambda: LIF(v_reset=-50.0, v_thresh=-50.0),
              "v_reset (-50.0) >= v_thresh (-50.0): the neuron would fire every step", "set v_reset below v_thresh")]
    for make, what, fix in cases:
        with pytest.raises(GraphError) as e:
            make()
        assert (e.value.what, e.value.fix) == (what, fix)


CURRENTS = """\
populations:
  cells: {shape: [4], model: LIF}
projections: []
currents:
  - {population: cells, steps: [10, 50], amplitudes: [0.5, 0.0], neurons: [1, 3], name: pulse}
  - {population: cells, steps: [0], amplitudes: [0.25]}
"""


def test_step_currents_load_as_written_and_dump_back():
    """A current's amplitude holds from its step until the next change; neurons left out means all."""
    g = loads(CURRENTS, "net.yaml")
    pulse, dc = g.currents
    assert (pulse.population, pulse.steps.tolist(), pulse.amplitudes.tolist(), pulse.neurons.tolist(), pulse.name) \
        == ("cells", [10, 50], [0.5, 0.0], [1, 3], "pulse")
    assert (dc.steps.tolist(), dc.amplitudes.tolist(), dc.neurons, dc.name) == ([0], [0.25], None, "")
    text = dumps(g)
    assert "currents:\n- name: pulse\n  population: cells\n  steps: [10, 50]\n  amplitudes: [0.5, 0.0]\n" \
           "  neurons: [1, 3]\n- population: cells\n  steps: [0]\n  amplitudes: [0.25]\n" in text


@pytest.mark.parametrize("item, message, fix", [
    ("[cells, 10]", "a current is a mapping with population, steps and amplitudes",
     "write - {population: cells, steps: [10, 50], amplitudes: [0.5, 0.0]}"),
    ("{population: cells, steps: [10]}", "a current is a mapping with population, steps and amplitudes",
     "write - {population: cells"),
    ("{population: cells, steps: [10], amplitudes: [1], when: 3}", "unknown current key 'when'", "known:"),
    ("{population: cells, steps: 10, amplitudes: [1]}", "current steps must be a list of numbers",
     "write steps: [...]"),
    ("{population: cells, steps: [10], amplitudes: [yes]}", "current amplitudes must be a list of numbers",
     "write amplitudes: [...]"),
    ("{population: cells, steps: [10], amplitudes: [1], neurons: [a]}", "current neurons must be a list of numbers",
     "write neurons: [...]"),
    ("{population: cells, steps: [10, 5], amplitudes: [1, 2], name: late}",
     "current 'late': steps must be whole, >= 0 and increasing", "sort the change times"),
])
def test_a_bad_current_is_refused_at_its_own_line(item, message, fix):
    text = CURRENTS + f"  - {item}\n"
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where.file, e.value.where.line) == ("net.yaml", 7)
    assert e.value.what.startswith(message) and fix in e.value.fix, (e.value.what, e.value.fix)


def test_currents_that_are_no_list_are_refused_at_their_key():
    with pytest.raises(GraphError) as e:
        loads(CURRENTS.split("currents:")[0] + "currents: {population: cells}\n", "net.yaml")
    assert (str(e.value.where), e.value.what) == ("net.yaml:4", "'currents' must be a list")


@pytest.mark.parametrize("old, new, what, fix", [
    ("  - pre: layer\n    post: tde\n    receptor: facilitation\n    connector: {type: Neighbour, dx: 0, dy: 0}\n"
     "    weight: 0.2\n    delay: 2.0\n", "  - [layer, tde]\n",
     "a projection must be a mapping with pre, post and connector",
     "write - {pre: a, post: b, connector: {type: OneToOne}}"),
    ("receptor: facilitation", "receptor: [facilitation]", "projection receptor must be a name, got ['facilitation']",
     "write receptor: excitatory"),
    ("    receptor: facilitation", "    name: [f]\n    receptor: facilitation", "projection name must be a name, got "
     "['f']", "write name: my_projection"),
])
def test_a_projection_of_the_wrong_kind_is_refused_with_its_fix(old, new, what, fix):
    text = GOOD.replace(old, new)
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.what, e.value.fix, e.value.where) == (what, fix, Location("net.yaml",
                                                                             line_of(text, new.strip().split("\n")[0])))


def test_a_network_file_that_cannot_be_read_is_named_with_the_fix(tmp_path):
    with pytest.raises(GraphError) as e:
        load(tmp_path / "nope.yaml")
    assert (e.value.what, str(e.value.where), e.value.fix) == (
        "cannot read network file: No such file or directory", str(tmp_path / "nope.yaml"), "check the path")


LAYER = "  layer:\n    shape: [4, 4]\n    model: LIF\n    params:\n      tau_m: 10.0\n      cm: 0.25\n"


@pytest.mark.parametrize("new, line_needle, what, fix", [
    ("  layer: 5\n", "layer: 5", "population 'layer' must be a mapping with shape and model",
     "write {shape: [64, 64], model: LIF, params: {...}}"),
    (LAYER + "    colour: red\n", "colour: red", "unknown population 'layer' key 'colour'", "known: "),
    (LAYER.replace("    model: LIF\n", ""), "  layer:", "population 'layer' has no model", "add model: ..."),
    (LAYER.replace("[4, 4]", "[4, a]"), "[4, a]", "population 'layer': shape must be a list of integers, got [4, 'a']",
     "write shape: [64, 64]"),
    (LAYER.replace("[4, 4]", "[4, 0]"), "[4, 0]", "population 'layer': shape must be 1 to 3 positive integers, got "
     "[4, 0]", "write shape: [64, 64], shape: [8] or shape: [channels, height, width]"),
    # 3e6 cubed is 2.7e19: past int64, so the count must be exact to be refused
    (LAYER.replace("[4, 4]", "[3000000, 3000000, 3000000]"), "[3000000", "population 'layer': shape [3000000, "
     "3000000, 3000000] is 27,000,000,000,000,000,000 neurons, more than the limit", "raise the limit"),
    (LAYER + "    initial: {v: [-65.0, true]}\n", "initial:", "population 'layer': initial must map a state variable "
     "to one number per neuron", "write initial: {v: [-65.0, -64.2, ...]}"),
    (LAYER + "    initial: {v: [-65.0, -64.0]}\n", "initial:", "population 'layer': initial v needs 16 finite values, "
     "got 2", "give one v per neuron"),
    (LAYER + "    initial: {u: [0.0]}\n", "initial:", "population 'layer': no initial state 'u' for LIF",
     "its per-neuron initial state: v"),
])
def test_a_population_of_the_wrong_kind_is_refused_at_its_line_in_its_file(new, line_needle, what, fix):
    text = GOOD.replace(LAYER, new)
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where.file, e.value.where.line) == ("net.yaml", line_of(text, line_needle))
    assert e.value.what.startswith(what), e.value.what
    # the fix word for word, but where it goes on with the suggestion or the limit's own words
    assert e.value.fix == fix if fix not in ("known: ", "raise the limit") else fix in e.value.fix, e.value.fix


def test_the_file_s_own_errors_point_at_its_first_line_or_the_key():
    """A missing section is the whole file's error: its first key's line (after a comment, line 2)."""
    text = "# a network\n" + GOOD.split("projections:")[0]
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (str(e.value.where), e.value.what, e.value.fix) == ("net.yaml:2", "missing 'projections'",
                                                               "add a 'projections:' section")
    with pytest.raises(GraphError) as e:
        loads("# a network\n[a, b]: 1\npopulations: {}\n", "net.yaml")
    assert (str(e.value.where), e.value.what, e.value.fix) == ("net.yaml:2", "a key must be a name, got a list",
                                                               "write key: value")


def test_an_unnamed_projection_s_errors_name_it_by_its_populations():
    text = GOOD.replace("connector: {type: SumPool2d, size: 2}", "connector: {type: OneToOne}")
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert e.value.what.startswith("projection 'input->layer': OneToOne needs equal sizes, got 64 -> 16")


@pytest.mark.parametrize("change, line_needle, what, fix", [
    (lambda t: t.replace("format: snn-graph/1", "format: snn-graph/9"), "format:", "unsupported format 'snn-graph/9'",
     "write format: snn-graph/1"),
    (lambda t: t.replace("  tde:\n", "  5:\n"), "  5:", "a population's name must be a name, got 5",
     "write layer: {shape: [8], model: LIF}"),
    (lambda t: t.replace("dt: 1.0", "dt: -1"), "dt: -1", "dt must be a positive number of ms, got -1", "write dt: 1.0"),
    (lambda t: t.split("projections:")[0] + "projections:\n  first: {pre: input, post: layer}\n", "projections:",
     "'projections' must be a list", "write each projection as '- pre: ...'"),
    (lambda t: "# a list\n- populations\n- projections\n", "- populations",
     "a network file is a mapping with populations and projections", "start the file with 'populations:'"),
    (lambda t: t.split("projections:")[0], "format:", "missing 'projections'", "add a 'projections:' section"),
])
def test_the_file_s_own_keys_are_refused_at_their_line_with_their_fix(change, line_needle, what, fix):
    text = change(GOOD)
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where, e.value.what, e.value.fix) == (Location("net.yaml", line_of(text, line_needle)), what, fix)


@pytest.mark.parametrize("change, line_needle, what, fix", [
    (lambda t: t.replace("format: snn-graph/1\nname: small\n", "name: small\nformat: snn-graph/9\n"), "format:",
     "unsupported format 'snn-graph/9'", "write format: snn-graph/1"),
    (lambda t: t.split("populations:")[0] + "populations: 5\nprojections: []\n", "populations: 5",
     "'populations' must be a non-empty mapping of name -> population", "write populations: {input: {...}}"),
])
def test_a_top_level_key_below_the_first_line_is_refused_at_its_own_line(change, line_needle, what, fix):
    """The file's first line is its mapping's: an error of a key on another line must name that line."""
    text = change(GOOD)
    assert line_of(text, line_needle) > 1
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where, e.value.what, e.value.fix) == (Location("net.yaml", line_of(text, line_needle)), what, fix)


def test_text_without_a_file_is_placed_by_line_alone_in_every_error():
    """``loads`` of text with no file name: the errors the parser finds (a duplicate key) are placed as the
    others are, "line N", with no made-up file name."""
    text = GOOD.replace("      cm: 0.25", "      cm: 0.25\n      cm: 0.5")
    with pytest.raises(GraphError) as e:
        loads(text)
    assert str(e.value).startswith(f"line {line_of(text, 'cm: 0.5')}: duplicate key 'cm'")
    with pytest.raises(GraphError) as e:
        loads(GOOD.replace("dt: 1.0", "dt: -1"))
    assert str(e.value).startswith(f"line {line_of(GOOD, 'dt: 1.0')}: dt must be")


def test_a_yaml_syntax_error_says_how_to_repair_it_and_one_without_a_mark_has_no_line(monkeypatch):
    import yaml

    from snn_graph import yaml_io

    with pytest.raises(GraphError) as e:
        loads(GOOD.replace("    model: SpikeSource", "    model: [SpikeSource"), "net.yaml")
    assert e.value.fix == "check indentation, colons and brackets on this line or the one before"

    def unmarked(self):
        raise yaml.MarkedYAMLError(problem="found something odd")

    monkeypatch.setattr(yaml_io._Loader, "get_single_data", unmarked)
    with pytest.raises(GraphError) as e:
        loads(GOOD, "net.yaml")
    assert (e.value.where, e.value.what) == (Location("net.yaml", None), "YAML syntax error: found something odd")


def test_dt_is_read_and_the_file_is_named_in_the_network_s_own_errors(monkeypatch):
    assert loads(GOOD.replace("dt: 1.0", "dt: 0.5")).dt == 0.5
    monkeypatch.setenv("SNN_COMPILE_MAX_NEURONS", "90")  # each population within it, the network (92) not
    with pytest.raises(GraphError) as e:
        loads(GOOD, "net.yaml")
    assert str(e.value.where) == "net.yaml" and "the network has 92 neurons, more than the limit of 90" in e.value.what


def test_a_yaml_error_without_a_context_still_names_its_line():
    """PyYAML's scanner errors (a second colon on a line) carry a problem mark and no context mark."""
    text = GOOD.replace("    model: LIF", "    model: LIF: fast")
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where, e.value.what) == (Location("net.yaml", line_of(text, "LIF: fast")),
                                             "YAML syntax error: mapping values are not allowed here")


def test_a_projection_s_numbers_default_and_refuse_by_their_own_line():
    """weight and delay default to 1.0 (the format in yaml_io's docstring); text where a number belongs is refused
    at its line."""
    text = GOOD.replace("    weight: 0.5\n    delay: 1.0\n", "")
    first = loads(text).projections[0]
    assert (first.weight, first.delay) == (1.0, 1.0)
    text = GOOD.replace("weight: 0.5", "weight: fast")
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where, e.value.what, e.value.fix) == (
        Location("net.yaml", line_of(text, "weight: fast")),
        "projection 'input->layer': weight must be a finite number, got 'fast'", "write weight: 1.0")
    with pytest.raises(GraphError) as e:
        loads(GOOD.replace("      cm: 0.25", "      cm: 0.25\n      cm: 0.5"), "net.yaml")
    assert (e.value.what, e.value.fix) == ("duplicate key 'cm'", "keep one of them")


def test_dt_of_zero_is_refused_and_a_network_without_a_name_takes_its_file_s():
    with pytest.raises(GraphError) as e:
        loads(GOOD.replace("dt: 1.0", "dt: 0"), "net.yaml")
    assert e.value.what == "dt must be a positive number of ms, got 0"
    assert loads(GOOD.replace("name: small\n", ""), "nets/pinball_v2.yaml").name == "pinball_v2"
    assert loads(GOOD.replace("name: small\n", "")).name == "network"


def test_a_character_yaml_does_not_take_is_refused_at_its_line():
    """PyYAML's reader refuses control characters with an offset into the text and no line; the error names the
    file's line, the character's code point, and how to repair it."""
    text = GOOD.replace("name: small", "name: sm\x07all")
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    assert (e.value.where, e.value.what, e.value.fix) == (
        Location("net.yaml", line_of(text, "name: sm")),
        "YAML syntax error: unacceptable character #x0007 (special characters are not allowed)",
        "remove it: a network file is plain text, without control characters")


def test_any_other_yaml_error_names_the_file_and_the_fix(monkeypatch):
    import yaml

    from snn_graph import yaml_io

    def failing(self):
        raise yaml.YAMLError("the stream broke")

    monkeypatch.setattr(yaml_io._Loader, "get_single_data", failing)
    with pytest.raises(GraphError) as e:
        loads(GOOD, "net.yaml")
    assert (e.value.where, e.value.what, e.value.fix) == (Location("net.yaml", None),
                                                          "YAML syntax error: the stream broke",
                                                          "check the file is valid YAML")


@pytest.mark.parametrize("old, new, what, fix", [
    ("name: small", "name: small\nmetadata: [1, 2]", "metadata must be a mapping", "write metadata: {key: value}"),
    ("    delay: 2.0", "    delay: 2.0\n    recurrent: maybe", "projection 'layer->tde': recurrent must be true or false",
     "write recurrent: true"),
    ("    post: tde", "    post: [tde]", "projection post must be a name, got ['tde']", "write post: <population name>"),
    ("  - pre: layer", "  - name: to_tde\n    pre: layer", None, None),
    ("    delay: 2.0", "    delay: soon", "projection 'layer->tde': delay must be a finite number, got 'soon'",
     "write delay: 1.0"),
    # the shape's own line, below the population's first key
    ("    shape: [4, 4]\n    model: LIF", "    model: LIF\n    shape: [1, 2, 2, 4]", "population 'layer': shape must be "
     "1 to 3 positive integers, got [1, 2, 2, 4]", "write shape: [64, 64], shape: [8] or shape: [channels, height, "
     "width]"),
    ("    shape: [8, 8]\n    model: SpikeSource", "    model: SpikeSource\n    params: {polarity: channels}\n"
     "    shape: [8, 8]", "population 'input': a polarity-channels source has shape [2, height, width], got [8, 8]",
     "write shape: [2, H, W], or use polarity: both for a single-channel grid"),
])
def test_each_key_s_refusal_is_at_its_line_word_for_word(old, new, what, fix):
    text = GOOD.replace(old, new)
    if what is None:  # a named projection's errors name it by its name, not its populations
        text = text.replace("delay: 2.0", "delay: soon")
        what, fix, new = "projection 'to_tde': delay must be a finite number, got 'soon'", "write delay: 1.0", \
            "delay: soon"
    with pytest.raises(GraphError) as e:
        loads(text, "net.yaml")
    line = line_of(text, new.split("\n")[-1].strip())
    assert (e.value.where, e.value.what, e.value.fix) == (Location("net.yaml", line), what, fix)


def test_a_shape_of_one_number_is_a_one_dimensional_population():
    """``shape: 12`` is the short form of ``shape: [12]`` (the format in yaml_io's docstring)."""
    g = loads(GOOD.replace("projections:", "  bias:\n    shape: 12\n    model: LIF\n    params: {i_offset: 1.0}\n"
                                           "projections:"))
    assert g.populations["bias"].shape == (12,) and g.populations["bias"].size == 12


def test_an_undeclared_cycle_is_refused_at_the_projection_that_closes_it():
    text = GOOD + "  - pre: layer\n    post: layer\n    receptor: inhibitory\n    connector: {type: LateralInhibition}\n"
    with pytest.raises(GraphError) as e:
        loads(text, "c.yaml")
    assert e.value.where == Location("c.yaml", len(GOOD.splitlines()) + 1)  # its "- pre: layer" line
    assert e.value.what == "projections form a cycle layer -> layer that is not declared recurrent"


def test_a_graph_built_in_code_keys_each_population_by_its_own_name():
    """The YAML file names a population once; code (the PyNN front end, the NIR importer, the conformance cases)
    gives a key and a name, and backends read one or the other: a key that is not the name is refused."""
    from snn_graph import LIF, Graph, Population, SpikeSource

    cell = LIF(cm=0.25, tau_m=10.0, tau_refrac=0.0, v_rest=-60.0, v_reset=-60.0, v_thresh=-50.0)
    with pytest.raises(GraphError) as e:
        Graph({"input": Population("input", (2,), SpikeSource()), "wta": Population("WTA", (4,), cell)}, [], 1.0)
    assert (e.value.what, e.value.fix) == ("the population under the key 'wta' is named 'WTA'",
                                           "key each population by its own name")
    from snn_graph import AllToAll, Projection

    graph = Graph({"input": Population("input", (2,), SpikeSource()), "wta": Population("wta", (4,), cell)},
                  [Projection("input", "wta", AllToAll(), "excitatory", 1.0, 1.0)], 1.0)
    assert list(graph.populations) == ["input", "wta"]
