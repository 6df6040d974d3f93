"""The paper's experiments as independent cells (see :mod:`experiments.base`), the resumable
parallel runner, the report, the speed calibration and the figures.

The top floor below the command lines: may import every package except ``snn_compile``.
"""

from .base import EXPERIMENTS, Experiment, cell_key, register, write_table

__all__ = ["EXPERIMENTS", "Experiment", "cell_key", "register", "write_table"]
