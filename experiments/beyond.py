"""The report's closing section, "Beyond the paper": the low-latency network
against the paper's, on the paper's game, from the rows the experiments wrote.

Every figure in it is computed from the rows given (none is typed in); a goal
without rows says so. What changed is the parameter difference of the two
presets (``pinball_model.builder.PAPER`` and ``LOW_LATENCY``).
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np

from .games import paper_reference
from .metrics import totals

#: the issue's goals for the low-latency network on the paper's game
GOALS = {"hit_rate_pct": 70.0, "hits_per_episode": 0.8, "accuracy_pct": 90.0, "angle_error_deg": 10.0,
         "lag_ms": 25.0}


def _net(r: dict) -> str:
    return r.get("network", "paper")


def _binary(rows: list[dict], net: str, loop: str = "paper") -> dict | None:
    rs = [r for r in rows if _net(r) == net and r.get("table", "upstream") == "upstream"
          and r.get("loop", "paper") == loop]
    return totals(rs) if rs else None


def _direction(rows: list[dict], net: str, key: str) -> float | None:
    vals = [r[key] for r in rows if _net(r) == net and int(r["rf"]) == 3 and abs(float(r["dt_ms"]) - 16.7) < 1e-6
            and r.get(key) is not None]
    return float(np.mean(vals)) if vals else None


def _angle(rows: list[dict], net: str, key: str, speed: float = 1000.0, display: str = "60 Hz") -> float | None:
    vals = [r[key] for r in rows if _net(r) == net and int(r["rf"]) == 3 and float(r["sigma"]) == 30.0
            and float(r["speed"]) == speed and r.get("display", "60 Hz") == display and r.get(key) is not None]
    return float(np.mean(vals)) if vals else None


def _fmt(v, nd=1, unit="") -> str:
    return "not run" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.{nd}f}{unit}"


def _verdict(v, goal, higher: bool) -> str:
    if v is None:
        return "not run"
    return "met" if (v >= goal if higher else v <= goal) else "not met"


def parameter_changes() -> list[dict]:
    """Fields of ``PinballParams`` where the low-latency preset differs from the paper's
    (neuron models expanded to their parameters)."""
    from pinball_model.builder import LOW_LATENCY, PAPER

    out = []
    for f in fields(PAPER):
        a, b = getattr(PAPER, f.name), getattr(LOW_LATENCY, f.name)
        if a == b:
            continue
        if hasattr(a, "__dataclass_fields__"):
            for g in fields(a):
                x, y = getattr(a, g.name), getattr(b, g.name)
                if x != y:
                    out.append({"parameter": f"{f.name}.{g.name}", "paper": x, "lowlatency": y})
        else:
            out.append({"parameter": f.name, "paper": a, "lowlatency": b})
    return out


def beyond_section(rows: dict[str, list[dict]]) -> str:
    """Markdown of the section from the rows of ``binary_gate``, ``direction_accuracy``
    and ``angle_readout`` (any may be missing)."""
    ref = paper_reference()["binary_gate"]["npa"]
    bg, da, ar = rows.get("binary_gate", []), rows.get("direction_accuracy", []), rows.get("angle_readout", [])
    b = {n: _binary(bg, n) for n in ("paper", "lowlatency")}
    tracked = _binary(bg, "lowlatency", "tracked")
    acc = {n: _direction(da, n, "accuracy") for n in ("paper", "lowlatency")}
    acc_ds = {n: _direction(da, n, "accuracy_ds") for n in ("paper", "lowlatency")}
    err = {n: _angle(ar, n, "mae_deg") for n in ("paper", "lowlatency")}
    lag = {n: _angle(ar, n, "lag_ms") for n in ("paper", "lowlatency")}
    lag_fine = {n: _angle(ar, n, "lag_fine_ms") for n in ("paper", "lowlatency")}
    floor = {n: _angle(ar, n, "floor_mae_deg") for n in ("paper", "lowlatency")}
    ideal = {n: _angle(ar, n, "mae_deg", display="ideal") for n in ("paper", "lowlatency")}
    ideal_floor = {n: _angle(ar, n, "floor_mae_deg", display="ideal") for n in ("paper", "lowlatency")}
    from .characterisation_paper import DIRECTION_ACCURACY

    paper_acc = DIRECTION_ACCURACY[16.7][3]

    def g(n, k):
        return b[n][k] if b[n] else None

    def tr(k):
        return tracked[k] if tracked else None

    table = [
        ("binary-gate hit rate on the paper's game (%)", f"{ref['hit_rate_pct']}", _fmt(g("paper", "hit_rate_pct")),
         _fmt(g("lowlatency", "hit_rate_pct")), f">= {GOALS['hit_rate_pct']:g}",
         _verdict(g("lowlatency", "hit_rate_pct"), GOALS["hit_rate_pct"], True)),
        ("hits per ball", f"{ref['hits_per_episode']}", _fmt(g("paper", "hits_per_episode"), 2),
         _fmt(g("lowlatency", "hits_per_episode"), 2), f">= {GOALS['hits_per_episode']:g}",
         _verdict(g("lowlatency", "hits_per_episode"), GOALS["hits_per_episode"], True)),
        ("actions per ball", f"{ref['actions_per_episode']}", _fmt(g("paper", "actions_per_episode"), 2),
         _fmt(g("lowlatency", "actions_per_episode"), 2), "", ""),
        ("binary-gate hit rate, tracked loop (%)", "", "", _fmt(tr("hit_rate_pct")), f">= {GOALS['hit_rate_pct']:g}",
         _verdict(tr("hit_rate_pct"), GOALS["hit_rate_pct"], True)),
        ("hits per ball, tracked loop", "", "", _fmt(tr("hits_per_episode"), 2),
         f">= {GOALS['hits_per_episode']:g}", _verdict(tr("hits_per_episode"), GOALS["hits_per_episode"], True)),
        ("actions per ball, tracked loop", "", "", _fmt(tr("actions_per_episode"), 2), "", ""),
        ("ds_wta direction accuracy, RF 3x3 / ΔT 16.7 ms (%)", _fmt(paper_acc), _fmt(acc["paper"]),
         _fmt(acc["lowlatency"]), f">= {GOALS['accuracy_pct']:g} (both)",
         "met" if all(v is not None and v >= GOALS["accuracy_pct"] for v in acc.values()) else
         ("not run" if any(v is None for v in acc.values()) else "not met")),
        ("DS-population argmax, same windows (%)", "", _fmt(acc_ds["paper"]), _fmt(acc_ds["lowlatency"]), "", ""),
        ("angle error at 1000 px/s, no lag correction (deg)", "", _fmt(err["paper"]), _fmt(err["lowlatency"]),
         f"<= {GOALS['angle_error_deg']:g}", _verdict(err["lowlatency"], GOALS["angle_error_deg"], False)),
        ("… an ideal estimator through the same display (deg; no network that reports the motion it is "
         "shown does better)", "",
         _fmt(floor["paper"]), _fmt(floor["lowlatency"]), "", ""),
        ("angle error at 1000 px/s on an ideal, continuous display (deg)", "", _fmt(ideal["paper"]),
         _fmt(ideal["lowlatency"]), "", ""),
        ("… an ideal estimator through the ideal display (deg)", "", _fmt(ideal_floor["paper"]),
         _fmt(ideal_floor["lowlatency"]), "", ""),
        ("direction lag at 1000 px/s (ms, the lag minimising the error, 5 ms steps)", "", _fmt(lag["paper"], 0),
         _fmt(lag["lowlatency"], 0), f"<= {GOALS['lag_ms']:g}", _verdict(lag["lowlatency"], GOALS["lag_ms"], False)),
        ("… the same lag in 1 ms steps", "", _fmt(lag_fine["paper"], 0), _fmt(lag_fine["lowlatency"], 0),
         f"<= {GOALS['lag_ms']:g}", _verdict(lag_fine["lowlatency"], GOALS["lag_ms"], False)),
    ]
    lines = ["## Beyond the paper", "",
             "The same architecture and neuron counts with the timing chosen by `snn-pinball tune` "
             "(`pinball_model/pinball_lowlatency.yaml`, docs/tuning.md), against the paper's network, both on "
             "the paper's game (`upstream` table). Every figure below comes from this report's own rows.", "",
             "| quantity | paper | ours, paper's network | ours, low-latency network | goal | |",
             "|---|---|---|---|---|---|"]
    lines += ["| " + " | ".join(r) + " |" for r in table]
    for n in ("paper", "lowlatency"):
        if b[n]:
            lines.append(f"\nBinary gate, {n} network: {b[n]['runs']} run(s), {b[n]['episodes']} balls.")
    if tracked:
        lines.append(f"\nBinary gate, low-latency network, tracked loop: {tracked['runs']} run(s), "
                     f"{tracked['episodes']} balls. The tracked loop (`closed_loop.loop.LOOPS['tracked']`, "
                     "docs/closed_loop.md) takes the ball's velocity from a least-squares line through the network's "
                     "last positions instead of the readout's angle and a two-point speed, strikes once per approach "
                     "and predicts until the command acts; its settings were searched on seeds these runs do not use.")
    if floor["lowlatency"] is not None:
        lines.append(f"\nThe angle-error goal lies below what the paper's 60 Hz monitor lets through: an estimator that "
                     "knows the displayed ball exactly and reports the motion on the screen with the best fixed delay "
                     "no shorter than the network's shortest input-to-readout path errs by "
                     f"{floor['lowlatency']:.1f}° on the same windows; only a delay chosen window by window after the "
                     "fact, the excluded lag correction, does better (the angle readout section: \"What the display "
                     "allows\"). On an ideal display that floor falls"
                     + (f" to {ideal_floor['lowlatency']:.1f}°, and the low-latency network's error to "
                        f"{ideal['lowlatency']:.1f}°: what remains is the network's own lag."
                        if ideal_floor["lowlatency"] is not None and ideal["lowlatency"] is not None else "."))
    changes = parameter_changes()
    lines += ["", "**What changed** (`PinballParams`, paper's preset vs low-latency preset):", ""]
    if changes:
        lines += ["| parameter | paper | low-latency |", "|---|---|---|"]
        lines += [f"| {c['parameter']} | {c['paper']} | {c['lowlatency']} |" for c in changes]
    else:
        lines.append("nothing: the two presets are equal.")
    lines += ["", "**Why.** A TDE unit multiplies its facilitation by the trigger current; with a 20 ms trigger "
              "time constant one trigger spike keeps the latched facilitation for ~100 ms and then leaves the unit "
              "deaf until its trigger current has flushed, so the DS populations and the angle readout report "
              "where the ball was going a hundred milliseconds ago. Shorter synaptic time constants on the "
              "segment, trigger and readout paths shorten both phases; the search keeps the direction accuracy "
              "and every-direction-wins property while it shortens them. A third round shortens the filter "
              "map's synaptic current and the readout's membrane and synaptic time constants (weights raised to "
              "keep their drive), so the readout follows the DS populations within a few milliseconds; its "
              "response is broader for it (docs/tuning.md). The WTA's winner had been the first "
              "unit to reach threshold, not the one with the most DS spikes; its parameters were searched so that "
              "it agrees with the DS populations' own argmax.", ""]
    return "\n".join(lines)
