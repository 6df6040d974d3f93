"""A test's PyNN function run on pyNN.nest in a fresh interpreter.

NEST's kernel, once loaded into the test process, breaks SDL (pygame's display then segfaults in a later
test), so the tests that compare with NEST hand it the function by name: ``on_nest(__file__, "_fn", *args)``
imports the test module in a child process, calls ``_fn(pyNN.nest, *args, **kwargs)`` and returns its result.
"""

import importlib.util
import pickle
import subprocess
import sys

import pytest

_CHILD = """
import importlib.util, pickle, sys
sys.path.insert(0, {folder!r})
spec = importlib.util.spec_from_file_location("nest_peer_module", {path!r})
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
import pyNN.nest as nest
args, kwargs = pickle.load(sys.stdin.buffer)
result = getattr(module, {function!r})(nest, *args, **kwargs)
sys.stdout.buffer.write(b"\\0RESULT\\0" + pickle.dumps(result))
"""


def on_nest(test_file, function: str, *args, **kwargs):
    if importlib.util.find_spec("nest") is None:
        pytest.skip("nest-simulator is not installed (the test extra has it)")
    from pathlib import Path

    path = Path(test_file).resolve()
    code = _CHILD.format(folder=str(path.parent), path=str(path), function=function)
    done = subprocess.run([sys.executable, "-c", code], input=pickle.dumps((args, kwargs)), capture_output=True,
                          timeout=600)
    if done.returncode or b"\0RESULT\0" not in done.stdout:
        raise AssertionError(f"{function} on pyNN.nest failed:\n{done.stderr.decode(errors='replace')[-3000:]}")
    return pickle.loads(done.stdout.split(b"\0RESULT\0", 1)[1])
