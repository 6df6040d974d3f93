"""The sP network of the paper: ``pinball.yaml``, its builder and variants, spikes -> ball
state (``decode``, ``state``), and the speed model (``speed``).

May import: ``snn_graph`` only; it runs no simulation (the speed calibration does, in
``experiments.speed_calibration``).
"""

from pathlib import Path

from .builder import DIRECTIONS, DS_POPULATIONS, PinballParams, build_pinball, ds_name

PINBALL_YAML = Path(__file__).with_name("pinball.yaml")


def load_pinball():
    from snn_graph import load

    return load(PINBALL_YAML)


__all__ = ["DIRECTIONS", "DS_POPULATIONS", "PINBALL_YAML", "PinballParams", "build_pinball", "ds_name",
           "load_pinball"]
