"""Event data: the camera's output as the networks take it.

Readers and writers of every event-file format (``files``, ``formats``),
packaging into CTI / constant-count / AECP packages (``packaging``) and
synthetic stimuli (``synthetic``). The event array itself (the tonic-style
dtype ``x, y, t [µs], p``) is the ``Program``'s input contract and is defined
in ``snn_graph.program``; it is re-exported here. May import: ``snn_graph``.
"""

from snn_graph.program import EVENT_DTYPE, check_events, make_events

__all__ = ["EVENT_DTYPE", "check_events", "make_events"]
