"""A test's PyNN function run on pyNN.nest in a fresh interpreter.

NEST's kernel, once loaded into the test process, breaks SDL (pygame's display then segfaults in a later
test), so the tests that compare with NEST hand it the function by name: ``on_nest(__file__, "_fn", *args)``
imports the test module in a child process (tests/nest_child.py), calls ``_fn(pyNN.nest, *args, **kwargs)``
and returns its result.
"""

import importlib.metadata
import pickle
import subprocess
import sys
from pathlib import Path

import pytest


def on_nest(test_file, function: str, *args, **kwargs):
    try:  # the distribution nest-simulator installs the module nest (tests/nest_child.py imports it)
        importlib.metadata.version("nest-simulator")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("nest-simulator is not installed (the test extra has it)")
    child = Path(__file__).with_name("nest_child.py")
    done = subprocess.run([sys.executable, str(child), str(Path(test_file).resolve()), function],
                          input=pickle.dumps((args, kwargs)), capture_output=True, timeout=600)
    if done.returncode or b"\0RESULT\0" not in done.stdout:
        raise AssertionError(f"{function} on pyNN.nest failed:\n{done.stderr.decode(errors='replace')[-3000:]}")
    return pickle.loads(done.stdout.split(b"\0RESULT\0", 1)[1])
