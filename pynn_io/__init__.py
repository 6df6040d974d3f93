"""pynn_io: a PyNN script in, an IR graph out — the PyNN front end.

A PyNN backend module built on ``pyNN.common`` (as ``pyNN.nest`` and ``pyNN.mock`` are): the script's
calls declare populations, projections and recordings, and the first ``run()`` builds one IR graph
(:mod:`pynn_io.build`) and hands it to ``state.compiler``. This floor knows no backend: the face
``snn_compile.pynn`` sets the compiler and is the module scripts import. Cell types and what they
become: :mod:`pynn_io.cells`; what is refused and why: docs/pynn.md. May import: ``snn_graph``.
"""

from types import SimpleNamespace

from pyNN import errors, random, space  # noqa: F401
from pyNN.connectors import *  # noqa: F401,F403
from pyNN.network import Network  # noqa: F401
from pyNN.random import GSLRNG, NumpyRNG, RandomDistribution  # noqa: F401
from pyNN.recording import *  # noqa: F401,F403
from pyNN.space import Cuboid, Grid2D, Grid3D, Line, RandomStructure, Space, Sphere  # noqa: F401 - as sPyNNaker's

from . import simulator
from .build import build, compile_state
from .cells import (CELLS, IF_cond_exp, IF_curr_alpha, IF_curr_delta, IF_curr_exp, IF_curr_exp_sEMD, Izhikevich,  # noqa: F401
                    SpikeSourceArray, SpikeSourcePoisson, StaticSynapse, refused_types)
from .control import (end, get_current_time, get_max_delay, get_min_delay, get_time_step, initialize,  # noqa: F401
                      num_processes, rank, reset, run, run_for, run_until, setup)
from .connectors import KernelConnector, PoolDenseConnector  # noqa: F401 - sPyNNaker's, beside PyNN's own
from .electrodes import ACSource, DCSource, NoisyCurrentSource, StepCurrentSource  # noqa: F401
from .errors import PyNNError, Refused
from .populations import Assembly, Population, PopulationView  # noqa: F401
from .projections import Projection  # noqa: F401
from .procedural import connect, create, record, record_gsyn, record_v  # noqa: F401

globals().update(refused_types())

#: sPyNNaker's extra models this front end offers
extra_models = SimpleNamespace(IF_curr_exp_sEMD=IF_curr_exp_sEMD, Izhikevich=Izhikevich)
state = simulator.state
state.builder = compile_state


def list_standard_models():
    """The standard cell types this front end offers (not the refused ones)."""
    return [c.__name__ for c in CELLS]

