"""``snn-compile STUDY.py``: a PyNN script run unchanged, its simulator answered by snn-compile.

The script's ``import pyNN.spiNNaker`` (or ``spynnaker.pyNN``, ``spynnaker8``, ``pyNN.nest``,
``pyNN.brian2``, ``pyNN.neuron``) is answered by :mod:`snn_compile.pynn`, set up for the command
line's ``--target`` and its flags; the import also chooses the dialect (sPyNNaker's or PyNN's
meanings, docs/pynn.md). The script runs as ``__main__`` in its own folder's import path, with its
own arguments (those after ``--``), and writes its own outputs where it writes them. What it built
is then the network of the other flags: ``--summary``, ``--dump``, ``--to-nir``, ``--check`` (the same
source spikes on every named target) and a SpiNNaker deployment (``--target spinnaker -o DIR``).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import runpy
import sys
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from snn_graph.errors import GraphError, Location

#: the module names a script may import its simulator by -> the dialect of its calls
SIMULATORS = {"pyNN.spiNNaker": "spynnaker", "spynnaker.pyNN": "spynnaker", "spynnaker8": "spynnaker",
              "pyNN.nest": "pynn", "pyNN.brian2": "pynn", "pyNN.neuron": "pynn", "pyNN.mock": "pynn"}


class _Answer(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Answers the simulators' imports with the face module (and notes which dialect was asked for)."""

    def __init__(self, face):
        self.face = face
        self.asked: list[str] = []

    def find_spec(self, name, path=None, target=None):
        if name not in SIMULATORS:
            return None
        self.asked.append(name)
        self.face.state.default_dialect = SIMULATORS[name]
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        return self.face

    def exec_module(self, module):
        pass


@contextmanager
def _answered_imports(face):
    saved = {k: v for k, v in sys.modules.items() if k in SIMULATORS}
    for k in saved:
        del sys.modules[k]
    finder = _Answer(face)
    dialect = face.state.default_dialect
    sys.meta_path.insert(0, finder)
    try:
        yield finder
    finally:
        face.state.default_dialect = dialect  # the script's import chose it for the script only
        sys.meta_path.remove(finder)
        for k in SIMULATORS:
            sys.modules.pop(k, None)
        sys.modules.update(saved)
        for name in SIMULATORS:  # the parent package's attribute the import set
            parent, _, child = name.rpartition(".")
            if parent in sys.modules and getattr(sys.modules[parent], child, None) is face:
                delattr(sys.modules[parent], child)


@dataclass
class ScriptRun:
    """What a script built and ran: the graph, its sources' spikes as events, and how long it ran."""

    graph: object
    events: dict
    duration_ms: float
    imported: list
    exit_code: int


def _script_line(tb, script: Path) -> Location:
    frames = [f for f in traceback.extract_tb(tb) if Path(f.filename).resolve() == script]
    return Location(str(script), frames[-1].lineno) if frames else Location(str(script))


def run_script(path, target: str = "reference", options: dict | None = None, argv=()) -> ScriptRun:
    """Run the PyNN script ``path`` on ``target``; a GraphError names the script's line of any failure."""
    from snn_compile import pynn as face
    from pynn_io.build import build

    script = Path(path).resolve()
    if not script.is_file():
        raise GraphError(f"no such script: {path}", fix="give the path of a PyNN script (.py)")
    face.state.target_default = (target, dict(options or {}))
    old_argv, old_path = sys.argv, list(sys.path)
    sys.argv = [str(script), *argv]
    sys.path.insert(0, str(script.parent))
    exit_code = 0
    try:
        with _answered_imports(face) as finder:
            try:
                runpy.run_path(str(script), run_name="__main__")
            except SystemExit as e:
                exit_code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                if e.code not in (None, 0) and not isinstance(e.code, int):
                    print(e.code, file=sys.stderr)
            except GraphError:
                raise
            except Exception as e:  # the script's own error, or a PyNN one it provoked: at the script's line
                what = str(e).strip().splitlines()[0] if str(e).strip() else ""
                raise GraphError(f"the script raised {type(e).__name__}" + (f": {what}" if what else ""),
                                 _script_line(e.__traceback__, script),
                                 "fix the script at that line (a PyNN error there names what it wants)") from None
    finally:
        sys.argv, sys.path[:] = old_argv, old_path
        face.state.target_default = None
    if not finder.asked:
        raise GraphError(f"{path} imports none of {', '.join(SIMULATORS)}", Location(str(script)),
                         "a PyNN script imports its simulator, e.g. import pyNN.spiNNaker as sim")
    state = face.state
    if not state.populations:
        raise GraphError(f"{path} built no network", Location(str(script)), "create populations with sim.Population")
    if state.graph is None or state.changed:
        state.graph, state.plan = build(state)
    graph = state.graph
    graph.currents[:] = state.plan.currents(state.horizon)  # as far as the longest segment ran
    graph.name = script.stem
    return ScriptRun(graph, state.longest_fed(), state.horizon * state.dt, finder.asked, exit_code)
