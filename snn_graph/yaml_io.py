"""The YAML language: load, validate and dump a graph.

```yaml
format: snn-graph/1
name: example
dt: 1.0                       # ms
populations:
  input:  {shape: [8, 8], model: SpikeSource, params: {polarity: positive}}
  layer:  {shape: [4, 4], model: LIF, params: {tau_m: 10.0, cm: 0.25}}
projections:
  - pre: input
    post: layer
    receptor: excitatory      # the default
    connector: {type: SumPool2d, size: 2}
    weight: 0.5               # nA, magnitude (default 1.0)
    delay: 1.0                # ms, whole steps (default 1.0)
```

Every error names the file and line, what is wrong and how to fix it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .atomic import atomic_path, write_text
from .connectors import Sparse, make_connector
from .errors import GraphError, Location, suggest
from .graph import Graph, Population, Projection, StepCurrent
from .models import make_model

FORMAT = "snn-graph/1"
TOP_KEYS = ("format", "name", "dt", "metadata", "populations", "projections", "currents")
POP_KEYS = ("shape", "model", "params", "initial")
PROJ_KEYS = ("name", "pre", "post", "connector", "receptor", "weight", "delay", "recurrent")


class _Map(dict):
    """A mapping that remembers the line of itself and of each key."""

    line: int = 0
    key_lines: dict


class _List(list):
    line: int = 0
    item_lines: list


class _Loader(yaml.SafeLoader):
    pass


def _construct_map(loader, node):
    n_own = len([k for k, _ in node.value if k.tag != "tag:yaml.org,2002:merge"])
    loader.flatten_mapping(node)  # YAML merge keys (<<: *anchor) come first
    n_merged = len(node.value) - n_own
    m = _Map()
    m.line = node.start_mark.line + 1
    m.key_lines = {}
    own = set()
    for i, (k_node, v_node) in enumerate(node.value):
        key = loader.construct_object(k_node, deep=True)
        if isinstance(key, (list, dict)):
            raise GraphError(f"a key must be a name, got a {'list' if isinstance(key, list) else 'mapping'}",
                             Location(loader.name, k_node.start_mark.line + 1), "write key: value")
        if i >= n_merged:
            if key in own:
                raise GraphError(f"duplicate key {key!r}", Location(loader.name, k_node.start_mark.line + 1),
                                 "keep one of them")
            own.add(key)
        m[key] = loader.construct_object(v_node, deep=True)
        m.key_lines[key] = k_node.start_mark.line + 1
    return m


def _construct_seq(loader, node):
    s = _List(loader.construct_object(n, deep=True) for n in node.value)
    s.line = node.start_mark.line + 1
    s.item_lines = [n.start_mark.line + 1 for n in node.value]
    return s


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_map)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_seq)


def _line(m, key=None) -> int | None:
    if key is not None and hasattr(m, "key_lines") and key in m.key_lines:
        return m.key_lines[key]
    return getattr(m, "line", None)


def _item_lines(seq) -> list:
    """Each item's line in the file; None for each of a list built in Python (``from_dict``)."""
    return getattr(seq, "item_lines", [None] * len(seq))


def _name(value, what: str, where: Location, example: str) -> str:
    """A name (population, model, receptor): text, not a list, mapping or number."""
    if not isinstance(value, str) or not value:
        raise GraphError(f"{what} must be a name, got {value!r}", where, f"write {example}")
    return value


def _check_keys(m, allowed, what: str, file: str | None):
    for key in m:
        if key not in allowed:
            raise GraphError(f"unknown {what} key {key!r}", Location(file, _line(m, key)), suggest(key, allowed))


def loads(text: str, file: str | None = None) -> Graph:
    """Parse a graph from YAML text; ``file`` names it in error messages."""
    try:
        loader = _Loader(text)
        loader.name = file  # the file of the errors the loader raises itself (None: placed by line alone)
        try:
            doc = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.reader.ReaderError as e:  # a character YAML does not take: placed by its line, not PyYAML's offset
        line = text.count("\n", 0, e.position) + 1  # a str's reader gives the offset and the code point
        raise GraphError(f"YAML syntax error: unacceptable character #x{e.character:04x} ({e.reason})",
                         Location(file, line), "remove it: a network file is plain text, without control characters") \
            from None
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line = mark.line + 1 if mark else None
        raise GraphError(f"YAML syntax error: {e.problem or e.context}", Location(file, line),
                         "check indentation, colons and brackets on this line or the one before") from None
    except yaml.YAMLError as e:
        raise GraphError(f"YAML syntax error: {e}", Location(file), "check the file is valid YAML") from None
    return from_dict(doc, file)


def load(path) -> Graph:
    """Load a graph from a YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise GraphError(f"cannot read network file: {e.strerror}", Location(str(path)),
                         "check the path") from None
    return loads(text, str(path))


def from_dict(doc, file: str | None = None) -> Graph:
    where = Location(file, _line(doc))
    if not isinstance(doc, dict):
        raise GraphError("a network file is a mapping with populations and projections", where,
                         "start the file with 'populations:'")
    _check_keys(doc, TOP_KEYS, "top-level", file)
    fmt = doc.get("format", FORMAT)
    if fmt != FORMAT:
        raise GraphError(f"unsupported format {fmt!r}", Location(file, _line(doc, "format")),
                         f"write format: {FORMAT}")
    for key in ("populations", "projections"):
        if key not in doc:
            raise GraphError(f"missing '{key}'", where, f"add a '{key}:' section")
    pops_doc = doc["populations"]
    if not isinstance(pops_doc, dict) or not pops_doc:
        raise GraphError("'populations' must be a non-empty mapping of name -> population",
                         Location(file, _line(doc, "populations")), "write populations: {input: {...}}")
    populations = {}
    for name, spec in pops_doc.items():
        where_p = Location(file, _line(pops_doc, name))
        _name(name, "a population's name", where_p, "layer: {shape: [8], model: LIF}")
        populations[name] = _population(name, spec, file, where_p)
    proj_doc = doc["projections"] or []
    if not isinstance(proj_doc, list):
        raise GraphError("'projections' must be a list", Location(file, _line(doc, "projections")),
                         "write each projection as '- pre: ...'")
    projections = [_projection(spec, file, Location(file, line)) for spec, line in zip(proj_doc, _item_lines(proj_doc))]
    dt = doc.get("dt", 1.0)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise GraphError(f"dt must be a positive number of ms, got {dt!r}", Location(file, _line(doc, "dt")),
                         "write dt: 1.0")
    metadata = doc.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise GraphError("metadata must be a mapping", Location(file, _line(doc, "metadata")),
                         "write metadata: {key: value}")
    name = doc.get("name", Path(file).stem if file else "network")
    if isinstance(name, (list, dict)):
        raise GraphError(f"the network's name must be text, got {name!r}", Location(file, _line(doc, "name")),
                         "write name: my_network")
    currents_doc = doc.get("currents") or []
    if not isinstance(currents_doc, list):
        raise GraphError("'currents' must be a list", Location(file, _line(doc, "currents")),
                         "write each current as '- {population: cells, steps: [10], amplitudes: [0.5]}'")
    currents = [_current(c, file, Location(file, line)) for c, line in zip(currents_doc, _item_lines(currents_doc))]
    return Graph(populations, projections, float(dt), str(name),
                 _plain(metadata), source_file=file, currents=currents)


def _current(spec, file, where) -> StepCurrent:
    """``{population: P, steps: [...], amplitudes: [...], neurons: [...] (optional), name: ...}``."""
    keys = ("population", "steps", "amplitudes", "neurons", "name")
    if not isinstance(spec, dict) or not {"population", "steps", "amplitudes"} <= set(spec):
        raise GraphError("a current is a mapping with population, steps and amplitudes", where,
                         "write - {population: cells, steps: [10, 50], amplitudes: [0.5, 0.0]}")
    _check_keys(spec, keys, "current", file)
    for key in ("steps", "amplitudes", "neurons"):
        v = spec.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise GraphError(f"current {key} must be a list of numbers", where, f"write {key}: [...]")
    try:
        return StepCurrent(str(spec["population"]), spec["steps"], spec["amplitudes"], spec.get("neurons"),
                           str(spec.get("name", "")))
    except GraphError as e:
        raise GraphError(e.what, where, e.fix) from None


def _population(name, spec, file, where) -> Population:
    if not isinstance(spec, dict):
        raise GraphError(f"population {name!r} must be a mapping with shape and model", where,
                         "write {shape: [64, 64], model: LIF, params: {...}}")
    _check_keys(spec, POP_KEYS, f"population {name!r}", file)
    for key in ("shape", "model"):
        if key not in spec:
            raise GraphError(f"population {name!r} has no {key}", where, f"add {key}: ...")
    shape = spec["shape"]
    if isinstance(shape, int) and not isinstance(shape, bool):
        shape = [shape]
    at_shape = Location(file, _line(spec, "shape"))
    if not isinstance(shape, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in shape):
        raise GraphError(f"population {name!r}: shape must be a list of integers, got {shape!r}",
                         at_shape, "write shape: [64, 64]")
    params = spec.get("params") or {}
    if not isinstance(params, dict):
        raise GraphError(f"population {name!r}: params must be a mapping", Location(file, _line(spec, "params")),
                         "write params: {tau_m: 10.0}")
    try:
        model = make_model(spec["model"], params)
    except GraphError as e:
        key_line = None
        for key in params:
            if repr(key) in e.what or f"parameter {key} " in e.what:  # "unknown ... 'key'", "parameter key must"
                key_line = _line(params, key)
        line = key_line or _line(spec, "model" if e.what.startswith("unknown model") else "params")
        raise GraphError(f"population {name!r}: {e.what}", Location(file, line), e.fix) from None
    initial = spec.get("initial") or {}
    at_initial = Location(file, _line(spec, "initial"))
    if not isinstance(initial, dict) or not all(
            isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
            for v in initial.values()):
        raise GraphError(f"population {name!r}: initial must map a state variable to one number per neuron",
                         at_initial, "write initial: {v: [-65.0, -64.2, ...]}")
    try:  # the population's own checks of its shape, then of its initial state, each at its own line
        Population(name, tuple(shape), model, where)
    except GraphError as e:
        raise GraphError(e.what, at_shape, e.fix) from None
    try:
        return Population(name, tuple(shape), model, where, initial)
    except GraphError as e:
        raise GraphError(e.what, at_initial, e.fix) from None


def _projection(spec, file, where) -> Projection:
    if not isinstance(spec, dict):
        raise GraphError("a projection must be a mapping with pre, post and connector", where,
                         "write - {pre: a, post: b, connector: {type: OneToOne}}")
    _check_keys(spec, PROJ_KEYS, "projection", file)
    for key in ("pre", "post", "connector"):
        if key not in spec:
            raise GraphError(f"projection has no {key}", where, f"add {key}: ...")
    for key in ("pre", "post"):
        _name(spec[key], f"projection {key}", Location(file, _line(spec, key)), f"{key}: <population name>")
    for key in ("name", "receptor"):
        if key in spec:
            _name(spec[key], f"projection {key}", Location(file, _line(spec, key)), f"{key}: excitatory"
                  if key == "receptor" else f"{key}: my_projection")
    label = spec.get("name") or f"{spec['pre']}->{spec['post']}"
    try:
        connector = make_connector(spec["connector"], Path(file).parent if file else None)
    except GraphError as e:
        raise type(e)(f"projection {label!r}: {e.what}", Location(file, _line(spec, "connector")), e.fix) from None
    weight = spec.get("weight", 1.0)
    delay = spec.get("delay", 1.0)
    for key, v in (("weight", weight), ("delay", delay)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise GraphError(f"projection {label!r}: {key} must be a finite number, got {v!r}",
                             Location(file, _line(spec, key)), f"write {key}: 1.0")
    receptor = spec.get("receptor", "excitatory")
    recurrent = spec.get("recurrent", False)
    if not isinstance(recurrent, bool):
        raise GraphError(f"projection {label!r}: recurrent must be true or false",
                         Location(file, _line(spec, "recurrent")), "write recurrent: true")
    # Errors about one field point at that field's line.
    line_of = {k: Location(file, _line(spec, k)) for k in PROJ_KEYS if k in spec}
    proj = Projection(str(spec["pre"]), str(spec["post"]), connector, str(receptor), float(weight), float(delay),
                      str(spec.get("name", "")), recurrent, where)
    object.__setattr__(proj, "_lines", line_of)
    return proj


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v


# ------------------------------------------------------------------------ dump

def to_dict(graph: Graph) -> dict:
    pops = {}
    for name, p in graph.populations.items():
        d = {"shape": list(p.shape), "model": p.model.kind}
        params = p.model.to_dict()
        if params:
            d["params"] = params
        if p.initial:
            d["initial"] = {var: a.tolist() for var, a in p.initial.items()}
        pops[name] = d
    projs = []
    for p in graph.projections:
        d = {}
        if p.name:
            d["name"] = p.name
        d.update(pre=p.pre, post=p.post, receptor=p.receptor, connector=p.connector.to_dict(),
                 weight=p.weight, delay=p.delay)
        if p.recurrent:
            d["recurrent"] = True
        projs.append(d)
    out = {"format": FORMAT, "name": graph.name, "dt": graph.dt}
    if graph.metadata:
        out["metadata"] = graph.metadata
    out.update(populations=pops, projections=projs)
    if graph.currents:
        out["currents"] = [{**({"name": c.name} if c.name else {}), "population": c.population, "steps": c.steps,
                            "amplitudes": c.amplitudes, **({} if c.neurons is None else {"neurons": c.neurons})}
                           for c in graph.currents]
    return plain(out)


def plain(v):
    """Plain Python values for YAML: graphs built in Python may hold numpy scalars and tuples."""
    import numpy as np

    if isinstance(v, dict):
        return {k: plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    return v


class _Dumper(yaml.SafeDumper):
    pass


def _short_lists(dumper, data):
    # Short lists of scalars (shapes, strides, kernel rows) read best inline.
    flow = len(data) <= 9 and all(isinstance(x, (int, float, str)) for x in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


_Dumper.add_representer(list, _short_lists)


def dumps(graph: Graph) -> str:
    return yaml.dump(to_dict(graph), Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def dump(graph: Graph, path) -> None:
    """Write ``graph`` as YAML; the arrays of Sparse connectors go to ``<stem>.weights.npz`` beside it."""
    path = Path(path)
    doc = to_dict(graph)
    arrays = {}
    weights = path.with_name(path.stem + ".weights.npz")
    for k, (proj, d) in enumerate(zip(graph.projections, doc["projections"])):
        if isinstance(proj.connector, Sparse):
            key = f"p{k}"
            c = proj.connector
            arrays.update({f"{key}.pre": c.pre, f"{key}.post": c.post, f"{key}.factor": c.factor})
            if c.delay is not None:
                arrays[f"{key}.delay"] = c.delay
            d["connector"] = {"type": "Sparse", "file": weights.name, "key": key}
    if arrays:
        with atomic_path(weights) as tmp:
            np.savez_compressed(tmp, **arrays)
    write_text(path, yaml.dump(doc, Dumper=_Dumper, sort_keys=False, default_flow_style=False))
