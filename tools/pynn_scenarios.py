"""Run PyNN 0.13.0's own system scenarios against PyNN backends and classify each result.

The scenarios (``test/system/scenarios`` of PyNN's sdist, downloaded once with pip into ``.cache/pynn-0.13.0/``)
run in-process under pytest, each against every ``--sim`` spec:

* ``--sim nest`` / ``--sim mock`` / ``--sim NAME``: the module ``pyNN.NAME``; only the scenarios that
  declare NAME in their ``@run_with_simulators(...)`` run, the others are ``not declared``;
* ``--sim snn:TARGET``: ``snn_compile.pynn``, whose ``setup`` gets ``target=TARGET``; every scenario runs.

Each (scenario, spec) is ``passed``, ``skipped`` (pytest skip), ``refused`` (a ``snn_graph.errors.GraphError``:
a feature the backend does not support), ``wrong`` (an assertion failed), ``crash`` (any other exception, or
running past ``--timeout`` seconds) or ``not declared``. A hang in C code, which the alarm cannot interrupt,
ends the whole process 30 s later (faulthandler prints where; no outputs are written).

    .venv/bin/python tools/pynn_scenarios.py                              # nest and snn:reference
    .venv/bin/python tools/pynn_scenarios.py --sim nest --sim mock --markdown /tmp/pynn_scen_nest.md
    .venv/bin/python tools/pynn_scenarios.py --sim snn:torch --only test_electrodes --json out.json --strict

Progress goes to stderr, one line per run. Exits 0; with ``--strict``, 1 when an ``snn:*`` spec has a
``wrong`` or a ``crash`` (or a scenario module fails to import); 2 when the scenarios cannot be obtained.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import functools
import importlib
import io
import json
import os
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
import traceback
from pathlib import Path
from typing import NoReturn

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # snn_graph, snn_compile
from snn_graph.errors import GraphError  # noqa: E402

CACHE = ROOT / ".cache" / "pynn-0.13.0"
PIP = ["pip", "download", "pyNN==0.13.0", "--no-binary", ":all:", "--no-deps", "-d"]
OUTCOMES = ("passed", "refused", "wrong", "crash", "skipped", "not declared")
WRONG = (AssertionError, pytest.fail.Exception)  # numpy.testing's too; pytest.fail: e.g. DID NOT RAISE
GRACE_S = 30


class ScenarioTimeout(Exception):
    """Raised by SIGALRM in a scenario that runs past --timeout."""


def fail(message: str) -> NoReturn:
    print(f"pynn_scenarios: {message}", file=sys.stderr)
    sys.exit(2)


def scenarios_folder(cache: Path = CACHE) -> Path:
    """The extracted ``test/system/scenarios`` folder, downloading and extracting the sdist on first use."""
    found = next(cache.glob("*/test/system/scenarios/fixtures.py"), None)
    if found:
        return found.parent
    sdist = next(cache.glob("*.tar.gz"), None)
    if sdist is None:
        done = subprocess.run([sys.executable, "-m", *PIP, str(cache)], capture_output=True, text=True)
        sdist = next(cache.glob("*.tar.gz"), None)
        if done.returncode or sdist is None:
            why = (done.stderr.strip().splitlines() or ["no output"])[-1]
            fail(f"cannot download the PyNN 0.13.0 sdist ({why}); fix: reach the package index, "
                 f"or run `{' '.join(PIP)} {cache}` where you can")
    try:
        with tarfile.open(sdist) as tar:
            wanted = [m for m in tar.getmembers() if "/test/system/scenarios/" in m.name]
            tar.extractall(cache, members=wanted, filter="data")
    except (tarfile.TarError, OSError) as error:
        fail(f"cannot extract {sdist} ({type(error).__name__}); fix: delete {cache} and rerun")
    found = next(cache.glob("*/test/system/scenarios/fixtures.py"), None)
    return found.parent if found else fail(f"{sdist} holds no test/system/scenarios; fix: delete {cache} and rerun")


class Simulator:
    """What a scenario gets as ``sim``: the backend module, imported on first use, with ``snn:T``'s target."""

    def __init__(self, spec: str):
        self.spec = spec
        self.target = spec.removeprefix("snn:") if spec.startswith("snn:") else None
        self.__name__ = "snn_compile.pynn" if self.target is not None else f"pyNN.{spec}"

    def __str__(self) -> str:
        return self.__name__ if self.target is None else f"{self.__name__}[target={self.target}]"

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        module = self.module()
        if name == "setup" and self.target is not None:
            return functools.partial(module.setup, target=self.target, dialect="pynn")  # the scenarios are PyNN's
        return getattr(module, name)

    def module(self):
        try:
            return importlib.import_module(self.__name__)
        except ModuleNotFoundError as error:  # the backend itself is absent: skip, as PyNN's fixtures do
            if error.name not in (self.__name__, self.__name__.rpartition(".")[0]):
                raise
            pytest.skip(str(error))


def install(folder: Path, specs: list[str]) -> None:
    """Import ``scenarios.fixtures`` as pytest will, and make its decorator parametrize with ``specs`` instead,
    keeping the simulators each scenario declared on the function."""
    sys.path.insert(0, str(folder.parent))
    fixtures = importlib.import_module(f"{folder.name}.fixtures")
    params = [pytest.param(Simulator(spec), id=spec) for spec in specs]

    def run_with_simulators(*names):
        def decorate(function):
            function.declared_simulators = names
            return pytest.mark.parametrize("sim", params)(function)
        return decorate

    fixtures.run_with_simulators = run_with_simulators


def short(path: str) -> str:
    """``path`` from the project, site-packages or the scenarios folder on."""
    for root in (str(ROOT) + "/", "site-packages/", "/scenarios/"):
        path = path.rpartition(root)[2] if root in path else path
    return path


def frame(tb, within: Path | None = None) -> str:
    """``file:line`` of the innermost traceback frame (within ``within`` if given)."""
    frames = [f for f in traceback.extract_tb(tb) if f.filename != __file__  # not the Simulator's forwarding
              and (within is None or f.filename.startswith(str(within)))]
    return f"{short(frames[-1].filename)}:{frames[-1].lineno}" if frames else "?"


def lines(message: object) -> list[str]:
    return [line for line in str(message).strip().splitlines() if line.strip()] or [""]


def classify(excinfo, folder: Path, timeout: float) -> tuple[str, str]:
    """(outcome, detail) of a scenario that raised."""
    error = excinfo.value
    if isinstance(error, pytest.skip.Exception):
        return "skipped", error.msg
    if isinstance(error, GraphError):
        return "refused", f"{lines(error.what)[0]} @ {short(str(error.where)) or frame(excinfo.tb, folder)}"
    if isinstance(error, WRONG):
        return "wrong", f"{lines(error)[0] or type(error).__name__} @ {frame(excinfo.tb, folder)}"
    if isinstance(error, ScenarioTimeout):
        return "crash", f"timeout after {timeout:g} s @ {frame(excinfo.tb)}"
    return "crash", f"{': '.join(filter(None, (type(error).__name__, lines(error)[-1])))} @ {frame(excinfo.tb)}"


def scenario_id(item) -> str:
    return f"{item.module.__name__.rpartition('.')[2]}::{item.originalname}"


class Recorder:
    """The pytest plugin: keeps what should run, arms the timeout, and classifies and times each run."""

    def __init__(self, folder: Path, specs: list[str], only: str, timeout: float):
        self.folder, self.specs, self.only, self.timeout = folder, specs, only, timeout
        self.scenarios: dict[str, tuple[str, ...]] = {}  # id -> the simulators it declared
        self.rows: list[dict] = []
        self.errors: list[str] = []  # scenario modules that failed to import
        self.excinfo = None  # the current run's first failure
        self.progress = os.fdopen(os.dup(2), "w", buffering=1)  # stderr that pytest's capture leaves alone

    def row(self, item, outcome: str, detail: str = "", seconds: float = 0.0) -> None:
        sim = item.callspec.params["sim"]
        self.rows.append({"scenario": scenario_id(item), "declared": list(item.function.declared_simulators),
                          "spec": sim.spec, "outcome": outcome, "detail": detail, "seconds": round(seconds, 3)})

    def pytest_collectreport(self, report):
        if report.failed:
            self.errors.append(f"{report.nodeid}: {report.longreprtext.strip().splitlines()[-1]}")
            print(f"collection error {self.errors[-1]}", file=self.progress)

    def pytest_collection_modifyitems(self, items):
        keep = []
        for item in items:
            declared = getattr(item.function, "declared_simulators", None)
            if declared is None or self.only not in scenario_id(item):
                continue  # not a scenario (no @run_with_simulators), or filtered out
            self.scenarios[scenario_id(item)] = declared
            sim = item.callspec.params["sim"]
            if sim.target is None and sim.spec not in declared:
                self.row(item, "not declared")
            else:
                keep.append(item)
        items[:] = keep

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_protocol(self, item):
        self.excinfo, start = None, time.perf_counter()
        result = yield
        seconds = time.perf_counter() - start
        outcome, detail = classify(self.excinfo, self.folder, self.timeout) if self.excinfo else ("passed", "")
        self.row(item, outcome, detail, seconds)
        print(f"{scenario_id(item)} [{item.callspec.id}] {outcome} {seconds:.1f}s", file=self.progress)
        return result

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_call(self):
        signal.setitimer(signal.ITIMER_REAL, self.timeout)
        faulthandler.dump_traceback_later(self.timeout + GRACE_S, exit=True, file=self.progress)
        try:
            return (yield)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            faulthandler.cancel_dump_traceback_later()

    def pytest_runtest_makereport(self, call):
        if call.excinfo is not None and self.excinfo is None:
            self.excinfo = call.excinfo


def on_alarm(signum, frame):
    raise ScenarioTimeout()


def run(recorder: Recorder, collect_only: bool) -> None:
    """pytest.main on the scenarios folder, ignoring any surrounding pytest configuration, in a scratch cwd."""
    args = [str(recorder.folder), "-q", "-c", os.devnull, "--rootdir", str(recorder.folder.parent),
            "-p", "no:cacheprovider"] + (["--collect-only"] if collect_only else [])
    signal.signal(signal.SIGALRM, on_alarm)
    # pytest's report is kept out of sight (disabling its terminal plugin instead empties assertion messages)
    report = io.StringIO()
    with tempfile.TemporaryDirectory() as scratch, contextlib.chdir(scratch), contextlib.redirect_stdout(report):
        code = pytest.main(args, plugins=[recorder])  # in a scratch cwd: scenarios write files to it
    if code in (pytest.ExitCode.INTERNAL_ERROR, pytest.ExitCode.USAGE_ERROR):
        fail(f"pytest could not run the scenarios (exit {int(code)}): {lines(report.getvalue())[-1]}")


def cell(row: dict) -> str:
    outcome, detail = row["outcome"], row["detail"]
    shown = detail.partition(":")[0] if outcome == "crash" and "timeout" not in detail else detail.partition(" @ ")[0]
    text = f"{outcome}: {shown[:80].rstrip()}" if shown else outcome
    return text.replace("|", "\\|")


def markdown(recorder: Recorder, wall_s: float) -> str:
    """Scenario x spec table, then per spec the totals and the time its runs took."""
    specs, at = recorder.specs, {(r["scenario"], r["spec"]): r for r in recorder.rows}
    out = ["| scenario | declares | " + " | ".join(specs) + " |", "|---" * (len(specs) + 2) + "|"]
    for sid, declared in recorder.scenarios.items():
        cells = " | ".join(cell(at[sid, s]) if (sid, s) in at else "" for s in specs)  # absent: interrupted
        out.append(f"| `{sid}` | {', '.join(declared)} | {cells} |")
    out.append("")
    for spec in specs:
        mine = [r for r in recorder.rows if r["spec"] == spec]
        counts = " / ".join(f"{sum(r['outcome'] == o for r in mine)} {o}" for o in OUTCOMES)
        out.append(f"- **{spec}**: {counts}; {sum(r['seconds'] for r in mine):.1f} s")
    out += [f"- collection error: {error}" for error in recorder.errors] + [f"\nWall time {wall_s:.1f} s.", ""]
    return "\n".join(out)


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim", action="append", metavar="SPEC",
                        help="nest, mock, any pyNN.NAME, or snn:TARGET; repeatable (default: nest, snn:reference)")
    parser.add_argument("--only", default="", metavar="PATTERN", help="run the scenarios whose id contains this")
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per scenario run (default 120)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the rows as JSON")
    parser.add_argument("--markdown", type=Path, metavar="PATH", help="write the scenario x spec table")
    parser.add_argument("--list", action="store_true", help="list the scenarios and what they declare, run none")
    parser.add_argument("--strict", action="store_true", help="exit 1 if an snn:* spec has a wrong or a crash")
    args = parser.parse_args(argv)
    args.sim = list(dict.fromkeys(args.sim or ["nest", "snn:reference"]))
    for spec in args.sim:
        if spec in ("snn:", "") or (":" in spec and not spec.startswith("snn:")):
            parser.error(f"--sim {spec!r}: expected a pyNN backend name (nest, mock) or snn:TARGET")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    folder = scenarios_folder()
    install(folder, args.sim)
    recorder, start = Recorder(folder, args.sim, args.only, args.timeout), time.perf_counter()
    run(recorder, collect_only=args.list)
    if not recorder.scenarios:
        fail(f"no scenario matched {args.only!r}" if args.only else f"no scenario collected from {folder}")
    if args.list:
        for sid, declared in recorder.scenarios.items():
            print(f"{sid}  declares: {', '.join(declared)}")
        return 0
    order = {sid: i for i, sid in enumerate(recorder.scenarios)}
    recorder.rows.sort(key=lambda r: (order[r["scenario"]], args.sim.index(r["spec"])))
    if args.json:
        args.json.write_text(json.dumps(recorder.rows, indent=1) + "\n")
    if args.markdown:
        args.markdown.write_text(markdown(recorder, time.perf_counter() - start))
    bad = [r for r in recorder.rows if r["spec"].startswith("snn:") and r["outcome"] in ("wrong", "crash")]
    return 1 if args.strict and (bad or recorder.errors) else 0


if __name__ == "__main__":
    sys.exit(main())
