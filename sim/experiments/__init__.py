"""The paper's experiments as independent cells; see :mod:`sim.experiments.base`."""

from .base import EXPERIMENTS, Experiment, cell_key, register, write_table

__all__ = ["EXPERIMENTS", "Experiment", "cell_key", "register", "write_table"]
