"""atheris: the live-protocol parsers on arbitrary datagrams (``make fuzz``): the host's view of the wire
protocol (``closed_loop.actuators.decode``), the flipper board's (``firmware/main.py``, with a stand-in
``machine``) and the SpiNNaker bridge's host datagrams (a generated deployment's ``LiveBridge``)."""

import importlib.util
import sys
import tempfile
import types
from pathlib import Path

import atheris

from _harness import ROOT, run

with atheris.instrument_imports(include=["closed_loop"]):
    from closed_loop.actuators import decode, encode


def _firmware():
    class PWM:
        def __init__(self, pin, freq=None, duty=None):
            pass

        def duty(self, value=None):
            return 0

    sys.modules["machine"] = types.SimpleNamespace(Pin=lambda *a, **k: None, PWM=PWM)
    sys.modules["network"] = types.SimpleNamespace()
    fw = ROOT / "firmware"
    spec = importlib.util.spec_from_file_location("config", fw / "config.py")
    cfg = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cfg)
    sys.modules["config"] = cfg
    spec = importlib.util.spec_from_file_location("flipper_main", fw / "main.py")
    main = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(main)
    # loaded from a path, not imported: instrument the protocol functions for coverage one by one
    main.parse = atheris.instrument_func(main.parse)
    for name in ("handle", "tick"):
        setattr(main.Flippers, name, atheris.instrument_func(getattr(main.Flippers, name)))
    return main.make_flippers(cfg)


def _bridge():
    from backends.spinnaker import write_deployment
    from pinball_model import load_pinball

    script = write_deployment(load_pinball(), Path(tempfile.mkdtemp(prefix="fuzz-bridge-")) / "d")
    spec = importlib.util.spec_from_file_location("deploy", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name in ("check", "handle"):
        setattr(mod.LiveBridge, name, atheris.instrument_func(getattr(mod.LiveBridge, name)))

    class Sink:
        def send_spikes(self, label, ids):
            pass

    return mod.LiveBridge(Sink(), in_port=0, out_port=1)


FLIPPERS, BRIDGE, NOW = _firmware(), _bridge(), [0]


def test_one_input(data: bytes) -> None:
    m = decode(data)
    if m is not None:
        assert decode(encode(m["seq"], m["flipper"], m["action"], m["hold_ms"])) is not None
    NOW[0] += 7
    reply = FLIPPERS.handle(data, NOW[0])
    FLIPPERS.tick(NOW[0])
    assert reply is None or reply.startswith(b"ACK ")
    label, ids = BRIDGE.check(data)
    assert (ids is None) == (label in ("short", "length", "source", "range"))
    BRIDGE.handle(data)


if __name__ == "__main__":
    run(test_one_input, {"up": b"SNN1 1 L UP 100\n", "ping": b"SNN1 2 PING\n", "down": b"SNN1 3 R DOWN\n",
                         "bridge": b"\x00\x00\x02\x00\x01\x00\x02\x00"})
