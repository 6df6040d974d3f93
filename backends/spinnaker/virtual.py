"""Map a generated deployment on a virtual SpiNN-5 board and read sPyNNaker back.

sPyNNaker's virtual mode partitions, places, routes and generates the data of
a network without a board (nothing executes). ``map_deployment(dir)`` builds
the deployment's own script (``build(sim)``), runs one step virtually, and
returns what sPyNNaker made of it:

- ``populations``: label, size, cell type and every parameter / initial value
  as sPyNNaker holds them;
- ``projections``: label, pre, post, receptor and each connection's
  (pre, post, weight, delay) *as sPyNNaker encodes them for the board*
  (weights at the precision of the 16-bit synaptic words);
- ``ring_buffer_shifts`` and ``global_weight_scale`` per population (sPyNNaker's own: a weight's
  word is ``rint(w * scale * 2^(15 - shift))``);
- the mapping: cores per population with neurons per core, chips used,
  routing-table entries per chip before and after compression (sPyNNaker's
  host-side pair compressor, the virtual-board default), SDRAM per chip, and
  whether it fits one board.

It runs in a subprocess (``python -m backends.spinnaker.virtual DIR --out
FILE.npz``) because sPyNNaker keeps global state per process and writes
reports; the configuration and reports live in the project's ``.cache``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import site
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from snn_graph.atomic import atomic_path
from snn_graph.cache import PROJECT
from snn_graph.cache import cache_dir as project_cache
from snn_graph.cache import provenance

from .translation import cell_type

def cache_dir() -> Path:
    return project_cache("spinnaker")


def virtual_config() -> Path:
    """A config folder (for XDG_CONFIG_HOME) holding a virtual SpiNN-5 .spynnaker.cfg."""
    cfg_dir = cache_dir() / "virtual_config"
    reports = cache_dir() / "reports"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    reports.mkdir(parents=True, exist_ok=True)
    (cfg_dir / ".spynnaker.cfg").write_text(
        "[Machine]\nvirtual_board = True\nversion = 5\n\n"
        f"[Reports]\ndefault_report_file_path = {reports}\nmax_reports_kept = 2\n"
    )
    return cfg_dir


def shifts_from_report(report: dict, graph) -> dict[str, dict[str, int]]:
    """Ring-buffer shifts read back from sPyNNaker (``snn-compile --map``), keyed by IR receptor."""
    out = {}
    for p in report["populations"]:
        if "ring_buffer_shifts" not in p:
            continue
        pop = graph.populations[p["label"]]
        order = cell_type(pop.model.kind).synapse_order
        back = {pynn: ir for ir, pynn in cell_type(pop.model.kind).receptors.items()}
        out[p["label"]] = {back[pynn]: int(s) for pynn, s in zip(order, p["ring_buffer_shifts"])}
    return out


def map_deployment(deploy_dir, timeout: float = 1800.0) -> dict:
    """Run the mapping in a subprocess; returns the report dictionary (see module doc)."""
    from snn_graph.errors import require

    require(("spynnaker", "pyNN"), "mapping on a virtual board")
    deploy_dir = Path(deploy_dir).resolve()
    out = deploy_dir / "virtual_map.npz"
    # sPyNNaker reads a .spynnaker.cfg from ~ and from XDG_CONFIG_HOME and refuses two: a user's own board
    # configuration in ~ must not meet the virtual one, so the worker gets an empty home (its user site stays)
    home = cache_dir() / "virtual_home"
    home.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, XDG_CONFIG_HOME=str(virtual_config()), HOME=str(home),
               PYTHONUSERBASE=os.environ.get("PYTHONUSERBASE") or site.getuserbase())
    env["PYTHONPATH"] = os.pathsep.join([str(PROJECT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run([sys.executable, "-m", "backends.spinnaker.virtual", str(deploy_dir), "--out", str(out)],
                          cwd=str(cache_dir()), env=env, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        from snn_graph.errors import GraphError

        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
        raise GraphError(f"sPyNNaker could not map the network on a virtual SpiNN-5 board:\n{tail}",
                         fix="read the message above; a network too big for one board needs fewer neurons "
                             "or a larger machine (version / width / height in the config)")
    return load_report(out)


def load_report(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        report = json.loads(str(z["report"]))
        for p in report["projections"]:
            p["connections"] = z[f"conn/{p['label']}"]
    return report


def _load_script(deploy_dir: Path):
    network = json.loads((deploy_dir / "network.json").read_text())
    script = next(deploy_dir.glob("run_*.py"))
    spec = importlib.util.spec_from_file_location("deployment_script", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, network


def _worker(deploy_dir: Path, out: Path) -> None:
    import logging

    logging.getLogger("spinn_utilities").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    mod, network = _load_script(deploy_dir)
    import pyNN.spiNNaker as sim
    from pacman.operations.router_compressors import pair_compressor
    from spinn_front_end_common.data import FecDataView

    sim.setup(timestep=network["dt_ms"])
    pops, projs = mod.build(sim)
    # Connection holders filled while sPyNNaker writes the synaptic matrices.
    holders = {label: p.get(["weight", "delay"], "list", with_address=True) for label, p in projs.items()}
    # Parameters and initial values as sPyNNaker holds them (read before the run: afterwards it
    # would read them from the board).
    populations = []
    for name, pop in pops.items():
        cell = pop.celltype
        entry = {"label": pop.label, "size": int(pop.size), "celltype": type(cell).__name__, "parameters": {}}
        names = [n for n in cell.get_parameter_names()] if hasattr(cell, "get_parameter_names") else []
        if names and type(cell).__name__ != "SpikeSourceArray":
            values = pop.get(names)
            entry["parameters"] = {k: [float(x) for x in np.unique(np.asarray(values[k], float))] for k in names}
            inits = pop.initial_values if hasattr(pop, "initial_values") else {}
            entry["initial_values"] = {k: [float(x) for x in np.unique(np.asarray(v, float))]
                                       for k, v in dict(inits).items()}
        vertex = pop._vertex
        if hasattr(vertex, "get_ring_buffer_shifts"):
            entry["ring_buffer_shifts"] = [int(s) for s in vertex.get_ring_buffer_shifts()]
            entry["synapse_targets"] = list(vertex.neuron_impl.get_synapse_targets()) \
                if hasattr(vertex, "neuron_impl") else None
            # the input type's factor on every weight before the shift (IF_cond_exp: 1024; currents: 1)
            entry["global_weight_scale"] = float(vertex.neuron_impl.get_global_weight_scale()) \
                if hasattr(vertex, "neuron_impl") else 1.0
        populations.append(entry)

    t_build = time.perf_counter() - t0
    sim.run(network["dt_ms"])
    t_map = time.perf_counter() - t0 - t_build

    arrays, projections = {}, []
    for label, proj in projs.items():
        rows = np.asarray(list(holders[label]), dtype=np.float64).reshape(-1, 4)
        arrays[f"conn/{label}"] = rows
        info = proj._synapse_information  # sPyNNaker's record of what the projection is
        targets = proj.post._vertex.neuron_impl.get_synapse_targets()
        projections.append({"label": label, "pre": proj.pre.label, "post": proj.post.label,
                            "receptor": targets[info.synapse_type], "synapse_type": int(info.synapse_type),
                            "dynamics": type(info.synapse_dynamics).__name__, "n": int(len(rows))})

    # Mapping: placements, routing tables, SDRAM.
    machine = FecDataView.get_machine()
    n_steps = 1000  # SDRAM for recording 1 s (the cost that grows with the run)
    cores, chips = {}, {}
    for pl in FecDataView.iterate_placemements():
        v = pl.vertex
        app = getattr(v, "app_vertex", None)
        label = app.label if app is not None and app.label else (v.label or "?")
        system = app is None or label not in pops  # sPyNNaker's own cores (monitors, gatherers)
        sdram = int(v.sdram_required.get_total_sdram(n_steps))
        c = chips.setdefault(f"{pl.x},{pl.y}", {"cores": 0, "app_cores": 0, "sdram": 0,
                                                  "sdram_available": int(machine[pl.x, pl.y].sdram)})
        c["cores"] += 1
        c["sdram"] += sdram
        if not system:
            c["app_cores"] += 1
            cores.setdefault(label, []).append({"chip": [pl.x, pl.y], "core": pl.p,
                                                "neurons": int(v.vertex_slice.n_atoms)})
    uncompressed = FecDataView.get_uncompressed()
    precompressed = FecDataView.get_precompressed()
    compressed = pair_compressor(accept_overflow=True)
    routing = {}
    for table in precompressed.routing_tables:
        key = f"{table.x},{table.y}"
        u = uncompressed.get_routing_table_for_chip(table.x, table.y)
        c = compressed.get_routing_table_for_chip(table.x, table.y)
        routing[key] = {"uncompressed": int(u.number_of_entries) if u else 0,
                        "compressed": int(c.number_of_entries) if c else 0,
                        "available": int(machine[table.x, table.y].router.n_available_multicast_entries)}
    n_chips_board = sum(1 for _ in machine.chips)
    used_chips = sorted({k for k, v in chips.items() if v["app_cores"] > 0})
    fits = (all(r["compressed"] <= r["available"] for r in routing.values())
            and all(c["sdram"] <= c["sdram_available"] for c in chips.values()))
    report = {
        "network": network["name"], "dt_ms": network["dt_ms"], "machine": f"virtual SpiNN-5 ({n_chips_board} chips)",
        "board_chips": n_chips_board,
        "board_app_cores": int(sum(ch.n_placable_processors for ch in machine.chips)),
        "populations": populations, "projections": projections,
        "cores": cores, "chips": chips, "routing": routing, "chips_used": used_chips,
        "n_app_cores": int(sum(len(v) for v in cores.values())),
        "n_cores_total": int(sum(c["cores"] for c in chips.values())),
        "fits": bool(fits), "sdram_recording_steps": n_steps,
        "seconds": {"build": round(t_build, 2), "map_and_generate": round(t_map, 2)},
    }
    sim.end()
    with atomic_path(str(out) if str(out).endswith(".npz") else f"{out}.npz") as tmp:
        np.savez_compressed(tmp, report=json.dumps(report), **arrays)


def format_report(r: dict) -> str:
    """The mapping report as plain-text tables."""
    def chips(n):
        return f"{n} chip{'s' if n != 1 else ''}"

    lines = [f"{r['network']} on a {r['machine']} ({provenance()}): {r['n_app_cores']} application cores on "
             f"{chips(len(r['chips_used']))} ({r['n_cores_total']} cores with sPyNNaker's system cores; "
             f"a board has {r['board_app_cores']} usable cores on {r['board_chips']} chips)", "",
             f"{'population':<16}{'neurons':>9}{'cores':>7}  neurons per core"]
    sizes = {p["label"]: p["size"] for p in r["populations"]}
    for label, cs in r["cores"].items():
        per = sorted({c["neurons"] for c in cs}, reverse=True)
        lines.append(f"{label:<16}{sizes.get(label, 0):>9,}{len(cs):>7}  {', '.join(map(str, per))}")
    lines += ["", f"{'chip':<8}{'cores':>6}{'SDRAM MiB':>11}{'of MiB':>8}{'routes':>8}{'compressed':>12}{'of':>6}"]
    def busy(k):
        return r["chips"].get(k, {}).get("app_cores", 0) > 0 or r["routing"].get(k, {}).get("uncompressed", 0) > 0

    keys = sorted((k for k in set(r["chips"]) | set(r["routing"]) if busy(k)),
                  key=lambda k: tuple(map(int, k.split(","))))
    for k in keys:
        c = r["chips"].get(k, {"cores": 0, "sdram": 0, "sdram_available": 0})
        rt = r["routing"].get(k, {"uncompressed": 0, "compressed": 0, "available": 0})
        lines.append(f"{'(' + k + ')':<8}{c['cores']:>6}{c['sdram'] / 2**20:>11.2f}{c['sdram_available'] / 2**20:>8.0f}"
                     f"{rt['uncompressed']:>8}{rt['compressed']:>12}{rt['available']:>6}")
    idle = [k for k in r["chips"] if not busy(k)]
    if idle:
        lines.append(f"{len(idle)} other {'chips run' if len(idle) != 1 else 'chip runs'} only sPyNNaker's system cores "
                     f"({max(r['chips'][k]['sdram'] for k in idle) / 2**20:.2f} MiB SDRAM each at most)")
    tot_u = sum(v["uncompressed"] for v in r["routing"].values())
    tot_c = sum(v["compressed"] for v in r["routing"].values())
    max_u = max((v["uncompressed"] for v in r["routing"].values()), default=0)
    max_c = max((v["compressed"] for v in r["routing"].values()), default=0)
    sdram = max((c["sdram"] for c in r["chips"].values()), default=0)
    lines += ["", f"routing entries: {tot_u:,} in total before compression (max {max_u} on a chip), "
                  f"{tot_c:,} after (max {max_c}); largest SDRAM use on a chip {sdram / 2**20:.2f} MiB "
                  f"(recording {r['sdram_recording_steps']} steps)",
              f"fits one board: {'yes' if r['fits'] else 'NO'}"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="map a generated deployment on a virtual SpiNN-5 board")
    ap.add_argument("deployment")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    _worker(Path(args.deployment).resolve(), Path(args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
