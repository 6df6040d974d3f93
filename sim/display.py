"""The monitor between PinballSim and the event camera.

A display shows the scene rendered at its refresh instants ``k / refresh_hz``
and holds that image until the next one (sample and hold), so the camera sees
the ball jump by ``v / refresh_hz`` per refresh: 16.7 px at 1000 px/s on the
paper's 60 Hz monitor. ``refresh_hz=None`` is the ideal, continuous display,
approximated by refreshing every ``ideal_step_s`` (0.5 ms: finer than the
photoreceptor's time constant, so the camera cannot tell the difference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

REFRESH_RATES = (60.0, 120.0, 240.0, None)


@dataclass(frozen=True)
class Display:
    """Refresh rate in Hz (None: ideal continuous display)."""

    refresh_hz: float | None = 60.0
    ideal_step_s: float = 0.5e-3

    def __post_init__(self):
        if self.refresh_hz is not None and self.refresh_hz <= 0:
            raise ValueError(f"refresh_hz must be > 0 or None (ideal), got {self.refresh_hz}")
        if self.ideal_step_s <= 0:
            raise ValueError(f"ideal_step_s must be > 0, got {self.ideal_step_s}")

    @property
    def period_s(self) -> float:
        return self.ideal_step_s if self.refresh_hz is None else 1.0 / self.refresh_hz

    def refresh_times(self, t0: float, t1: float) -> list[float]:
        """Refresh instants in ``(t0, t1]`` (s)."""
        p = self.period_s
        k = math.floor(t0 / p + 1e-9) + 1
        out = []
        while k * p <= t1 + 1e-12:
            out.append(k * p)
            k += 1
        return out

    @property
    def label(self) -> str:
        return "ideal" if self.refresh_hz is None else f"{self.refresh_hz:g} Hz"


def parse_refresh(text: str) -> float | None:
    """'60', '120', '240' or 'ideal' -> refresh rate (None for ideal)."""
    if str(text).lower() in ("ideal", "continuous", "inf"):
        return None
    return float(text)
