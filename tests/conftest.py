import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from snn_graph import LIF, TDE, Graph, OneToOne, Population, Projection, SpikeSource, make_events

ROOT = Path(__file__).resolve().parents[1]
# Results the tests compute (shared simulations, sPyNNaker reports) go to a temporary folder, never into the
# checkout; compiled Brian2 code stays in the project's build cache (.cache/brian2), as the project keeps it.
_OWN_CACHE = None if os.environ.get("SNN_COMPILE_CACHE") else tempfile.mkdtemp(prefix="snn-compile-test-cache-")
if _OWN_CACHE:
    os.environ["SNN_COMPILE_CACHE"] = _OWN_CACHE
# hypothesis keeps its own files (unicode tables, examples) out of the checkout too
os.environ.setdefault("HYPOTHESIS_STORAGE_DIRECTORY",
                      os.path.join(_OWN_CACHE or tempfile.gettempdir(), "hypothesis"))
# What a test run may leave in the checkout: the build cache, bytecode, pytest's own cache, the environments.
_MAY_CHANGE = {".git", ".venv", ".venv-lava", ".pytest_cache", "__pycache__", "mutants"}
#: compiled code and downloads the tests build and keep: Brian2's, the board oracle's ARM binaries, PyNN's sdist
_BUILD_CACHES = {".cache/brian2", ".cache/board_oracle", ".cache/pynn-0.13.0"}


def _checkout_files() -> dict[str, tuple[int, int]]:
    out = {}
    for d, dirs, files in os.walk(ROOT):
        rel = Path(d).relative_to(ROOT)
        dirs[:] = [x for x in dirs if x not in _MAY_CHANGE and (rel / x).as_posix() not in _BUILD_CACHES]
        for f in files:
            st = (Path(d) / f).stat()
            out[(rel / f).as_posix()] = (st.st_mtime_ns, st.st_size)
    return out


#: the test files that take longest (Brian2 standalone builds, fresh installs, experiments, Lava, sPyNNaker),
#: longest first. They run first: on make test's two workers the short files then fill in beside them,
#: instead of two long files trailing at the end with one worker idle (clean clones: 903 s with the files in
#: name order, 891 s so)
SLOW_FIRST = ("test_brian2.py", "test_packaging.py", "test_reliability.py", "test_equivalence_small.py",
              "test_conformance.py", "test_lava.py", "test_spinnaker.py", "test_pynn_scenarios.py", "test_torch.py",
              "test_properties.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file keeps its own order


def pytest_sessionstart(session):
    from xdist import is_xdist_worker

    if not is_xdist_worker(session):  # the controller's look spans every worker's tests: once is enough
        session.config._checkout_before = _checkout_files()


def pytest_sessionfinish(session, exitstatus):
    """Tests never write into the checkout: any file they created or changed there fails the run."""
    if _OWN_CACHE:
        import shutil

        shutil.rmtree(_OWN_CACHE, ignore_errors=True)
    before = getattr(session.config, "_checkout_before", None)
    if before is None or os.environ.get("SNN_COMPILE_ALLOW_CHECKOUT_WRITES"):
        return
    after = _checkout_files()
    changed = sorted(k for k, v in after.items() if before.get(k) != v)
    if changed:
        print(f"\nthe tests wrote into the checkout ({len(changed)} file(s)): {', '.join(changed[:10])}"
              " -- write to tmp_path or the SNN_COMPILE_CACHE folder instead")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def events_at(steps_and_pixels, width=1):
    """Events at the start of the given (step, x) pairs, dt = 1 ms."""
    steps = np.array([s for s, _ in steps_and_pixels], dtype=np.int64)
    xs = np.array([x for _, x in steps_and_pixels], dtype=np.int64)
    return make_events(xs, np.zeros_like(xs), steps * 1000, np.ones_like(xs))


@pytest.fixture
def sources_to_tde():
    """Two one-neuron sources: 'fac' -> facilitation, 'trig' -> trigger of one TDE."""

    def make(weight=0.2, tau_trig=20.0, fac_delay=1.0, trig_delay=1.0):
        tde = TDE(cm=0.25, tau_m=10.0, tau_refrac=1.0, v_rest=-60.0, v_reset=-85.0, v_thresh=-50.0,
                  tau_syn_E=20.0, tau_syn_E2=tau_trig, tau_syn_I=20.0, scaling_factor=100.0)
        pops = {"fac": Population("fac", (1,), SpikeSource()), "trig": Population("trig", (1,), SpikeSource()),
                "tde": Population("tde", (1,), tde)}
        projs = [Projection("fac", "tde", OneToOne(), "facilitation", weight, fac_delay),
                 Projection("trig", "tde", OneToOne(), "trigger", weight, trig_delay)]
        return Graph(pops, projs)

    return make


def run_in_packages(program, events, duration, seed):
    """Reset, then feed ``events`` in packages of 1-17 ms through ``step()``; the joined recording."""
    from snn_graph import Recording

    program.reset()
    rng = np.random.default_rng(seed)
    parts, t = [], 0
    while t < duration:
        n = int(min(rng.integers(1, 18), duration - t))
        sel = (events["t"] >= t * 1000) & (events["t"] < (t + n) * 1000)
        parts.append(program.step(events[sel], float(n)))
        t += n
    return Recording.concatenate(parts)


def _equivalence_inputs():
    from pinball_model import DIRECTIONS
    from events.synthetic import crossings, noise_events

    inputs = {f"ball {a}": crossings(a) for a in DIRECTIONS}  # four passes, 200/500/1000/500 px/s: 2.27 s
    # dense enough (30 Hz per pixel) to drive every layer, DS populations and readouts included
    inputs["noise"] = (noise_events(30.0, 2000.0, seed=3), 2000.0)
    return inputs


EQUIVALENCE_INPUTS = _equivalence_inputs()


@pytest.fixture(scope="session")
def pinball_graph():
    from pinball_model import load_pinball

    return load_pinball()


@pytest.fixture(scope="session")
def reference_recordings(pinball_graph):
    """The reference's spikes on every equivalence input (computed once per test session)."""
    from backends.reference import ReferenceProgram

    prog = ReferenceProgram(pinball_graph)
    return {name: prog.run(ev, dur) for name, (ev, dur) in EQUIVALENCE_INPUTS.items()}
