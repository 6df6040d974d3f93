"""Size limits checked before anything is allocated.

A mistyped shape (``[100000000]``) or a corrupt file header must give an
error that states the size and the limit, not a ``MemoryError`` from deep
inside numpy after the machine has started swapping. The limits are far
above the sP network (24,620 neurons, ~170,000 synapses) and the real
recordings; raise them for a bigger model with an environment variable or the
``snn-compile`` flags ``--max-neurons``, ``--max-synapses``, ``--max-events``:

=========================  =====================  ============================
limit                      default                environment variable
=========================  =====================  ============================
neurons in one network     10,000,000             ``SNN_COMPILE_MAX_NEURONS``
synapses of one projection 100,000,000            ``SNN_COMPILE_MAX_SYNAPSES``
events in one file/array   300,000,000            ``SNN_COMPILE_MAX_EVENTS``
=========================  =====================  ============================
"""

from __future__ import annotations

import os

DEFAULTS = {"neurons": 10_000_000, "synapses": 100_000_000, "events": 300_000_000}
_ENV = {k: f"SNN_COMPILE_MAX_{k.upper()}" for k in DEFAULTS}
_FLAG = {k: f"--max-{k}" for k in DEFAULTS}


def limit(kind: str) -> int:
    """The current limit of ``kind`` (neurons, synapses, events): its environment variable, else the default."""
    text = os.environ.get(_ENV[kind])
    if text:
        try:
            value = int(float(text))
        except ValueError:
            value = 0
        if value > 0:
            return value
    return DEFAULTS[kind]


def set_limit(kind: str, value: int) -> None:
    """Raise (or lower) a limit for this process and the processes it starts."""
    if int(value) < 1:
        raise ValueError(f"a {kind} limit must be >= 1, got {value}")
    os.environ[_ENV[kind]] = str(int(value))


def how_to_raise(kind: str) -> str:
    return f"if this size is meant, raise the limit: {_FLAG[kind]} N or {_ENV[kind]}=N"


def over(kind: str, n: int) -> bool:
    return n > limit(kind)
