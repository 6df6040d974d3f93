"""The live loop's sources beyond ``events.live``: the simulated table, and command-line spellings.

- ``SimSource``: PinballSim seen by its simulated camera, paced by the wall
  clock, flippers driven by a ``closed_loop.actuators.SimActuator``: the
  simulated table through the same live path as a physical one.
- ``open_source(spec)``: ``dv://HOST:PORT`` (a DV network stream),
  ``camera[:NAME]`` (dv-processing), ``sim``, or an event file.
"""

from __future__ import annotations

import time

from events.live import CameraSource, FileSource, NetworkSource, Source
from snn_graph.errors import InputError

from .actuators import SimActuator


class SimSource(Source):
    """PinballSim through its display and simulated camera, one game frame per
    ``1 / (fps * speed)`` s of wall time; the flippers act on the commands a
    ``SimActuator`` took since the previous frame. Ends after ``n_episodes``
    balls or ``max_s`` game seconds."""

    name = "sim"

    def __init__(self, actuator, regime: str = "binary", seed: int = 0, n_episodes: int = 5,
                 max_s: float = 60.0, speed: float = 1.0, realtime: bool = True):
        super().__init__()
        from sim.display import Display
        from sim.pinball import PinballSim
        from sim.pipeline import EventPipeline

        self.actuator = actuator
        self.game = PinballSim(regime, seed=seed, log_ground_truth=True)
        self.game.reset()
        self.pipe = EventPipeline(self.game, Display(60.0), None, seed=seed)
        self.sensor = (self.pipe.view.out, self.pipe.view.out)
        self.n_episodes, self.max_s, self.speed, self.realtime = n_episodes, max_s, float(speed), realtime
        self._start = None

    def game_metrics(self) -> dict:
        """The game's counts, the ball still in play included (``PinballSim.metrics`` counts finished ones)."""
        g = self.game
        eps = list(g.episodes) + ([g.stats] if g.stats not in g.episodes else [])
        hits, actions = sum(e.hits for e in eps), sum(e.actions for e in eps)
        return {"episodes": len(g.episodes), "balls_played": len(eps), "hits": hits, "actions": actions,
                "hit_rate": hits / actions if actions else 0.0}

    def _next_due(self) -> float | None:
        g = self.game
        if not self.realtime or self._start is None or len(g.episodes) >= self.n_episodes or g.t >= self.max_s:
            return None
        return self._start + (g.frame + 1) / g.fps / self.speed

    def _next(self):
        g = self.game
        if len(g.episodes) >= self.n_episodes or g.t >= self.max_s:
            raise StopIteration
        if self._start is None:
            self._start = time.monotonic() - g.t / self.speed
        if self.realtime and not self._paced(self._start + (g.frame + 1) / g.fps / self.speed):
            return None
        left, right = self.actuator.take()
        _info, ev = self.pipe.step(left, right)
        return ev


def open_source(spec: str, realtime: bool = True, speed: float = 1.0, actuator=None, **sim_kw) -> Source:
    """A source from its command-line spelling (see the module docstring)."""
    spec = str(spec)
    if spec.startswith("dv://"):
        hostport = spec[len("dv://"):]
        host, _, port = hostport.rpartition(":")
        if not host or not port.isdigit():
            raise InputError(f"event source {spec!r} needs a host and a port", fix="write dv://127.0.0.1:7777")
        return NetworkSource(host, int(port))
    if spec == "camera" or spec.startswith("camera:"):
        return CameraSource(spec.partition(":")[2])
    if spec == "sim":
        if not isinstance(actuator, SimActuator):
            raise InputError("--events sim drives the simulated table: it needs --actuator sim",
                             fix="pass --actuator sim, or give a recording, dv://HOST:PORT or camera")
        return SimSource(actuator, speed=speed, realtime=realtime, **sim_kw)
    return FileSource(spec, realtime=realtime, speed=speed)
