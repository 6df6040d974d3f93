"""The child process of tests/nest_peer.py: imports NEST (the nest-simulator distribution, pinned for the
tests), then runs the named function of a test module on pyNN.nest and writes its pickled result."""

import importlib.util
import pickle
import sys
from pathlib import Path

import nest  # noqa: F401 - the nest-simulator wheel; pyNN.nest drives its kernel
import pyNN.nest


def main(path: str, function: str) -> None:
    sys.path.insert(0, str(Path(path).parent))
    spec = importlib.util.spec_from_file_location("nest_peer_module", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    args, kwargs = pickle.load(sys.stdin.buffer)
    result = getattr(module, function)(pyNN.nest, *args, **kwargs)
    sys.stdout.buffer.write(b"\0RESULT\0" + pickle.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
