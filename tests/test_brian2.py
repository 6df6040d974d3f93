"""The Brian2 backend against the reference: spike-identical, runtime and C++ standalone."""

import numpy as np
import pytest

pytest.importorskip("brian2")

from backends.brian2 import Brian2Program  # noqa: E402
from conftest import EQUIVALENCE_INPUTS as INPUTS  # noqa: E402
from conftest import run_in_packages  # noqa: E402
from events.synthetic import moving_disc  # noqa: E402
from snn_graph import GraphError  # noqa: E402

NAMES = list(INPUTS)
DURATION = max(d for _, d in INPUTS.values())


def streams():
    """All equivalence inputs as one batch (one network build and, standalone, one compilation)."""
    return [INPUTS[n][0] for n in NAMES]


def assert_identical(got, reference_recordings):
    for name, rec in zip(NAMES, got):
        want = reference_recordings[name].window(0, int(INPUTS[name][1]))
        mine = rec.window(0, int(INPUTS[name][1]))
        for pop in want.spikes:
            assert np.array_equal(want.times(pop), mine.times(pop)), (name, pop)
            assert np.array_equal(want.indices(pop), mine.indices(pop)), (name, pop)
        assert sum(want.counts().values()) > 10_000


def test_runtime_numpy_is_spike_identical(pinball_graph, reference_recordings):
    got = Brian2Program(pinball_graph, device="runtime", codegen="numpy", batch=len(NAMES)).run(streams(), DURATION)
    assert_identical(got, reference_recordings)


def held_while(run, lock: str):
    """``run()`` in a thread, and whether the lock file ``lock`` was held by another process meanwhile
    (asked every 20 ms, each time without waiting)."""
    from concurrent.futures import ThreadPoolExecutor, wait

    from brian2.utils.filelock import FileLock, Timeout

    held = False
    probe = FileLock(lock)
    with ThreadPoolExecutor(1) as pool:
        running = pool.submit(run)
        while not wait([running], timeout=0.02).done:
            try:
                probe.acquire(timeout=0)
                probe.release()
            except Timeout:
                held = True
        return running.result(), held


def test_cpp_standalone_is_spike_identical_and_reuses_its_compiled_project(pinball_graph, reference_recordings):
    """Spike-identical; and a new input of the same network, of another duration, rebuilds main.cpp at most
    (the duration lives there): no code object is compiled again, and the new run is spike-identical too.
    That run holds the project's lock: two processes on one project (test workers, parallel sweeps) would
    write one folder's sources, objects and results at once."""
    from backends.brian2.program import project_dir, project_lock

    prog = Brian2Program(pinball_graph, device="cpp_standalone", batch=len(NAMES))
    assert_identical(prog.run(streams(), DURATION), reference_recordings)  # compiles if the cache is cold
    directory = project_dir(pinball_graph, len(NAMES))
    objects = sorted((directory / "code_objects").glob("*.o"))
    before = {p: p.stat().st_mtime_ns for p in objects}
    # other input order, other duration
    again, locked = held_while(lambda: prog.run(streams()[::-1], DURATION + 10.0), str(project_lock(directory)))
    assert locked
    assert len(objects) > 50
    assert {p: p.stat().st_mtime_ns for p in objects} == before
    assert_identical(again[::-1], reference_recordings)


def test_runtime_streaming_equals_one_run(pinball_graph):
    events, duration = moving_disc(270, 1000)
    prog = Brian2Program(pinball_graph)
    whole = prog.run(events, duration)
    assert sum(whole.counts().values()) > 5000
    assert run_in_packages(prog, events, duration, seed=11).same_spikes(whole)


def test_standalone_refuses_streaming_and_bad_options_are_clear(pinball_graph):
    prog = Brian2Program(pinball_graph, device="cpp_standalone")
    prog.t = 5  # as after a first package
    with pytest.raises(GraphError, match="whole recording at once"):
        prog.step(None, 1.0)
    with pytest.raises(GraphError, match="unknown Brian2 device"):
        Brian2Program(pinball_graph, device="genn")
    with pytest.raises(GraphError, match="unknown Brian2 code generation"):
        Brian2Program(pinball_graph, codegen="fortran")




def test_make_runs_one_compiler_per_cpu_unless_told(monkeypatch):
    """Unlimited, make starts every code object's compiler at once (the pinball project has 206 of them);
    SNN_COMPILE_MAKE_JOBS overrides the CPU count, 0 is make's unlimited -j, anything else is refused."""
    import os

    from backends.brian2.program import make_jobs

    monkeypatch.delenv("SNN_COMPILE_MAKE_JOBS", raising=False)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 2})
    assert make_jobs() == ["-j", "3"]
    monkeypatch.setenv("SNN_COMPILE_MAKE_JOBS", "8")
    assert make_jobs() == ["-j", "8"]
    monkeypatch.setenv("SNN_COMPILE_MAKE_JOBS", "0")
    assert make_jobs() == ["-j"]
    monkeypatch.setenv("SNN_COMPILE_MAKE_JOBS", "two")
    with pytest.raises(GraphError, match="SNN_COMPILE_MAKE_JOBS must be a whole number of jobs, got 'two'"):
        make_jobs()


@pytest.mark.filterwarnings("ignore:.*outside the run:UserWarning")
def test_a_bad_make_job_count_is_refused_before_the_build_starts(pinball_graph, monkeypatch):
    """Refused in this process, with its fix, not as the tail of the build worker's traceback."""
    monkeypatch.setenv("SNN_COMPILE_MAKE_JOBS", "-1")
    with pytest.raises(GraphError, match="SNN_COMPILE_MAKE_JOBS must be a whole number") as e:
        Brian2Program(pinball_graph, device="cpp_standalone").run(streams()[0], 5.0)
    assert "Traceback" not in str(e.value) and "build or run failed" not in str(e.value)
