"""``snn-compile``: inspect a network file or run it on a target."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from pathlib import Path

from snn_graph import GraphError, Recording, limits, load
from snn_graph.atomic import write_text

from . import TARGETS, compile
from .extras import VersionAction, run_command
from snn_graph.cache import provenance


def summary(graph) -> str:
    """Populations, projections and totals as plain-text tables."""
    lines = [f"network {graph.name!r}  dt = {graph.dt:g} ms", "",
             f"{'population':<16}{'shape':>10}  {'model':<12}{'neurons':>9}"]
    for name in graph.layer_order():
        p = graph.populations[name]
        lines.append(f"{name:<16}{'x'.join(map(str, p.shape)):>10}  {p.model.kind:<12}{p.size:>9,}")
    lines += ["", f"{'projection':<36}{'connector':<18}{'receptor':<14}{'synapses':>9}{'weight':>8}{'delay':>7}"]
    n_syn = 0
    for p in graph.projections:
        s = graph.expand(p)
        n_syn += len(s)
        delay = f"{p.delay:g}" if len(s) == 0 or s.delay.min() == s.delay.max() else \
            f"{s.delay.min()}-{s.delay.max()}"
        lines.append(f"{p.label:<36}{p.connector.kind:<18}{p.receptor:<14}{len(s):>9,}{p.weight:>8g}{delay:>7}")
    lines += ["", f"total: {len(graph.populations)} populations, {graph.n_neurons:,} neurons, "
                  f"{len(graph.projections)} projections, {n_syn:,} synapses"]
    return "\n".join(lines)


def _targets_help() -> str:
    return "targets: " + "; ".join(f"{t.name} ({t.description})" for t in TARGETS.values())


def target_flags() -> dict[str, tuple[list, str]]:
    """The targets' command-line options (``Option.flag`` in backends/__init__.py): flag name -> (the values
    any target takes, or None where an option takes others too, help naming each target's meaning)."""
    flags: dict[str, tuple[list, list]] = {}
    open_ = set()
    for t in TARGETS.values():
        for o in t.options:
            if o.flag:
                values, texts = flags.setdefault(o.name, ([], []))
                values += [v for v in o.values if v not in values]
                texts.append(f"{t.name}: {o.help}")
                if o.open:
                    open_.add(o.name)
    return {name: (None if name in open_ else values, "; ".join(texts)) for name, (values, texts) in flags.items()}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="snn-compile",
        description="Compile a spiking network declared in YAML, NIR or a PyNN script and run it on a backend.",
        epilog=_targets_help() + ".  Examples: snn-compile pinball_model/pinball.yaml --summary;  "
                                 "snn-compile STUDY.py --target torch -- ARGS (a PyNN script, unchanged, with its "
                                 "own arguments after --)",
    )
    ap.add_argument("--version", action=VersionAction,
                    help="print the version and the source fingerprint of the code that computes results, and exit")
    ap.add_argument("file", nargs="?",
                    help="network YAML file (e.g. pinball_model/pinball.yaml), a NIR file (.nir) written by "
                         "snnTorch, Norse, Sinabs, Rockpool, Lava-DL or snn-compile, or a PyNN script (.py) written "
                         "for pyNN.spiNNaker, spynnaker.pyNN, pyNN.nest or pyNN.brian2, run unchanged on --target "
                         "(docs/pynn.md)")
    ap.add_argument("--conformance", metavar="TARGET",
                    help="run the canonical conformance graphs (every model and connector, delays, recurrence, "
                         "the TDE latch, bursts at threshold, refractory edges, the flush) on TARGET against the "
                         "reference and print a pass/fail table; exit 1 if any case differs (no FILE needed)")
    ap.add_argument("--summary", action="store_true", help="print populations, projections and totals")
    ap.add_argument("--target", help="backend to run on (see the list below)")
    ap.add_argument("--duration", type=float, metavar="MS", help="simulated time in ms")
    ap.add_argument("--input", metavar="EVENTS.npy",
                    help="input events: .npy (structured x, y, t in µs, p, or an (N, 4) table), .npz, .h5 "
                         "(DSEC), Prophesee .raw (EVT 2/2.1/3) and .dat, .aedat4; they must fit the input "
                         "population (see docs/event_files.md to crop a real recording); without it the "
                         "network runs with no input")
    ap.add_argument("--from-us", type=int, metavar="US",
                    help="--input: start the run at this time of the recording, in µs (default: its first event, "
                         "so a recording whose clock starts late still runs; 0 keeps the recording's own clock)")
    ap.add_argument("--roi", metavar="X0,Y0,W,H",
                    help="--input: the sensor region that becomes the input population, rescaled to its size "
                         "(docs/event_files.md), e.g. 186,75,256,256")
    ap.add_argument("--out", metavar="SPIKES.npz",
                    help="write spikes: arrays P.times (step) and P.indices for every population P")
    ap.add_argument("--dump", metavar="FILE.yaml", help="write the validated network back as YAML")
    ap.add_argument("--check", metavar="T1,T2,...",
                    help="run every named target on the same input and compare them per population "
                         "(identical spike trains, counts, cosine similarity); exit 1 if exact targets differ")
    for name, (values, text) in target_flags().items():
        ap.add_argument(f"--{name}", choices=values, help=text)
    ap.add_argument("-o", "--output-dir", metavar="DIR",
                    help="spinnaker: write the deployment (PyNN script, connection lists, config template, "
                         "README) into DIR")
    ap.add_argument("--map", action="store_true",
                    help="spinnaker: map the network on a virtual SpiNN-5 board and print cores, chips, "
                         "routing entries and SDRAM (also written to DIR/mapping_report.txt with -o)")
    ap.add_argument("--no-progress", action="store_true", help="never show a progress bar")
    ap.add_argument("--loihi-report", action="store_true",
                    help="lava: which populations Lava's Loihi-ready (fixed-point) processes can take, the changes "
                         "they need, and the measured cost of those changes and of 8-bit quantisation on the "
                         "--input events (or the built-in ball), --duration MS (default 500)")
    lim = ap.add_argument_group("size limits (checked before anything is allocated; snn_graph/limits.py)")
    for kind, default in limits.DEFAULTS.items():
        lim.add_argument(f"--max-{kind}", type=int, metavar="N",
                         help=f"refuse more {kind} than N (default {default:,}, or SNN_COMPILE_MAX_{kind.upper()})")
    nir = ap.add_argument_group("NIR (docs/nir.md)")
    nir.add_argument("--to-nir", metavar="OUT.nir", help="write the network as a NIR graph (read back as a check)")
    nir.add_argument("--nir-profile", choices=["exact", "snntorch", "norse"], default="exact",
                     help="export: exact (Dirac spikes, our time constants; default), snntorch (the per-step "
                          "coefficients snnTorch's importer takes: one IR step = one snnTorch step of 1e-4 s) or "
                          "norse (what Norse's from_nir takes, stepping with our dt)")
    nir.add_argument("--nir-extensions", action="store_true",
                     help="export: write TDE populations as subgraphs with their model in metadata "
                          "(stock nir.read loads them; only snn-compile runs them as TDEs)")
    nir.add_argument("--nir-dt", type=float, metavar="SECONDS",
                     help="import: the step in seconds (default: the file's own, else 1e-3); delays must be "
                          "whole steps")
    nir.add_argument("--nir-spike", choices=["dirac", "per-step"], default="dirac",
                     help="import: what one spike is: dirac (a unit impulse; NIR, Sinabs; default) or per-step "
                          "(a pulse of one step with forward-Euler dynamics; snnTorch, Norse)")
    nir.add_argument("--nir-reset", choices=["zero", "subtract"],
                     help="import: how neurons reset when the file does not say (files before NIR 1.0); "
                          "subtract is refused, the IR resets to v_reset")
    nir.add_argument("--nir-if-tau", type=float, metavar="MS", default=None,
                     help="import: membrane time constant given to leak-free IF neurons (default 10000 ms: "
                          "SpiNNaker-1 has no leak-free neuron)")
    return ap


def load_network(args):
    """The graph of ``args.file``: YAML, or a NIR file imported with the --nir-* options."""
    if Path(args.file).suffix.lower() != ".nir":
        return load(args.file)
    from nir_io import read_nir
    from nir_io.conventions import IF_TAU_MS

    notes = []
    graph = read_nir(args.file, dt=args.nir_dt, spike=args.nir_spike, reset=args.nir_reset,
                     if_tau_ms=IF_TAU_MS if args.nir_if_tau is None else args.nir_if_tau, notes=notes)
    for n in notes:
        print(f"snn-compile: note: {n}", file=sys.stderr)
    return graph


def main(argv=None) -> int:
    ap = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    script_argv = argv[argv.index("--") + 1:] if "--" in argv else []  # a PyNN script's own arguments
    args = ap.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    args.script_argv = script_argv
    for kind in limits.DEFAULTS:
        value = getattr(args, f"max_{kind}")
        if value is not None:
            if value < 1:
                ap.error(f"--max-{kind} must be >= 1")
            limits.set_limit(kind, value)
    return run_command("snn-compile", _main, args, ap)


def _main(args, ap) -> int:
    if (args.from_us is not None or args.roi) and not args.input:
        ap.error("--from-us and --roi belong to --input")
    if args.from_us is not None and args.from_us < 0:
        ap.error("--from-us must be >= 0 (µs of the recording)")
    if args.conformance:
        from backends.conformance import run_conformance

        return run_conformance(args.conformance)
    if args.file is None:
        ap.error("give a network FILE (or --conformance TARGET)")
    if args.target is not None and args.target not in TARGETS:
        compile(None, args.target)  # raises the error that lists the known targets
    if args.script_argv and Path(args.file).suffix != ".py":
        ap.error("arguments after -- belong to a PyNN script (.py)")
    if Path(args.file).suffix == ".py":
        return _script(args, ap)
    graph = load_network(args)
    if args.to_nir:
        from nir_io import write_nir

        ng = write_nir(graph, args.to_nir, profile=args.nir_profile, extensions=args.nir_extensions)
        print(f"wrote {args.to_nir} ({len(ng.nodes)} NIR nodes, {len(ng.edges)} edges, profile "
              f"{args.nir_profile}; read back with nir.read)")
    if args.check:
        return _check(graph, args)
    if args.dump:
        from snn_graph import dump

        dump(graph, args.dump)
        print(f"wrote {args.dump}")
    if args.summary or not (args.target or args.dump or args.to_nir):
        print(summary(graph))
    if not args.target:
        return 0
    if args.target == "spinnaker" and (args.output_dir or args.map):
        return _spinnaker(graph, args)
    if args.loihi_report:
        if args.target != "lava":
            ap.error("--loihi-report belongs to --target lava")
        return _loihi(graph, args)
    if args.output_dir or args.map:
        ap.error("-o DIR and --map belong to --target spinnaker")
    if args.duration is None:
        ap.error("--target needs --duration MS" + (" (or -o DIR / --map for a deployment without a board)"
                                                   if args.target == "spinnaker" else ""))
    events = None
    if args.input:
        events = read_input(args, graph, args.duration)
    options = {"progress": False} if args.no_progress else {}
    if args.target == "spinnaker":
        options["source_file"] = args.file
        options.pop("progress", None)
    for key in target_flags():  # one the target lacks: compile() names the options it has
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    program = compile(graph, args.target, **options)
    t0 = time.perf_counter()
    with _notes():
        rec: Recording = program.run(events, args.duration)
    wall = time.perf_counter() - t0
    counts = rec.counts()
    print(f"ran {args.duration:g} ms on {args.target} in {wall:.2f} s "
          f"({args.duration / 1000 / max(wall, 1e-9):.1f}x real time)")
    width = max(len(n) for n in counts)
    for name in graph.layer_order():
        print(f"  {name:<{width}}  {counts[name]:>8,} spikes")
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.to_npz(out)
        print(f"wrote {out}")
    return 0


@contextlib.contextmanager
def _notes():
    """A run's own warnings as one-line notes on stderr once it ends (a simulator's deprecation notices are
    not the user's business)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("ignore")
        warnings.simplefilter("always", UserWarning)
        yield
    for w in caught:
        if type(w.message) is UserWarning:
            print(f"snn-compile: note: {w.message}", file=sys.stderr)


def _script(args, ap) -> int:
    """A PyNN script, run unchanged on --target (default reference); then what the other flags ask of its network."""
    from .pynn_command import run_script

    if args.input or args.duration is not None or args.out:
        ap.error("a PyNN script reads its own input and chooses its own duration and outputs: pass them after --")
    target = args.target or "reference"
    run_on = "reference" if target == "spinnaker" else target  # no board here: the script runs on the reference
    options = {key: getattr(args, key) for key in target_flags() if getattr(args, key) is not None}
    if args.no_progress and "progress" in TARGETS[run_on].option_names():
        options["progress"] = False
    t0 = time.perf_counter()
    with _notes():
        ran = run_script(args.file, run_on, options, args.script_argv)
    graph = ran.graph
    print(f"ran {args.file} ({', '.join(dict.fromkeys(ran.imported))} answered by snn-compile) on {run_on}: "
          f"{graph.n_neurons:,} neurons, {len(graph.projections)} projections, {ran.duration_ms:g} ms in "
          f"{time.perf_counter() - t0:.2f} s")
    if ran.exit_code:
        print(f"snn-compile: the script exited with code {ran.exit_code}", file=sys.stderr)
        return ran.exit_code
    if args.summary:
        print(summary(graph))
    if args.dump:
        from snn_graph import dump

        dump(graph, args.dump)
        print(f"wrote {args.dump}")
    if args.to_nir:
        from nir_io import write_nir

        ng = write_nir(graph, args.to_nir, profile=args.nir_profile, extensions=args.nir_extensions)
        print(f"wrote {args.to_nir} ({len(ng.nodes)} NIR nodes, {len(ng.edges)} edges, profile {args.nir_profile})")
    if args.check:
        from backends.equivalence import check_targets

        return check_targets(graph, args.check.split(","), ran.events, max(ran.duration_ms, graph.dt),
                             f"the script's own source spikes ({sum(len(e) for e in ran.events.values()):,})",
                             progress=False if args.no_progress else None)
    if target == "spinnaker" and (args.output_dir or args.map):
        return _spinnaker(graph, args)
    return 0


def read_input(args, graph, duration_ms):
    """The events of ``--input`` as the run takes them: from ``--from-us`` on (default: the recording's
    first event) with times counted from there, through ``--roi`` when given, and cut at the run's end;
    prints one line saying how many were used and from when."""
    from events.files import fit_to_input, read_events_and_info

    events, info = read_events_and_info(args.input)
    total = len(events)
    first = int(events["t"].min()) if total else 0
    last = int(events["t"].max()) if total else 0
    start = first if args.from_us is None else int(args.from_us)
    if args.roi:
        parts = args.roi.split(",")
        if len(parts) != 4 or not all(p.strip().lstrip("-").isdigit() for p in parts):
            raise GraphError(f"--roi {args.roi!r} is not X0,Y0,W,H", fix="give four integers, e.g. --roi 186,75,256,256")
        roi = tuple(int(p) for p in parts)
        sources = graph.sources()
        if len(sources) != 1 or len(sources[0].shape) < 2 or sources[0].shape[-1] != sources[0].shape[-2]:
            raise GraphError("--roi rescales a region to the one square 2-D input population; this network has "
                             f"{len(sources)} input population(s) of shape(s) {[list(p.shape) for p in sources]}",
                             fix="crop the events with events.files.fit_to_input in Python (docs/event_files.md)")
        if total:
            size = info.sensor_size or (last + 1, last + 1)
            if info.size_source and info.size_source.startswith("inferred"):  # the events' extent, not a sensor
                size = (max(size[0], roi[0] + roi[2]), max(size[1], roi[1] + roi[3]))
            events = fit_to_input(events, size, roi, out_size=sources[0].shape[-1], t0_us=start)
    else:
        events = events[events["t"] >= start].copy()
        events["t"] -= start
    n = len(events)
    if duration_ms is not None:
        events = events[events["t"] < duration_ms * 1000]
    clock = ""
    if args.from_us is None and first > 0:
        clock = (f"; the recording's clock starts at {first / 1e6:g} s, and the run at its first event "
                 f"(--from-us 0 keeps the recording's clock)")
    elif start:
        clock = f"; the run starts at {start:,} µs of the recording"
    if total and start > last:
        clock += f" (after its last event, at {last:,} µs)"
    late = f", {n - len(events):,} after the run's {duration_ms:g} ms left out" if n > len(events) else ""
    early = f", {total - n:,} before the start or outside the region left out" if total > n else ""
    print(f"input: {len(events):,} of {total:,} events of {args.input}{early}{late}{clock}")
    return events


def _check(graph, args) -> int:
    """--check: the events of --input (or a built-in moving ball) on every named target."""
    import numpy as np

    from backends.equivalence import check_targets, parse_specs

    parse_specs(args.check.split(","))  # bad target names fail before any input is read
    duration_ms = args.duration
    if args.input:
        events = read_input(args, graph, duration_ms)
        if duration_ms is None:
            duration_ms = float(np.ceil((int(events["t"].max()) + 1) / 1000.0)) if len(events) else 100.0
        what = f"events from {args.input}"
    elif all(tuple(p.shape[-2:]) == (128, 128) for p in graph.sources()):
        from events.synthetic import moving_disc

        events, d = moving_disc(45, 500)
        duration_ms = duration_ms or d
        events = events[events["t"] < duration_ms * 1000]
        what = "built-in input: a disc of radius 15 px crossing at 45 deg, 500 px/s"
    else:
        from events.synthetic import noise_events

        src = graph.sources()[0]
        h, w = (1, src.shape[0]) if len(src.shape) == 1 else src.shape[-2:]
        duration_ms = duration_ms or 200.0
        events = noise_events(200.0, duration_ms, size=w, height=h, seed=1)
        what = f"built-in input: 200 Hz random events per pixel on the {w}x{h} input {src.name!r}"
    return check_targets(graph, args.check.split(","), events, duration_ms, what,
                         progress=False if args.no_progress else None)


def _loihi(graph, args) -> int:
    from backends.lava.loihi import format_report, loihi_report

    duration = args.duration or 500.0
    if args.input:
        events, what = read_input(args, graph, duration), args.input
    else:
        from events.synthetic import moving_disc

        events, _ = moving_disc(45, 500)
        what = "the built-in ball (45 deg, 500 px/s)"
    events = events[events["t"] < duration * 1000]
    print(f"running the reference, then Lava's fixed-point models per population on {what} ...", flush=True)
    print(format_report(loihi_report(graph, events, duration)))
    return 0


def _spinnaker(graph, args) -> int:
    import json

    program = compile(graph, "spinnaker", source_file=args.file)
    if args.output_dir:
        script = program.write(args.output_dir)
        print(f"wrote the SpiNNaker deployment of {graph.name!r} to {args.output_dir}/ "
              f"(run {script.name} on a board; see README.md there)")
    if args.map:
        from backends.spinnaker.virtual import format_report

        t0 = time.perf_counter()
        print("mapping on a virtual SpiNN-5 board (sPyNNaker; nothing executes) ...", flush=True)
        report = program.map()
        text = format_report(report)
        print(text)
        print(f"(mapped in {time.perf_counter() - t0:.1f} s)")
        if args.output_dir:
            out = Path(args.output_dir)
            write_text(out / "mapping_report.txt", text + "\n")
            slim = {k: v for k, v in report.items() if k != "projections"} | {"written_by": provenance()}
            write_text(out / "mapping_report.json", json.dumps(slim, indent=1) + "\n")
        if not report["fits"]:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
