"""PyNN's Projection over the front end's state: PyNN's own connectors decide the connections (with the
script's seeded RNGs), and the projection keeps them as arrays — pre and post indices in its own pre and
post (Population, PopulationView or Assembly), weight and delay per synapse — until the build turns
them into IR projections between whole populations (:mod:`pynn_io.build`)."""

from __future__ import annotations

import numpy as np
from pyNN import common
from pyNN.connectors import FromListConnector, OneToOneConnector
from pyNN.space import Space

from . import simulator
from .cells import StaticSynapse
from .errors import PyNNError, Refused, script_line


class Connection(common.Connection):
    """One synapse, as ``Projection.__iter__`` and ``__getitem__`` give it."""

    def __init__(self, projection, k):
        self.projection, self.k = projection, k

    @property
    def presynaptic_index(self):
        return int(self.projection._pre[self.k])

    @property
    def postsynaptic_index(self):
        return int(self.projection._post[self.k])

    @property
    def weight(self):
        return float(self.projection._weight[self.k])

    @weight.setter
    def weight(self, value):
        simulator.state.declare(f"setting a weight of projection {self.projection.label!r}")
        self.projection._weight[self.k] = value
        self.projection._check_weights()

    @property
    def delay(self):
        return float(self.projection._delay[self.k])

    @delay.setter
    def delay(self, value):
        simulator.state.declare(f"setting a delay of projection {self.projection.label!r}")
        self.projection._delay[self.k] = value

    def as_tuple(self, *names):
        return tuple(getattr(self, n) for n in names)


class Projection(common.Projection):
    __doc__ = common.Projection.__doc__
    _simulator = simulator
    _static_synapse_class = StaticSynapse

    def __init__(self, presynaptic_population, postsynaptic_population, connector, synapse_type=None,
                 source=None, receptor_type=None, space=Space(), label=None):
        state = simulator.state
        if synapse_type is not None and not isinstance(synapse_type, StaticSynapse):
            raise Refused(f"synapse type {type(synapse_type).__name__}: the IR's synapses are static",
                          fix="use sim.StaticSynapse(weight=..., delay=...)")
        receptors = postsynaptic_population.receptor_types
        if receptor_type not in (None, "default") and receptor_type not in receptors:
            raise PyNNError(f"receptor {receptor_type!r} does not exist on {postsynaptic_population.label!r} "
                            f"({postsynaptic_population.celltype})" if hasattr(postsynaptic_population, "celltype")
                            else f"receptor {receptor_type!r} does not exist on {postsynaptic_population.label!r}",
                            fix=f"its receptors are: {', '.join(receptors) or 'none (a spike source)'}")
        if source not in (None, "spikes"):
            raise Refused(f"projection source {source!r}: only spikes are transmitted", fix="leave source unset")
        state.declare("creating a projection")
        self._where = script_line()
        chunks = {"pre": [], "post": [], "weight": [], "delay": []}
        self._chunks = chunks
        #: (positive, negative) receptor where the weights' signs choose it (sPyNNaker's PoolDenseConnector)
        self._split_receptors = None
        common.Projection.__init__(self, presynaptic_population, postsynaptic_population, connector,
                                   synapse_type, source, receptor_type, space, label)
        if isinstance(connector, OneToOneConnector) and self.pre.size == self.post.size == 1:
            self._connect_one_to_one()  # PyNN 0.13.0's OneToOneConnector fails on 1 -> 1 with numpy >= 2.1
        elif not (type(connector) is FromListConnector and self._connect_from_list(connector)):  # not FromFile's
            connector.connect(self)
        self._pre, self._post, self._weight, self._delay = (
            np.concatenate(chunks[k]) if chunks[k] else np.zeros(0, np.int64 if k in ("pre", "post") else float)
            for k in ("pre", "post", "weight", "delay"))
        del self._chunks
        self._check_weights()
        state.projections.append(self)

    def _convergent_connect(self, presynaptic_indices, postsynaptic_index, location_selector=None,
                            **connection_parameters):
        if location_selector is not None:
            raise Refused("a location_selector: multicompartment neurons are not modelled",
                          fix="connect point neurons")
        pre = np.asarray(presynaptic_indices, dtype=np.int64).reshape(-1)
        n = len(pre)
        chunks = self._chunks
        chunks["pre"].append(pre)
        chunks["post"].append(np.full(n, int(postsynaptic_index), dtype=np.int64))
        for k in ("weight", "delay"):
            chunks[k].append(np.broadcast_to(np.asarray(connection_parameters[k], dtype=np.float64), (n,)).copy())

    def _connect_from_list(self, connector) -> bool:
        """A FromListConnector's rows taken whole, where its columns or plain numbers give every weight and
        delay (PyNN's own loop translates a parameter set per post neuron: seconds for a deployment's lists);
        False where PyNN's loop must draw them (a RandomDistribution default)."""
        names = tuple(connector.column_names)
        space = self.synapse_type.parameter_space
        plain = {k: space[k].base_value for k in ("weight", "delay") if k not in names}
        if connector.location_selector is not None or not set(names) <= {"weight", "delay"} or \
                not all(isinstance(v, (int, float, np.number)) for v in plain.values()):
            return False
        rows = np.asarray(connector.conn_list, dtype=np.float64).reshape(-1, 2 + len(names))
        for col, end, size in ((0, "source", self.pre.size), (1, "target", self.post.size)):
            idx = rows[:, col]
            if len(idx) and (idx.min() < 0 or idx.max() >= size or np.any(idx != np.round(idx))):
                raise PyNNError(f"FromListConnector: a {end} index is not a whole number in 0..{size - 1}",
                                fix=f"give {end} indices of the projection's {'pre' if col == 0 else 'post'} neurons")
        rows = rows[np.argsort(rows[:, 1], kind="stable")]  # by target, as PyNN's loop connects them
        n = len(rows)
        columns = {k: rows[:, 2 + names.index(k)] if k in names else np.full(n, float(plain[k]))
                   for k in ("weight", "delay")}
        self._chunks["pre"].append(rows[:, 0].astype(np.int64))
        self._chunks["post"].append(rows[:, 1].astype(np.int64))
        self._chunks["weight"].append(columns["weight"])
        self._chunks["delay"].append(columns["delay"])
        return True

    def _connect_arrays(self, pre, post, weight, delay):
        """Connections given whole (a connector of the front end's own): indices in the projection's pre and post."""
        for k, a in (("pre", pre), ("post", post), ("weight", weight), ("delay", delay)):
            self._chunks[k].append(np.asarray(a, dtype=np.int64 if k in ("pre", "post") else np.float64))

    def _connect_one_to_one(self):
        space = self.synapse_type.native_parameters
        space.shape = (1, 1)
        space.evaluate(simplify=True)
        self._convergent_connect(np.zeros(1, np.int64), 0, **{k: np.ravel(v)[0] for k, v in space.items()})

    def receptor_groups(self):
        """(receptor, selection) of the synapses: all onto ``receptor_type``, or by the weight's sign."""
        if self._split_receptors is None:
            return [(self.receptor_type, np.ones(len(self._weight), bool))]
        positive, negative = self._split_receptors
        return [(positive, self._weight > 0), (negative, self._weight < 0)]

    def _check_weights(self):
        w = self._weight
        if not np.isfinite(w).all():
            raise PyNNError(f"projection {self.label!r}: weights must be finite numbers", fix="check the weights")
        if self._split_receptors is not None:
            return  # each sign onto its own receptor
        if (w < 0).any() and (w > 0).any():
            raise PyNNError(f"projection {self.label!r}: weights of both signs",
                            fix="split it into an excitatory and an inhibitory projection")
        if (w < 0).any() and not self.receptor_type.startswith("inhibitory"):
            raise PyNNError(f"projection {self.label!r}: negative weights onto the {self.receptor_type!r} receptor",
                            fix="weights are magnitudes; inhibition is receptor_type='inhibitory'")

    def __len__(self):
        return len(self._pre)

    def __getitem__(self, i):
        return Connection(self, i)

    @property
    def connections(self):
        return [Connection(self, k) for k in range(len(self))]

    def _set_attributes(self, parameter_space):
        simulator.state.declare(f"setting {', '.join(parameter_space.keys())} of projection {self.label!r}")
        parameter_space.evaluate(mask=(slice(None), slice(None)))
        for name, value in parameter_space.items():
            if name not in ("weight", "delay"):
                raise Refused(f"projection attribute {name!r}: static synapses have weight and delay only",
                              fix="set weight or delay")
            full = np.broadcast_to(np.asarray(value, dtype=np.float64), (self.pre.size, self.post.size))
            values = full[self._pre, self._post]
            keep = ~np.isnan(values)
            target = self._weight if name == "weight" else self._delay
            target[keep] = values[keep]
        self._check_weights()

    def _get_attributes_as_arrays(self, names, multiple_synapses="sum"):
        op = common.Projection.MULTI_SYNAPSE_OPERATIONS[multiple_synapses]
        out = []
        for name in names:
            name = name[:-1] if name.endswith("s") else name
            values = np.full((self.pre.size, self.post.size), np.nan)
            for i, j, v in zip(self._pre, self._post, self._weight if name == "weight" else self._delay):
                values[i, j] = v if np.isnan(values[i, j]) else op(values[i, j], v)
            out.append(values)
        return out
