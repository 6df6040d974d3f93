"""snn_graph: the IR of snn-compile, independent of any simulator.

What a network is (populations, projections, connectors, models and their constants),
its YAML language, and the ``Program`` / ``Recording`` interface every backend implements
(with the event array it takes). The bottom floor: imports nothing of ours.
"""

from .connectors import (CONNECTORS, AllToAll, Conv2d, Expansion, FromList, GaussianAngular, GaussianKernel,
                         LateralInhibition, Neighbour, OneToOne, PopulationToOne, Sparse, SumPool2d, angular_weights)
from .errors import ConnectorError, GraphError, InputError, Location
from .graph import Graph, Population, Projection, StepCurrent, Synapses, current_offsets
from .models import *  # noqa: F403 - every model class (models.__all__), so a new model is one file
from .program import EVENT_DTYPE, Program, Recording, check_events, load_events, make_events
from .yaml_io import dump, dumps, load, loads, to_dict

__all__ = [n for n in dir() if not n.startswith("_")]
