"""PinballSim -> display -> event camera: the acquisition chain of the paper.

``EventPipeline`` renders the simulator's scene at each display refresh,
shows it to the camera and collects the events; ``step(left, right)`` is the
closed-loop form (one game frame, the events it produced), ``advance_to(t)``
the open-loop one. Events are in the camera ROI's pixels, ``t`` in us.
"""

from __future__ import annotations

import numpy as np

from snn_graph.atomic import atomic_path
from snn_graph.program import EVENT_DTYPE

from .camera import EventCamera
from .display import Display
from .render import Renderer


class EventPipeline:
    """Watches ``sim`` (a ``PinballSim`` or ``MinimalSim``) through ``display``
    with ``camera`` (default: the EVK4 preset on the 128 x 128 ROI)."""

    def __init__(self, sim, display: Display | None = None, camera: EventCamera | None = None,
                 roi: int = 128, seed: int = 0):
        self.sim = sim
        self.display = display or Display()
        self.view = sim.view(roi)
        self.renderer = Renderer(self.view, getattr(sim, "table", None))
        self.camera = camera or EventCamera("evk4", shape=self.view.shape, seed=seed)
        if self.camera.shape != self.view.shape:
            raise ValueError(f"camera ROI {self.camera.shape} does not match the view {self.view.shape}")
        t0 = float(getattr(sim, "t", 0.0))
        self.t = t0
        self.frames_shown = 0
        self.camera.set_frame(self.frame_at(t0), t0)

    def frame_at(self, t_s: float) -> np.ndarray:
        return self.renderer.render(self.sim.scene(t_s))

    def advance_to(self, t_s: float) -> np.ndarray:
        """Events up to ``t_s``, with the display refreshing on its own clock."""
        parts = []
        for r in self.display.refresh_times(self.t, t_s):
            parts.append(self.camera.advance(r))
            self.camera.set_frame(self.frame_at(r), r)
            self.frames_shown += 1
        parts.append(self.camera.advance(t_s))
        self.t = t_s
        parts = [p for p in parts if len(p)]
        if len(parts) == 1:  # the camera's own array (a new one per call)
            return parts[0]
        return np.concatenate(parts) if parts else np.zeros(0, EVENT_DTYPE)

    def step(self, left: bool = False, right: bool = False):
        """One frame of the interactive sim; returns ``(FrameInfo, events)``."""
        info = self.sim.step(left, right)
        return info, self.advance_to(self.sim.t)


def record(sim, duration_s: float, display: Display | None = None, camera: EventCamera | None = None,
           policy=None, progress: bool = False, chunk_s: float = 0.1):
    """Run ``sim`` for ``duration_s`` and return ``(events, ground_truth)``.

    The interactive sim advances frame by frame with ``policy(info) ->
    (left, right)`` (default: no flipper action); the minimal sim in chunks.
    """
    pipe = EventPipeline(sim, display, camera)
    parts = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(duration_s, 3), unit="sim s", desc="record")
    if hasattr(sim, "step"):
        info = None
        n = int(round(duration_s * sim.fps))
        for k in range(n):
            left, right = policy(info) if (policy is not None and info is not None) else (False, False)
            info, ev = pipe.step(left, right)
            parts.append(ev)
            if bar is not None and k % int(sim.fps / 10 or 1) == 0:
                bar.n = round(sim.t, 3)
                bar.refresh()
        gt = sim.ground_truth()
    else:
        t = 0.0
        while t < duration_s - 1e-12:
            t = min(t + chunk_s, duration_s)
            parts.append(pipe.advance_to(t))
            if bar is not None:
                bar.n = round(t, 3)
                bar.refresh()
        gt = sim.ground_truth(0.0, duration_s)
    if bar is not None:
        bar.n = round(duration_s, 3)
        bar.close()
    parts = [p for p in parts if len(p)]
    events = np.concatenate(parts) if parts else np.zeros(0, EVENT_DTYPE)
    return events, gt


def save_recording(path, events: np.ndarray, ground_truth: np.ndarray, **meta) -> None:
    """One ``.npz``: ``events`` (x, y, t, p), ``ground_truth`` and scalar metadata."""
    path = str(path) if str(path).endswith(".npz") else f"{path}.npz"  # numpy's own rule
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, events=events, ground_truth=ground_truth,
                            **{k: np.asarray(v) for k, v in meta.items()})
