"""``TABLE.yaml``: a pinball table as the live loop sees it, real or simulated.

Everything is in the network's input frame (the 128 x 128 input, y down,
angles as ``sim.table``: a flipper of angle ``a`` points along
``(cos a, sin a)`` from its pivot)::

    name: my-box                  # free text, for reports
    sensor: [640, 480]            # camera width, height (px)
    roi: [192, 112, 256, 256]     # x0, y0, w, h on the sensor: cropped, then scaled to input_size
    input_size: 128               # the network's input (px)
    ball_radius: 7.5              # input px
    flippers:
      left:  {pivot: [32, 82], length: 22.6, lowered_deg: 45, raised_deg: 0, radius: 2}
      right: {pivot: [96, 82], length: 22.6, lowered_deg: 135, raised_deg: 180, radius: 2}
    strike: {regime: binary, size: s5}   # the policy's strike regions (closed_loop.policy)
    hold_ms: 100                  # how long a flipper stays raised per command

The simulated table writes its own (``from_sim``), so the simulated and the
physical demonstrator run one policy path: ``policy_table()`` gives the
flippers as ``sim.table.FlipperGeometry`` in input px for
``closed_loop.policy.StrikePolicy``, ``view`` the identity camera view for
``closed_loop.decoder.LoopDecoder``, and ``to_input(events)`` crops and scales
sensor events onto the input.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from snn_graph.atomic import write_text
from snn_graph.errors import InputError, Location

from .policy import REGIMES, parse_size

_KEYS = {"name", "sensor", "roi", "input_size", "ball_radius", "flippers", "strike", "hold_ms"}
_FLIPPER_KEYS = {"pivot", "length", "lowered_deg", "raised_deg", "radius"}


@dataclass(frozen=True)
class FlipperSpec:
    pivot: tuple[float, float]
    length: float
    lowered_deg: float
    raised_deg: float
    radius: float = 2.0

    def geometry(self, kind: int):
        from sim.table import FlipperGeometry

        return FlipperGeometry(tuple(self.pivot), self.length, idle_deg=self.lowered_deg,
                               active_deg=self.raised_deg, radius=self.radius, kind=kind)


@dataclass(frozen=True)
class InputView:
    """The input frame seen as a camera view: game px = input px (``LoopDecoder``'s ``view``)."""

    out: int = 128
    x0: float = 0.0
    y0: float = 0.0
    scale: float = 1.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.out, self.out


@dataclass(frozen=True)
class PolicyTable:
    """What ``StrikePolicy`` reads of a table: two flippers and the ball radius."""

    left: object
    right: object
    ball_radius: float


@dataclass(frozen=True)
class LiveTable:
    name: str
    sensor: tuple[int, int]
    roi: tuple[int, int, int, int]
    ball_radius: float
    left: FlipperSpec
    right: FlipperSpec
    regime: str = "binary"
    size: int = 5
    input_size: int = 128
    hold_ms: float = 100.0

    @property
    def view(self) -> InputView:
        return InputView(self.input_size)

    def policy_table(self) -> PolicyTable:
        from sim.physics import CONTACT_LEFT, CONTACT_RIGHT

        return PolicyTable(self.left.geometry(CONTACT_LEFT), self.right.geometry(CONTACT_RIGHT), self.ball_radius)

    def to_input(self, events: np.ndarray) -> np.ndarray:
        """Sensor events -> input events: the ROI cropped and scaled (times unchanged)."""
        from events.files import fit_to_input

        return fit_to_input(events, self.sensor, self.roi, self.input_size, time_scale=1.0, t0_us=0)

    def to_dict(self) -> dict:
        def fl(f: FlipperSpec) -> dict:
            return {"pivot": [round(float(f.pivot[0]), 3), round(float(f.pivot[1]), 3)],
                    "length": round(float(f.length), 3), "lowered_deg": float(f.lowered_deg),
                    "raised_deg": float(f.raised_deg), "radius": round(float(f.radius), 3)}

        return {"name": self.name, "sensor": list(self.sensor), "roi": list(self.roi),
                "input_size": self.input_size, "ball_radius": round(float(self.ball_radius), 3),
                "flippers": {"left": fl(self.left), "right": fl(self.right)},
                "strike": {"regime": self.regime, "size": f"s{self.size}"}, "hold_ms": float(self.hold_ms)}

    def save(self, path) -> Path:
        import yaml

        path = Path(path)
        write_text(path, "# snn-pinball table: input px (see closed_loop/table_file.py)\n"
                        + yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None))
        return path


def from_sim(table=None, view=None, regime: str = "binary", size=5, name: str = "pinballsim") -> LiveTable:
    """The simulated table in input px: what the simulated camera sees (``PinballSim.view``)."""
    from sim.table import pinballsim_table

    table = table or pinballsim_table()
    if view is None:
        from sim.render import View

        x0, y0, s = table.fov
        view = View(x0, y0, s, 128)
    k = view.scale

    def spec(g) -> FlipperSpec:
        return FlipperSpec(((g.pivot[0] - view.x0) * k, (g.pivot[1] - view.y0) * k), g.length * k,
                           g.idle_deg, g.active_deg, g.radius * k)

    n = int(view.out)
    return LiveTable(name, (n, n), (0, 0, n, n), table.ball_radius * k, spec(table.left), spec(table.right),
                     regime, parse_size(size), n)


def _fail(path, what, fix, line=None):
    raise InputError(what, Location(str(path), line), fix=fix)


def _numbers(path, where, value, n, positive=False):
    if not isinstance(value, (list, tuple)) or len(value) != n or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in value):
        _fail(path, f"{where} must be a list of {n} numbers, got {value!r}", f"write e.g. {where}: "
              + str([0] * n))
    if positive and any(v <= 0 for v in value):
        _fail(path, f"{where} must be > 0, got {value!r}", "give positive sizes")
    return tuple(float(v) for v in value)


def _number(path, where, value, positive=True):
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not np.isfinite(value) or (
            positive and value <= 0):
        _fail(path, f"{where} must be a {'positive ' if positive else ''}number, got {value!r}",
              f"write e.g. {where}: 10")
    return float(value)


def load_table(path) -> LiveTable:
    """Read and check a ``TABLE.yaml``; errors say which key, and how to fix it."""
    import yaml

    path = Path(path)
    if not path.is_file():
        _fail(path, "table file not found", "give the path of a TABLE.yaml (snn-pinball live --write-table "
                                            "FILE writes the simulated table's)")
    try:
        doc = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        mark = getattr(e, "problem_mark", None)
        _fail(path, f"not valid YAML ({getattr(e, 'problem', None) or e})", "fix the syntax",
              mark.line + 1 if mark is not None else None)
    if not isinstance(doc, dict):
        _fail(path, "a table file is a mapping of keys (name, sensor, roi, ball_radius, flippers, ...)",
              "see closed_loop/table_file.py for the layout")
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        _fail(path, f"unknown key(s) {', '.join(map(str, unknown))}", f"known: {', '.join(sorted(_KEYS))}")
    for key in ("sensor", "roi", "ball_radius", "flippers"):
        if key not in doc:
            _fail(path, f"missing key '{key}'", "see closed_loop/table_file.py for the layout")
    sensor = tuple(int(v) for v in _numbers(path, "sensor", doc["sensor"], 2, positive=True))
    roi = tuple(int(v) for v in _numbers(path, "roi", doc["roi"], 4))
    x0, y0, w, h = roi
    if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > sensor[0] or y0 + h > sensor[1]:
        _fail(path, f"roi {list(roi)} does not lie on the {sensor[0]}x{sensor[1]} sensor",
              f"choose 0 <= x0, x0 + w <= {sensor[0]}, 0 <= y0, y0 + h <= {sensor[1]}")
    n = int(_number(path, "input_size", doc.get("input_size", 128)))
    ball_radius = _number(path, "ball_radius", doc["ball_radius"])
    fl = doc["flippers"]
    if not isinstance(fl, dict) or set(fl) != {"left", "right"}:
        _fail(path, f"flippers must name exactly 'left' and 'right', got {fl!r}",
              "write flippers: {left: {...}, right: {...}}")
    specs = []
    for side in ("left", "right"):
        f = fl[side]
        if not isinstance(f, dict):
            _fail(path, f"flippers.{side} must be a mapping", "give pivot, length, lowered_deg, raised_deg")
        bad = sorted(set(f) - _FLIPPER_KEYS)
        miss = sorted({"pivot", "length", "lowered_deg", "raised_deg"} - set(f))
        if bad or miss:
            _fail(path, f"flippers.{side}: " + (f"unknown {', '.join(bad)}" if bad else f"missing {', '.join(miss)}"),
                  f"a flipper has {', '.join(sorted(_FLIPPER_KEYS))}")
        pivot = _numbers(path, f"flippers.{side}.pivot", f["pivot"], 2)
        if not (0 <= pivot[0] < n and 0 <= pivot[1] < n):
            _fail(path, f"flippers.{side}.pivot {list(pivot)} lies outside the {n}x{n} input",
                  "give the pivot in input px (after the ROI crop and scaling)")
        lo = _number(path, f"flippers.{side}.lowered_deg", f["lowered_deg"], positive=False)
        hi = _number(path, f"flippers.{side}.raised_deg", f["raised_deg"], positive=False)
        if lo == hi:
            _fail(path, f"flippers.{side}: lowered_deg and raised_deg are both {lo}", "the two angles must differ")
        specs.append(FlipperSpec(pivot, _number(path, f"flippers.{side}.length", f["length"]), lo, hi,
                                 _number(path, f"flippers.{side}.radius", f.get("radius", 2.0))))
    strike = doc.get("strike", {}) or {}
    if not isinstance(strike, dict):
        _fail(path, "strike must be a mapping {regime, size}", "write strike: {regime: binary, size: s5}")
    regime = strike.get("regime", "binary")
    if regime not in REGIMES:
        _fail(path, f"strike.regime {regime!r} is not one of {', '.join(REGIMES)}", "use binary or solid")
    try:
        size = parse_size(strike.get("size", 5))
    except ValueError as e:
        _fail(path, f"strike.size: {e}", "use s1..s9 (s5 = the paper's nominal region)")
    return LiveTable(str(doc.get("name", path.stem)), sensor, roi, ball_radius, specs[0], specs[1], regime, size, n,
                     _number(path, "hold_ms", doc.get("hold_ms", 100.0)))
