"""Live-loop latency on this machine: a recorded game over the DV network protocol into the live loop.

    .venv/bin/python benchmarks/live_latency.py [--seconds 20] [--backend torch] [--out benchmarks/results/live]

Records a PinballSim game (``--seconds`` of play, its simulated camera), serves it with
``snn-pinball serve-events`` (dv-processing's NetworkWriter, its own process) at wall-clock pace, runs
``snn-pinball live --events dv://... --actuator udp://...`` against a UDP board stand-in that acks every
command, and writes the live report (p50/p95/p99 latencies, deadline misses, merges) to ``--out``, plus
the same run on the replayed file without the network (``--realtime``) for comparison.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def board(stop, port_box):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    port_box.append(s.getsockname()[1])
    while not stop.is_set():
        try:
            data, addr = s.recvfrom(256)
        except socket.timeout:
            continue
        parts = data.split()
        if len(parts) >= 2 and parts[1].isdigit():
            s.sendto(b"ACK " + parts[1] + b"\n", addr)
    s.close()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--backend", default="torch")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "live")
    args = ap.parse_args()
    import numpy as np

    from sim.pinball import PinballSim
    from sim.pipeline import record

    tmp = Path(tempfile.mkdtemp(prefix="live-bench-"))
    ev, _gt = record(PinballSim("binary", seed=args.seed), args.seconds, progress=True)
    path = tmp / "game.npy"
    np.save(path, ev)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    stop, box = threading.Event(), []
    t = threading.Thread(target=board, args=(stop, box), daemon=True)
    t.start()
    while not box:
        time.sleep(0.01)
    exe = Path(sys.executable).parent / "snn-pinball"
    server = subprocess.Popen([str(exe), "serve-events", str(path), "--port", str(port)], stdout=subprocess.DEVNULL)
    results = {}
    try:
        for name, events in (("dv_network", f"dv://127.0.0.1:{port}"), ("file_realtime", str(path))):
            out = args.out / name
            cmd = [str(exe), "live", "--events", events, "--actuator", f"udp://127.0.0.1:{box[0]}",
                   "--backend", args.backend, "--out", str(out), "--quiet"]
            if name == "file_realtime":
                cmd.append("--realtime")
            time.sleep(0.5)
            subprocess.run(cmd, check=True)
            results[name] = json.loads((out / "live_report.json").read_text())
    finally:
        stop.set()
        server.kill()
    lines = [f"# Live-loop latency ({args.seconds:g} s recorded game, backend {args.backend}, seed {args.seed})", "",
             "| run | steps | event->decision p50 / p95 / p99 ms | event->command p50 / p95 / p99 ms | commands | "
             "deadline misses | merged | ack rtt median ms |", "|---|---|---|---|---|---|---|---|"]

    def trio(p):
        return "-" if not p["n"] else f"{p['p50']:.2f} / {p['p95']:.2f} / {p['p99']:.2f}"

    for name, r in results.items():
        rtt = r["ack_rtt_ms_median"]
        lines.append(f"| {name} | {r['steps']} | {trio(r['latency_event_to_decision_ms'])} | "
                     f"{trio(r['latency_event_to_command_ms'])} | {r['commands_sent']} | "
                     f"{r['deadline_misses']} ({100 * r['deadline_miss_fraction']:.1f} %) | {r['packages_merged']} | "
                     f"{'-' if rtt is None else f'{rtt:.2f}'} |")
    text = "\n".join(lines) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
