"""The sP network of the paper: ``pinball.yaml``, its builder and variants, spikes -> ball
state (``decode``, ``state``), and the speed model (``speed``).

May import: ``snn_graph`` only; it runs no simulation (the speed calibration does, in
``experiments.speed_calibration``).
"""

from pathlib import Path

from .builder import (DIRECTIONS, DS_POPULATIONS, LOW_LATENCY, NETWORKS, PAPER, PinballParams, build_pinball,
                      ds_name, network_params)

PINBALL_YAML = Path(__file__).with_name("pinball.yaml")
PINBALL_LOWLATENCY_YAML = Path(__file__).with_name("pinball_lowlatency.yaml")
NETWORK_YAML = {"paper": PINBALL_YAML, "lowlatency": PINBALL_LOWLATENCY_YAML}


def load_pinball():
    from snn_graph import load

    return load(PINBALL_YAML)


def load_network(name: str = "paper"):
    """The named network's Graph, from its YAML: "paper" (pinball.yaml) or "lowlatency"
    (pinball_lowlatency.yaml)."""
    from snn_graph import load

    network_params(name)  # a clear error for an unknown name
    return load(NETWORK_YAML[name])


__all__ = ["DIRECTIONS", "DS_POPULATIONS", "LOW_LATENCY", "NETWORKS", "NETWORK_YAML", "PAPER", "PINBALL_YAML",
           "PINBALL_LOWLATENCY_YAML", "PinballParams", "build_pinball", "ds_name", "load_network", "load_pinball",
           "network_params"]
