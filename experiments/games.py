"""A closed-loop game as a cell of the closed-loop experiments (``binary_gate``, ``solid_sweep``): one run of
episodes of ``closed_loop.loop.ClosedLoop``, the tables and networks the experiments play it on, the episode
time limit, the columns their rows carry, and the paper's human figures (``paper_reference.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

from .base import compiled
from .networks import NETWORK_NAMES as NETWORKS

REFERENCE = Path(__file__).with_name("paper_reference.json")
METRICS = ["hits", "misses", "actions", "bounces", "episodes", "hit_rate", "miss_rate", "hits_per_episode",
           "actions_per_episode", "conversion_rate"]
TIMING = ["sim_s", "wall_s", "packages", "step_ms_mean", "step_ms_p95", "loop_ms_per_package", "reaction_ms_mean",
          "command_delay_ms_mean", "seen_fraction", "geometric_hit_rate"]
#: (table, network) pairs every closed-loop experiment runs; the paper's game first
TABLES = ("upstream", "pinballsim")
#: game time after which a ball still in play ends as a timeout. The paper states none, and its balls drain
#: after ~1.6 descents; ours are sent back up far more often, so without a limit a ball could stay in play
#: indefinitely. 20 s keeps the full reproduction within its time budget (the binary gate on both networks).
MAX_EPISODE_S = 20.0


def paper_reference() -> dict:
    return json.loads(REFERENCE.read_text())


def network_key(name: str) -> tuple:
    """``experiments.base.compiled``'s key of a named network ("paper": pinball.yaml)."""
    return ("pinball",) if name == "paper" else ("rf", 3, 30.0, name)


def run_cell(cell: dict) -> dict:
    """One closed-loop run; keys of ``cell`` are ``ClosedLoop`` arguments
    (``episodes`` -> ``n_episodes``; ``run`` is a label; ``network`` names
    the network, "paper" by default; ``table`` the table preset; ``loop``
    the decoder and policy settings, ``closed_loop.loop.LOOPS``, "paper" by
    default, which the cell's own keys override)."""
    from closed_loop.loop import ClosedLoop, loop_settings

    loop = cell.get("loop", "paper")
    kw = {**loop_settings(loop),
          **{k: v for k, v in cell.items() if k not in ("run", "episodes", "backend", "network", "loop")}}
    network = cell.get("network", "paper")
    program = (compiled(network_key(network), cell["backend"]) if kw.get("decoder", "network") == "network"
               else None)
    m = ClosedLoop(program, n_episodes=int(cell["episodes"]), **kw).run()
    m.pop("episode_table", None)
    return {**cell, "network": network, "loop": loop, **m}


# ------------------------------------------------------------------ rows by game
def game_key(r: dict) -> tuple[str, str, str]:
    """(table, network, loop) of a row (missing keys: the defaults)."""
    return r.get("table", "upstream"), r.get("network", "paper"), r.get("loop", "paper")


def game_order(table: str, network: str, loop: str = "paper") -> tuple:
    """TABLES x NETWORKS order, the paper's loop first (unknown names last)."""
    return (TABLES.index(table) if table in TABLES else 9, NETWORKS.index(network) if network in NETWORKS else 9,
            loop != "paper", table, network, loop)


def by_game(rows: list[dict]) -> list[tuple[tuple[str, str, str], list[dict]]]:
    """Rows by (table, network, loop), in TABLES x NETWORKS x loop order."""
    out: dict = {}
    for r in rows:
        out.setdefault(game_key(r), []).append(r)
    return sorted(out.items(), key=lambda kv: game_order(*kv[0]))


def game_label(table: str, network: str, loop: str) -> str:
    return f"{table} table, {network} network" + ("" if loop == "paper" else f", {loop} loop")
