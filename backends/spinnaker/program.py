"""``compile(graph, "spinnaker")``: a Program that runs the generated network on a board.

Execution needs a SpiNNaker machine; without one configured, ``run``/``step``
fail with a message saying what to configure. Writing the deployment
(``write(dir)``) and mapping it on a virtual board (``map()``) work anywhere.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from snn_graph.errors import GraphError
from snn_graph.graph import Graph
from snn_graph.program import EVENT_DTYPE, Program, Recording

from .board import board_configured
from .generate import write_deployment
from .translation import cell_type


NO_BOARD = GraphError(
    "no SpiNNaker board is configured, so the network cannot execute on target 'spinnaker'",
    fix="create ~/.spynnaker.cfg with [Machine] machine_name = <board IP> and version = 5 (or spalloc_server = "
        "<URL>); the template is written by 'snn-compile FILE --target spinnaker -o DIR'. Without a board, use "
        "--map (virtual SpiNN-5 mapping) or run --target reference --precision fixed to predict a board run",
)


class SpiNNakerProgram(Program):
    target = "spinnaker"

    def __init__(self, graph: Graph, source_file: str | None = None):
        super().__init__(graph)
        for name, pop in graph.populations.items():  # every model has a row (translation.py), or one clear error now
            cell_type(pop.model.kind, name)
        self.source_file = source_file
        self._dir = None

    def write(self, out_dir) -> Path:
        """Write the deployment; returns the script's path."""
        self._dir = Path(out_dir)
        return write_deployment(self.graph, out_dir, self.source_file)

    def map(self) -> dict:
        """Map on a virtual SpiNN-5 board (see backends.spinnaker.virtual)."""
        from .virtual import map_deployment

        if self._dir is None:
            self.write(tempfile.mkdtemp(prefix="snn_spinnaker_"))
        return map_deployment(self._dir)

    def reset(self):
        self.t = 0

    def _advance(self, spikes, n_steps):
        if not board_configured():
            raise NO_BOARD
        if self.t != 0 or self.batch != 1:
            raise GraphError("a board run simulates from t = 0, one stream; the closed loop uses the live mode",
                             fix="use run(events, duration) here, or the generated script's --live mode")
        return [self._run_on_board(spikes[0], n_steps)]

    def _script_command(self, script: Path, args: list[str]) -> list[str]:
        """The command that runs the generated script on the configured board."""
        return [sys.executable, str(script), *args]

    def _run_on_board(self, spikes, n_steps):
        """Run the generated script offline on the configured board and read its spikes back."""
        if len(spikes) != 1:
            raise GraphError(f"a board run from snn-compile takes one SpikeSource population; this network has "
                             f"{len(spikes)} ({', '.join(spikes)})",
                             fix="the generated script gives its one --input file to every source: run it yourself "
                                 "with that file, or give the network a single SpikeSource")
        work = Path(tempfile.mkdtemp(prefix="snn_spinnaker_run_"))
        script = self.write(self._dir or work / "deployment")
        (name, (steps, idx)), = spikes.items()
        pop = self.graph.populations[name]
        width, height = pop.shape[-1], pop.shape[-2] if len(pop.shape) >= 2 else 1
        pixel = idx % (width * height)  # a 'channels' source numbers its ON neurons after its OFF ones
        ev = np.zeros(len(steps), EVENT_DTYPE)
        ev["x"], ev["y"] = pixel % width, pixel // width
        ev["t"] = np.rint(steps * self.dt * 1000).astype(np.int64)
        ev["p"] = {"negative": 0, "channels": idx // (width * height)}.get(pop.model.polarity, 1)
        np.save(work / "events.npy", ev)
        out = work / "spikes.npz"
        proc = subprocess.run(self._script_command(script, ["--input", str(work / "events.npy"), "--duration",
                                                            str(n_steps * self.dt), "--out", str(out)]),
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise GraphError("the board run failed:\n" + "\n".join(proc.stderr.strip().splitlines()[-15:]),
                             fix="check the board configuration in ~/.spynnaker.cfg and that the board is reachable")
        return Recording.from_npz(out)


def compile_spinnaker(graph: Graph, source_file: str | None = None) -> SpiNNakerProgram:
    return SpiNNakerProgram(graph, source_file)
