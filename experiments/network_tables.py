"""Experiment ``network_tables`` (paper, Sections "sP system characterisation" and "System efficiency"):
neuron counts, synaptic delays and latency, spikes, synaptic events, energy at 8 nJ per event and dynamic
power, from the built network and one upward line run over the speed profile per RF size.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pinball_model import DIRECTIONS, build_pinball, ds_name, network_params

from . import characterisation_paper as P
from .base import Experiment, register, write_table
from .line_runs import QUICK_PROFILE
from .metrics import path_delays, wta_onsets
from .networks import networks, per_network
from .package_windows import simulate_windows
from .reporting import report_folder, rounded

NEURON_COLUMNS = ["input", "filter_map", "segment_map", "ds (8 populations)", "ds_wta", "angle_readout", "total"]
#: the paper's order of the populations in its energy table
ENERGY_ORDER = ["filter_map", "segment_map", "ds_270", "ds_90", "ds_0", "ds_180", "ds_315", "ds_135", "ds_45",
                "ds_225", "ds_wta", "angle_readout"]
ENERGY_COLUMNS = ["population", "spikes", "paper_spikes", "energy_nJ (spikes x 8)", "paper_energy_nJ", "syn_events",
                  "energy_nJ (syn events x 8)"]


def network_cells(quick: bool, backend: str) -> list[dict]:
    rfs, profile = ([3], QUICK_PROFILE) if quick else (list(P.RF_SIZES), None)
    return [{"rf": rf, "direction": 90, "dt_ms": 16.7, "profile": profile, "backend": backend or "torch", "seed": 0,
             "network": n} for n in networks(quick) for rf in rfs]


def delay_groups(graph) -> list[dict]:
    """The synaptic delays (ms) of each kind of connection (the 8 DS populations as one)."""
    groups: dict[str, set] = {}
    for p in graph.projections:
        if p.pre.startswith("ds_") and p.pre != "ds_wta":
            key = f"ds->{p.post}"
        elif p.post.startswith("ds_") and p.post != "ds_wta":
            key = f"{p.pre}->ds:{p.receptor}"
        else:
            key = p.label
        groups.setdefault(key, set()).update(int(d) for d in np.unique(graph.expand(p).delay) * graph.dt)
    return [{"connection": k, "delay_ms": "/".join(str(d) for d in sorted(v))} for k, v in groups.items()]


def latency(graph) -> tuple[float, list[str]]:
    """Longest sum of synaptic delays from the input to the readouts (``path_delays``): the paper's
    network latency."""
    best = path_delays(graph)
    ends = [best[k] for k in ("ds_wta", "angle_readout") if k in best]
    return max(ends, key=lambda t: t[0])


def out_degrees(graph) -> dict[str, np.ndarray]:
    """Synapses leaving each neuron, per population (from the graph's expansion)."""
    deg = {n: np.zeros(p.size, np.int64) for n, p in graph.populations.items()}
    for p in graph.projections:
        syn = graph.expand(p)
        deg[p.pre] += np.bincount(syn.pre, minlength=graph.populations[p.pre].size)
    return deg


def run_network_cell(cell: dict) -> dict:
    """Neuron counts, delays and latency of the RF-``rf`` network, and one
    upward line run over the speed profile (RF, ΔT 16.7 ms AECP): spikes,
    synaptic events (spikes x out-degree of the firing neuron) and energy at
    8 nJ per synaptic event per population; totals, per 16.7 ms and the
    dynamic power; measured release-to-first-WTA-spike delay (``wta_onsets``).

    Keys: neurons {pop: n}, total_neurons, delays [{connection, delay_ms}],
    latency_ms, latency_path, reaction_ms, spikes {pop}, syn_events {pop},
    duration_ms, n_packages, mean_package_ms, measured_wta_delay_ms."""
    rf = int(cell["rf"])
    network = cell.get("network", "paper")
    graph = build_pinball(network_params(network), rf_size=rf)
    neurons = {n: int(p.size) for n, p in graph.populations.items()}
    lat, path = latency(graph)
    traj = {"trajectory": "line", "direction_deg": float(cell.get("direction", 90)), "profile": cell.get("profile")}
    w = simulate_windows(traj, rf, float(cell.get("dt_ms", 16.7)), cell.get("backend", "torch"), sigma_deg=30.0,
                         n_evt=int(cell.get("n_evt", 500)), seed=int(cell.get("seed", 0)), network=network)
    rec = w["recording"]
    deg = out_degrees(graph)
    spikes = {n: int(len(rec.times(n))) for n in graph.populations}
    syn = {n: int(deg[n][rec.indices(n)].sum()) for n in graph.populations}
    # measured onset delay: a package showing the moving ball, released into a network whose
    # ds_wta stayed silent over the previous 50 ms -> first ds_wta spike after its release
    delays = wta_onsets(w, np.sort(rec.times("ds_wta")))
    return {"rf": rf, "neurons": neurons, "total_neurons": int(graph.n_neurons), "delays": delay_groups(graph),
            "latency_ms": lat, "latency_path": path, "reaction_ms": round(float(cell.get("dt_ms", 16.7)) + lat, 2),
            "spikes": spikes, "syn_events": syn, "duration_ms": float(w["duration_ms"]),
            "n_packages": int(len(w["w0"])), "mean_package_ms": rounded(np.mean(w["p1"] - w["p0"]), 2),
            "measured_wta_delay_ms": rounded(np.median(delays) if delays else float("nan"), 1),
            "n_onsets": len(delays), "dt_ms": float(cell.get("dt_ms", 16.7))}


def _neuron_row(r):
    n = r["neurons"]
    ds = sum(v for k, v in n.items() if k.startswith("ds_") and k != "ds_wta")
    return {"input": n["input"], "filter_map": n["filter_map"], "segment_map": n["segment_map"],
            "ds (8 populations)": ds, "ds_wta": n["ds_wta"], "angle_readout": n["angle_readout"],
            "total": r["total_neurons"]}


def neuron_table(rows: list[dict]) -> list[dict]:
    return ([{"network": "paper (RF 3x3)", **P.NEURON_COUNT}]
            + [{"network": f"ours RF {r['rf']}x{r['rf']}", **_neuron_row(r)} for r in rows])


def delay_table(r3: dict) -> list[dict]:
    paper_d = {**P.DELAYS, **P.DELAYS_DETAIL}

    def paper_delay(conn):
        if conn.startswith("ds->"):
            return P.DELAYS["ds->ds_wta / ds->angle_readout"]
        return paper_d.get(conn)

    return [{"connection": d["connection"], "ours_ms": d["delay_ms"], "paper_ms": paper_delay(d["connection"])}
            for d in r3["delays"]]


def latency_table(r3: dict) -> list[dict]:
    """The measurement first, then the configured latency and reaction time (settings, labelled as such)."""
    return [{"quantity": "measured: package release -> first ds_wta spike after >= 50 ms of WTA silence "
                         f"(median of {r3['n_onsets']} onsets, ms)",
             "ours": r3["measured_wta_delay_ms"], "paper": None},
            {"quantity": "configured network latency: sum of synaptic delays input -> readout (ms; a setting, "
                         "not a measurement)", "ours": r3["latency_ms"], "paper": P.NETWORK_LATENCY_MS},
            {"quantity": "configured reaction time = ΔT + summed delays (ms; a setting)", "ours": r3["reaction_ms"],
             "paper": P.REACTION_TIME_MS},
            {"quantity": "measured: mean AECP package length (ms)", "ours": r3["mean_package_ms"], "paper": None}]


def energy_table(r3: dict) -> tuple[list[dict], dict]:
    """(rows, totals {"s": spikes, "e": synaptic events}): per population, per 16.7 ms of the RF 3 run."""
    scale = P.ACCUMULATION_MS / r3["duration_ms"]
    label = {"filter_map": "Filter-Map", "segment_map": "Segment-Map", "ds_wta": "DS-WTA",
             "angle_readout": "Angle Readout",
             **{ds_name(a): f"DS-{P.DIRECTION_NAMES[a]} ({a}°)" for a in DIRECTIONS}}
    etab, tot = [], {"s": 0.0, "e": 0.0}
    for pop in ENERGY_ORDER:
        s = r3["spikes"][pop] * scale
        e = r3["syn_events"][pop] * scale
        tot["s"] += s
        tot["e"] += e
        etab.append({"population": label[pop], "spikes": round(s, 1), "paper_spikes": P.ENERGY_SPIKES[pop],
                     "energy_nJ (spikes x 8)": round(s * P.NJ_PER_EVENT, 1),
                     "paper_energy_nJ": P.ENERGY_SPIKES[pop] * P.NJ_PER_EVENT,
                     "syn_events": round(e, 1), "energy_nJ (syn events x 8)": round(e * P.NJ_PER_EVENT, 1)})
    etab.append({"population": "Total", "spikes": round(tot["s"], 1), "paper_spikes": P.ENERGY_TOTAL_SPIKES,
                 "energy_nJ (spikes x 8)": round(tot["s"] * P.NJ_PER_EVENT, 1), "paper_energy_nJ": P.ENERGY_TOTAL_NJ,
                 "syn_events": round(tot["e"], 1), "energy_nJ (syn events x 8)": round(tot["e"] * P.NJ_PER_EVENT, 1)})
    return etab, tot


def power_table(r3: dict, tot: dict) -> list[dict]:
    """Dynamic power (energy per 16.7 ms / 16.7 ms) under both conventions of an event."""
    scale = P.ACCUMULATION_MS / r3["duration_ms"]
    inp_e = r3["syn_events"]["input"] * scale
    p_spk = tot["s"] * P.NJ_PER_EVENT / P.ACCUMULATION_MS  # nJ/ms = µW
    p_syn = tot["e"] * P.NJ_PER_EVENT / P.ACCUMULATION_MS
    return [{"convention": "8 nJ per spike (the paper's table: one event per spike)", "ours_uW": round(p_spk, 1),
             "paper_uW": P.DYNAMIC_POWER_UW},
            {"convention": "8 nJ per synaptic event (spikes x out-degree)", "ours_uW": round(p_syn, 1),
             "paper_uW": None},
            {"convention": "  + input population's synaptic events", "ours_uW":
                round((tot["e"] + inp_e) * P.NJ_PER_EVENT / P.ACCUMULATION_MS, 1), "paper_uW": None}]


def energy_per_rf_table(rows: list[dict]) -> list[dict]:
    return [{"rf": f"{r['rf']}x{r['rf']}", "neurons": r["total_neurons"],
             "spikes_per_16.7ms": round(sum(v for k, v in r["spikes"].items() if k != "input")
                                        * P.ACCUMULATION_MS / r["duration_ms"], 1),
             "syn_events_per_16.7ms": round(sum(v for k, v in r["syn_events"].items() if k != "input")
                                            * P.ACCUMULATION_MS / r["duration_ms"], 1),
             "power_uW (syn events)": round(sum(v for k, v in r["syn_events"].items() if k != "input")
                                            * P.NJ_PER_EVENT / r["duration_ms"], 1),
             "latency_ms": r["latency_ms"]} for r in rows]


def report_network(rows: list[dict], out_dir: Path) -> str:
    out_dir = report_folder(out_dir)
    rows = sorted(rows, key=lambda r: r["rf"])
    md_n = write_table(neuron_table(rows), out_dir / "neuron_count", ["network"] + NEURON_COLUMNS)
    r3 = next((r for r in rows if r["rf"] == 3), rows[0])
    md_d = write_table(delay_table(r3), out_dir / "synaptic_delays", ["connection", "ours_ms", "paper_ms"])
    md_l = write_table(latency_table(r3), out_dir / "latency", ["quantity", "ours", "paper"])
    etab, tot = energy_table(r3)
    md_e = write_table(etab, out_dir / "energy_per_population", ENERGY_COLUMNS)
    md_p = write_table(power_table(r3, tot), out_dir / "dynamic_power", ["convention", "ours_uW", "paper_uW"])
    md_all = write_table(energy_per_rf_table(rows), out_dir / "energy_per_rf",
                         ["rf", "neurons", "spikes_per_16.7ms", "syn_events_per_16.7ms", "power_uW (syn events)",
                          "latency_ms"])
    scale = P.ACCUMULATION_MS / r3["duration_ms"]
    inp, inp_e = r3["spikes"]["input"] * scale, r3["syn_events"]["input"] * scale
    return "\n".join([
        "### Network size, latency and energy",
        "",
        f"Neuron counts (paper: {P.NEURON_COUNT_SOURCE}):",
        "",
        md_n,
        "",
        f"Synaptic delays, RF 3x3 (paper: {P.DELAYS_SOURCE}):",
        "",
        md_d,
        "",
        f"Latency (path: {' -> '.join(r3['latency_path'])}):",
        "",
        md_l,
        "",
        f"Spikes and energy per population, averaged per 16.7 ms over an upward line run over the speed profile "
        f"({r3['duration_ms'] / 1000:g} s, RF 3x3, AECP 500 events / 16.7 ms) (paper: {P.ENERGY_SOURCE}). The "
        "paper's 'synaptic events' equal its spike counts (309 spikes -> 2,472 nJ); we give both that convention "
        "and synaptic events = spikes x out-degree of the firing neuron, from the graph's expansion. Input "
        f"population (not in the paper's table): {inp:.1f} spikes, {inp_e:.1f} synaptic events per 16.7 ms.",
        "",
        md_e,
        "",
        "Dynamic power (energy per 16.7 ms / 16.7 ms):",
        "",
        md_p,
        "",
        "All RF sizes:",
        "",
        md_all,
        "",
    ])


NETWORK_TABLES = register(Experiment(
    "network_tables", "Neuron counts, synaptic delays, latency and energy",
    network_cells, run_network_cell, per_network(report_network), order=23))

__all__ = ["NETWORK_TABLES", "delay_groups", "energy_table", "latency", "neuron_table", "out_degrees",
           "report_network", "run_network_cell"]
