"""The paper's experiments as independent cells (see :mod:`experiments.base`), the resumable
parallel runner, the report, the speed calibration, the tuners and the figures.

One module per experiment, named after it (``equivalence``, ``direction_accuracy``, ``speed_estimation``,
``angle_readout``, ``network_tables``, ``departures``, ``binary_gate``, ``solid_sweep``; ``runner`` lists
them). What they share, by what it does: ``recording`` (trajectories through display and camera),
``package_windows`` (one network run cut into decision windows), ``line_runs`` (the line grid and its disk
cache), ``networks`` (the networks a grid runs on, the per-network report), ``games`` (a closed-loop game as a
cell), ``metrics`` (the scores the reports and the tuners share), ``reporting`` (rounding, means, figures),
``characterisation_paper`` and ``paper_reference.json`` (the paper's numbers).

The top floor below the command lines: may import every package except ``snn_compile``.
"""

from .base import EXPERIMENTS, Experiment, cell_key, register, write_table

__all__ = ["EXPERIMENTS", "Experiment", "cell_key", "register", "write_table"]
