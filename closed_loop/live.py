"""The live loop: live events in, flipper commands out, paced by arrival.

    source (events.live) --chunks--> TABLE crop/scale --> StreamPackager (AECP/CTI)
        --> program.step(package) --> LoopDecoder --> StrikePolicy --> actuator

Nothing here runs on simulated time: a package is processed when it has
closed on the camera's clock *and* is in hand, and everything is stamped with
``time.monotonic()``:

- ``arrival``: when the chunk holding the package's last event arrived (for a
  package closed by time, the chunk that closed it);
- ``done``: the network has stepped and the decoder has decided;
- ``sent``: the command has left for the actuator (packages that fired).

Event -> command latency is ``sent - arrival``. A package's deadline is the
moment the *next* package closed; it is missed when ``done`` comes later.

Behind (more than one closed package waiting when the loop is free), the
documented policy ``behind``: ``merge`` (default) joins the waiting packages
into one network step over their whole window, so no event is lost and the
loop catches up at once; ``drop`` steps only the newest and counts the others
as dropped. Either way the report counts it: the loop never falls behind
silently. Packages still in the source's hands wait too: before it steps, the
loop takes every chunk the source already holds (``Source.ready``: a paced
replay's chunks that are due, a DV stream's batches received), so a loop
slower than its stream merges what it fell behind on instead of stepping one
old package after another and never catching up.

The camera clock (µs) is the newest event in hand; while the source is quiet
(a chunk without events: nothing in hand) it runs on by the wall clock, so
time-closed packages close while the stream is quiet (a replayed file is
stretched to the wall clock by its source). An event that comes after its
window had closed that way (a stream whose latency outran the quiet spell)
is stepped in the next package and counted (``events_late``); from then on the
quiet clock is held back by the most an event came late. The policy's horizon is the package duration, the
network latency and the time already spent on this package (the loop knows
how late it is); ``horizon="paper"`` leaves the last out (the paper's
constant horizon, and decisions that do not depend on this machine's speed).

Under load (``grow``), a package's count grows, always to ``n0 * 2**k`` (n0 the packer's own count,
k <= ``max_growth_log2``). At the first chunk the count is the smallest whose window, at that chunk's rate
of packaged events, lasts ``headroom`` times what a step of that many events costs by the model a + b n
(measured on the warm network before the stream starts, packages of n0 and 16 n0 events), and
``headroom`` times the chunk's own span. After each step
whose work (from the loop taking its chunk, or finishing the step before, to the decision), or the gap
between the last two chunks (no package is decided before its chunk is in hand), was longer than its
window / ``headroom``, the count becomes the smallest at or above the step's
events times that excess; after a step that took less than a quarter of it, the count halves (not below
n0). Every package still closes by count or ``dt_max`` and every event is stepped; each record keeps the
count it closed at, and the report says how far packages grew.

The stream ending, stalling for ``stall_s`` (no new events for that long while
the loop waits on the source: the time it spends stepping is not the stream's
silence), a wall-time limit ``max_s``, or Ctrl-C end the run; every one of them
returns and writes the report.
"""

from __future__ import annotations

import bisect
import csv
import dataclasses
import json
import time
from collections import Counter
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from events.packaging import AECP, Package, StreamPackager
from snn_graph.atomic import atomic_open, write_text
from snn_graph.program import make_events
from snn_graph.cache import provenance

from .decoder import LoopDecoder
from .loop import network_latency_ms, retime
from .policy import StrikePolicy

BEHIND = ("merge", "drop")
HORIZONS = ("measured", "paper")


@dataclass
class PackageRecord:
    index: int
    t_start_us: int
    t_end_us: int
    events: int
    packages: int          # packages stepped together (> 1: merged)
    arrival_s: float       # wall (monotonic) times, s: the last event in hand
    close_s: float         # the package closed (its window ended, or its last event came)
    done_s: float
    sent_s: float | None
    left: bool
    right: bool
    seen: bool
    close_index: int = -1  # the last of its packages in the order they closed
    deadline_s: float | None = None
    n_evt: int | None = None  # the count its packages closed at (None: packaging without one)

    @property
    def latency_ms(self) -> float:
        return (self.done_s - self.arrival_s) * 1000.0

    @property
    def loop_delay_ms(self) -> float:
        return (self.done_s - self.close_s) * 1000.0

    @property
    def command_latency_ms(self) -> float | None:
        return None if self.sent_s is None else (self.sent_s - self.arrival_s) * 1000.0

    @property
    def missed(self) -> bool:
        return self.deadline_s is not None and self.done_s > self.deadline_s


def percentiles(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if not len(v):
        return {"n": 0, "p50": None, "p95": None, "p99": None, "max": None}
    return {"n": int(len(v)), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "max": float(v.max())}


class LiveLoop:
    """``run() -> dict``: the report (also written to ``out`` when given).

    ``program``: a compiled sP network (any target with ``step``); ``source``:
    an ``events.live`` source, or None and set (``loop.source = ...``) after
    ``warm_up()``: a live stream flows from the moment it is opened, and a loop
    that compiles its code first (seconds, on a fresh install) starts that far
    behind; ``actuator``: a ``closed_loop.actuators``
    actuator; ``table``: a ``closed_loop.table_file.LiveTable``; ``packer``:
    AECP (default: the paper's 500 events / 16.7 ms, ON only) or CTI;
    ``phi_source``, ``track_n`` (decoder) and ``rearm_px`` (policy): as in
    ``ClosedLoop`` (``closed_loop.loop.LOOPS``: the paper's, or the tracked loop).
    """

    def __init__(self, program, source, actuator, table, packer=None, behind: str = "merge",
                 stall_s: float = 5.0, max_s: float | None = None, latency_ms: float | None = None,
                 horizon: str = "measured", out=None, progress: bool = False, phi_source: str = "readout",
                 track_n: int = 4, rearm_px: float = 0.0, grow: bool = False, headroom: float = 2.0,
                 max_growth_log2: int = 6):
        if behind not in BEHIND:
            raise ValueError(f"behind must be one of {BEHIND}, got {behind!r}")
        if horizon not in HORIZONS:
            raise ValueError(f"horizon must be one of {HORIZONS}, got {horizon!r}")
        self.horizon = horizon
        self.program, self.source, self.actuator, self.table = program, source, actuator, table
        self.packer = packer or AECP()
        self.behind, self.stall_s, self.max_s = behind, float(stall_s), max_s
        self.latency_s = (network_latency_ms(program.graph) if latency_ms is None else float(latency_ms)) / 1000.0
        self.out = Path(out) if out is not None else None
        self.progress = progress
        self.decoder = LoopDecoder(table.view, phi_source=phi_source, track_n=track_n)
        self.policy = StrikePolicy(table.regime, table.size, table.policy_table(), latency_s=self.latency_s,
                                   rearm_px=rearm_px)
        self.records: list[PackageRecord] = []
        self.closes: list[float] = []   # wall time every package closed (merged or not)
        self.dropped_packages = 0
        self.late_events = 0  # ON events that came after their package had closed (StreamPackager.late)
        self.late_ms = 0.0    # the most one of them was late by
        n0 = getattr(self.packer, "n_evt", None)
        self.grow = bool(grow) and n0 is not None
        if self.grow and (headroom <= 0 or max_growth_log2 < 0):
            raise ValueError(f"grow needs headroom > 0 and max_growth_log2 >= 0, got {headroom}, {max_growth_log2}")
        self.headroom, self.max_growth_log2 = float(headroom), int(max_growth_log2)
        self.cost_a = self.cost_b = 0.0  # a step of n events costs a + b n seconds (measured by warm_up)
        self._count = n0
        self._gap = 0.0  # s between the last two chunks with events
        self._shown, self._so_far = 0, [0, 0, 0]  # the progress bar's: records counted; events, merged, missed
        self._warm = False  # warm_up has run (run() does it when the caller has not)

    # ------------------------------------------------------------------
    def warm_up(self) -> None:
        """Step the network, the decoder and the policy on made-up packages before the stream starts, so
        the first real package does not pay for caches and compiled code: first a ball (n0 ON events
        within 4 px of the input's centre over one of the paper's 16.7 ms windows, so the filter map
        spikes and the decoder's cluster code runs: on a fresh checkout it compiled during the first real
        package, 0.19 s on an idle machine), then n0 and 16 n0 random ON events over one step, timed: with
        ``grow``, their costs give the model a + b n. Nothing is sent and the loop starts from a fresh
        state afterwards. Before them, made-up sensor events through the table's crop and a packager
        (compiled on first use too: 0.44 s and 0.16 s on a fresh checkout, idle)."""
        n0 = getattr(self.packer, "n_evt", None) or 500
        h, w = self.table.input_size, self.table.input_size
        rng = np.random.default_rng(0)
        sw, sh = self.table.sensor
        raw = make_events(rng.integers(0, sw, n0), rng.integers(0, sh, n0), np.sort(rng.integers(0, 1000, n0)),
                          rng.integers(0, 2, n0))
        StreamPackager(self.packer, 0).feed(self.table.to_input(raw), 1000)
        dt = self.program.dt
        ball_steps = max(1, int(round(16.7 / dt)))
        costs = []
        for k, n in enumerate((n0, n0, 16 * n0)):
            self.program.reset()
            self.decoder.reset()
            self.policy.reset()
            if k == 0:  # the ball
                ev = make_events(w // 2 + rng.integers(-4, 5, n), h // 2 + rng.integers(-4, 5, n),
                                 np.sort(rng.integers(0, 16_700, n)), np.ones(n, np.int64))
                span_us, d = 16_700, ball_steps
            else:
                ev = make_events(rng.integers(0, w, n), rng.integers(0, h, n), np.sort(rng.integers(0, 1000, n)),
                                 np.ones(n, np.int64))
                span_us, d = 1000, 1
            t0 = time.monotonic()
            rec = self.program.step(retime(ev, 0, span_us, self.program.t, d, dt), d * dt)
            state = self.decoder.decode(rec, 0.0, span_us / 1e6)
            self.policy.act(state, span_us / 1e6)
            costs.append((n, time.monotonic() - t0))
        (n1, c1), (n2, c2) = costs[1:]
        self.cost_b = max((c2 - c1) / (n2 - n1), 0.0)
        self.cost_a = max(c1 - self.cost_b * n1, 0.0)
        self._warm = True

    def _counts(self) -> list[int]:
        """The counts a package may close at: n0 * 2**k, k = 0 .. max_growth_log2."""
        return [self.packer.n_evt << k for k in range(self.max_growth_log2 + 1)]

    def _first_count(self, rate_per_s: float, span_s: float) -> int:
        """The count for the first chunk's rate of packaged events, by the warm-up's cost model, and no
        shorter than the chunk's own span (the next chunk is not in hand before then)."""
        counts = self._counts()
        return next((n for n in counts if n >= self.headroom * max(self.cost_a + self.cost_b * n, span_s) * rate_per_s),
                    counts[-1])

    def _next_count(self, current: int, n_events: int, cost_s: float, window_s: float) -> int:
        """The count after a step of ``n_events`` over a ``window_s`` window that cost ``cost_s``."""
        if n_events <= 0 or window_s <= 0:
            return current
        excess = cost_s * self.headroom / window_s
        if excess > 1.0:
            counts = self._counts()
            return max(current, next((n for n in counts if n >= n_events * excess), counts[-1]))
        if excess < 0.25:
            return max(self.packer.n_evt, current // 2)
        return current

    def run(self) -> dict:
        if self.source is None:
            raise ValueError("LiveLoop.run needs a source: set loop.source after warm_up()")
        if not self._warm:
            self.warm_up()
        self.program.reset()
        self.decoder.reset()
        self.policy.reset()
        packager = None
        arrivals_t, arrivals_w = [], []   # newest event time (µs) of each chunk and its arrival
        newest_t = newest_w = None
        counted = False
        last_data = t_start = time.monotonic()
        busy = 0.0  # s spent stepping since the last data: the loop's own work, not the stream's silence
        ended = "stream closed"
        bar = None
        shown = 0.0
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(unit="pk", desc=f"live {self.program.target}")
        ready = getattr(self.source, "ready", None)
        try:
            while True:
                try:
                    batch = [next(self.source)]
                except StopIteration:
                    break
                over = False  # the stream ended while the loop took what it held
                if ready is not None and len(batch[0].events):
                    # behind, the chunks already in hand are packages waiting too: take them all before
                    # stepping, so ``behind`` sees every package that has closed
                    while ready():
                        try:
                            batch.append(next(self.source))
                        except StopIteration:
                            over = True
                            break
                self._t_work = time.monotonic()  # the loop's work on these chunks starts (crop, packaging, steps)
                self.actuator.tick()
                closed = []
                for chunk in batch:
                    now = chunk.arrival_s
                    ev = self.table.to_input(chunk.events)
                    if len(chunk.events):
                        self._gap = now - last_data  # no package can be decided before the chunk that closes it is in hand
                        last_data, busy = now, 0.0
                        newest_t, newest_w = int(chunk.events["t"][-1]), now
                        if packager is None:
                            packager = StreamPackager(self.packer, int(chunk.events["t"][0]))
                        arrivals_t.append(newest_t)
                        arrivals_w.append(now)
                    if self.grow and not counted and len(ev) > 1 and packager is not None:
                        counted = True  # the first chunk's rate sets the first count
                        on = int(np.count_nonzero(ev["p"] == 1)) if self.packer.positive_only else len(ev)
                        span_us = max(int(ev["t"][-1]) - int(ev["t"][0]), 1)
                        packager.packer = dataclasses.replace(
                            self.packer, n_evt=self._first_count(on / span_us * 1e6, span_us / 1e6))
                    if packager is not None:
                        # the camera's clock: a chunk with events completes the stream up to its newest one
                        # (running the clock on by the wall time from a chunk read late closed windows the
                        # next chunks' events belonged in); only a quiet source, nothing in hand, lets the
                        # clock run on by the wall time, held back by the most an event has come late
                        cam_now = newest_t if len(chunk.events) else newest_t + max(
                            int((time.monotonic() - newest_w) * 1e6) - packager.late_us, 0)
                        self._count = getattr(packager.packer, "n_evt", None)  # what closes in this feed closes at
                        if len(ev) or cam_now > newest_t:
                            closed += packager.feed(ev, cam_now)
                if closed:
                    t_busy = time.monotonic()
                    self._handle(closed, arrivals_t, arrivals_w, packager)
                    busy += time.monotonic() - t_busy
                    if bar is not None:
                        bar.update(len(closed))
                        if time.monotonic() - shown > 0.25:  # the load, four times a second
                            shown = time.monotonic()
                            bar.set_postfix_str(self._load_line(shown - t_start), refresh=False)
                if over:
                    break
                if now - last_data - busy > self.stall_s:
                    ended = f"stream stalled for {self.stall_s:g} s"
                    break
                if self.max_s is not None and now - t_start > self.max_s:
                    ended = f"time limit {self.max_s:g} s"
                    break
            if packager is not None:  # the last, possibly short, package: nothing that arrived is left out
                rest = packager.flush()
                if rest:
                    self._handle(rest, arrivals_t, arrivals_w, packager)
        except KeyboardInterrupt:
            ended = "interrupted (Ctrl-C)"
        finally:
            if bar is not None:
                bar.close()
            self.source.close()
            self.late_events = packager.late if packager is not None else 0
            self.late_ms = packager.late_us / 1000.0 if packager is not None else 0.0
        wall = time.monotonic() - t_start
        report = self.report(ended, wall)
        self.actuator.close()
        if self.out is not None:
            self.write(report)
        return report

    # ------------------------------------------------------------------
    def _handle(self, closed: list[Package], arrivals_t, arrivals_w, packager: StreamPackager) -> None:
        """Step the network on the packages that closed, by the ``behind`` policy (and, with ``grow``, set
        the packager's next count)."""
        t_seen = time.monotonic()

        def wall_of(t_us: int) -> float:
            """When the stream reached camera time ``t_us``: the chunk that brought it, or, when it came
            in a quiet spell, the previous chunk's arrival plus the elapsed camera time."""
            k = bisect.bisect_left(arrivals_t, t_us)
            w = arrivals_w[k] if k < len(arrivals_w) else t_seen
            if k > 0:
                w = min(w, arrivals_w[k - 1] + (t_us - arrivals_t[k - 1]) / 1e6)
            return min(w, t_seen)

        self.closes.extend(wall_of(p.t_end_us - 1) for p in closed)
        if len(closed) > 1 and self.behind == "drop":
            self.dropped_packages += len(closed) - 1
            closed = closed[-1:]
        parts = [p.events for p in closed if len(p)]
        pk = Package(np.concatenate(parts) if parts else closed[-1].events[:0], closed[0].t_start_us,
                     closed[-1].t_end_us)
        arrival = wall_of(int(pk.events["t"][-1])) if len(pk) else self.closes[-1]
        prog = self.program
        dur_s = (pk.t_end_us - pk.t_start_us) / 1e6
        d = max(1, int(round(dur_s * 1000.0 / prog.dt)))
        rec = prog.step(retime(pk.events, pk.t_start_us, pk.t_end_us, prog.t, d, prog.dt), d * prog.dt)
        state = self.decoder.decode(rec, pk.t_start_us / 1e6, pk.t_end_us / 1e6)
        late = time.monotonic() - arrival if self.horizon == "measured" else 0.0
        left, right = self.policy.act(state, dur_s, horizon_s=dur_s + self.latency_s + late)
        done = time.monotonic()
        sent = None
        if left or right:
            self.actuator.send(left, right)
            sent = time.monotonic()
        if self.grow:  # the count follows what this step cost against its window
            n = self._next_count(packager.packer.n_evt, len(pk), max(done - self._t_work, self._gap), dur_s)
            self._t_work = done  # a chunk's next package is charged from here
            if n != packager.packer.n_evt:
                packager.packer = dataclasses.replace(packager.packer, n_evt=n)
        self.records.append(PackageRecord(len(self.records), pk.t_start_us, pk.t_end_us, len(pk), len(closed),
                                          arrival, self.closes[-1], done, sent, left, right, state is not None,
                                          len(self.closes) - 1, n_evt=self._count))
        # forget arrivals the next packages can no longer need
        k = bisect.bisect_left(arrivals_t, pk.t_start_us)
        if k > 256:
            del arrivals_t[:k - 1], arrivals_w[:k - 1]

    def _load_line(self, elapsed_s: float) -> str:
        """What the progress bar shows while the loop runs: events stepped per second, the packages merged
        (they waited for the loop) and the deadlines missed so far, and the package count."""
        recs, k = self.records, self._shown
        while k < len(recs) and recs[k].close_index + 1 < len(self.closes):  # those whose deadline is known
            r = recs[k]
            self._so_far[0] += r.events
            self._so_far[1] += r.packages - 1
            self._so_far[2] += r.done_s > self.closes[r.close_index + 1]
            k += 1
        self._shown = k
        events, merged, missed = self._so_far
        return (f"{events / max(elapsed_s, 1e-9) / 1e6:.2f} M ev/s, {merged} merged, {missed} missed"
                + (f", n_evt {self._count}" if self._count is not None else ""))

    # ------------------------------------------------------------------
    def report(self, ended: str, wall_s: float) -> dict:
        for r in self.records:  # the deadline: the next package's close
            j = r.close_index
            r.deadline_s = self.closes[j + 1] if 0 <= j < len(self.closes) - 1 else None
        recs = self.records
        with_deadline = [r for r in recs if r.deadline_s is not None]
        missed = sum(r.missed for r in with_deadline)
        merged = sum(r.packages - 1 for r in recs)
        stats = self.actuator.stats()
        src = self.source.stats.to_dict()
        return {
            "ended": ended, "wall_s": wall_s, "backend": self.program.target, "table": self.table.name,
            "source": getattr(self.source, "name", "source"), "packaging": type(self.packer).__name__,
            "behind_policy": self.behind,
            "packages_closed": len(self.closes), "steps": len(recs),
            "package_growth": self._growth(),
            "packages_merged": merged if self.behind == "merge" else 0,
            "packages_dropped": self.dropped_packages,
            "deadline_misses": missed, "deadline_miss_fraction": missed / len(with_deadline) if with_deadline else 0.0,
            "events_in": src["events"], "events_stepped": int(sum(r.events for r in recs)),
            "events_late": self.late_events, "events_late_max_ms": self.late_ms,
            "ball_seen_fraction": sum(r.seen for r in recs) / len(recs) if recs else 0.0,
            "latency_event_to_decision_ms": percentiles(r.latency_ms for r in recs),
            "latency_event_to_command_ms": percentiles(r.command_latency_ms for r in recs),
            "latency_close_to_decision_ms": percentiles(r.loop_delay_ms for r in recs),
            "commands": {"left": sum(r.left for r in recs), "right": sum(r.right for r in recs)},
            "network_latency_ms": self.latency_s * 1000.0,
            **stats, "source_stats": src, "game": self.source.game_metrics() if hasattr(self.source, "game_metrics")
            else None,
        }

    def _growth(self) -> dict:
        """How far packages grew under load: the steps stepped at each count, and the cost model."""
        counts = Counter(r.n_evt for r in self.records if r.n_evt is not None)
        return {"enabled": self.grow, "n_evt": getattr(self.packer, "n_evt", None),
                "n_evt_max": max(counts, default=None),
                "steps_by_n_evt": {str(k): v for k, v in sorted(counts.items())},
                "step_cost_ms": {"fixed": self.cost_a * 1000.0, "per_1000_events": self.cost_b * 1e6}}

    def write(self, report: dict) -> None:
        """``live_report.json``, ``live_report.md`` and ``live_packages.csv`` in ``out``, each written
        whole or not at all (``snn_graph.atomic``), so an interrupted write never leaves half a report."""
        self.out.mkdir(parents=True, exist_ok=True)
        write_text(self.out / "live_report.json", json.dumps({**report, "written_by": provenance()}, indent=1) + "\n")
        write_text(self.out / "live_report.md", render_markdown(report))
        t0 = self.records[0].arrival_s if self.records else 0.0
        names = list(PackageRecord.__dataclass_fields__) + ["missed"]

        def column(k: str) -> str:  # wall times are written as ms from the first package's arrival
            return k[:-2] + "_ms" if k.endswith("_s") else k

        with atomic_open(self.out / "live_packages.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=[column(n) for n in names])
            w.writeheader()
            for r in self.records:
                d = asdict(r)
                for k in ("arrival_s", "close_s", "done_s", "sent_s", "deadline_s"):
                    d[k] = None if d[k] is None else round((d[k] - t0) * 1000.0, 3)
                d["missed"] = r.missed
                w.writerow({column(k): v for k, v in d.items()})


def _fmt(p: dict) -> str:
    if not p["n"]:
        return "none"
    return f"p50 {p['p50']:.1f} ms, p95 {p['p95']:.1f} ms, p99 {p['p99']:.1f} ms (max {p['max']:.1f}; n = {p['n']})"


def summary_lines(r: dict) -> list[str]:
    return [
        f"ended: {r['ended']} after {r['wall_s']:.1f} s on {r['backend']} ({r['source']} -> {r['actuator']})",
        f"packages: {r['packages_closed']} closed, {r['steps']} network steps; behind policy '{r['behind_policy']}': "
        f"{r['packages_merged']} merged, {r['packages_dropped']} dropped",
        *([f"packages grew under load: {g['n_evt']} -> up to {g['n_evt_max']} events (steps by count: "
           + ", ".join(f"{k}: {v}" for k, v in g["steps_by_n_evt"].items())
           + f"; a step costs {g['step_cost_ms']['fixed']:.2f} ms + {g['step_cost_ms']['per_1000_events']:.3f} ms "
             "per 1,000 events)"]
          if (g := r.get("package_growth")) and g["enabled"] and g["n_evt_max"] != g["n_evt"] else []),
        f"deadline misses: {r['deadline_misses']} ({100 * r['deadline_miss_fraction']:.1f} % of packages with a "
        f"next package)",
        f"event -> decision: {_fmt(r['latency_event_to_decision_ms'])}",
        f"event -> command:  {_fmt(r['latency_event_to_command_ms'])}",
        f"package close -> decision: {_fmt(r['latency_close_to_decision_ms'])}",
        f"commands: {r['commands']['left']} left, {r['commands']['right']} right; sent {r['commands_sent']}, "
        f"dropped {r['commands_dropped']}, acks {r['acks']}",
        *([f"game: {g['episodes']} balls, {g['hits']} hits of {g['actions']} flipper actions "
           f"(hit rate {100 * g['hit_rate']:.1f} %)"] if (g := r.get("game")) else []),
        f"events: {r['events_in']:,} in, {r['events_stepped']:,} stepped (ON events in packages); source skipped "
        f"{r['source_stats']['dropped_events']} events and {r['source_stats']['corrupt_chunks']} corrupt chunks",
        *([f"late events: {r['events_late']:,} came after their package had closed, up to "
           f"{r['events_late_max_ms']:.3f} ms (stepped in the next one)"]
          if r.get("events_late") else []),
    ]


def render_markdown(r: dict) -> str:
    lines = ["# Live run", "", *[f"- {x}" for x in summary_lines(r)], ""]
    if r.get("warnings"):
        lines += ["## Warnings", "", *[f"- {w}" for w in r["warnings"]], ""]
    lines += ["Latencies are wall-clock on this machine: arrival of a package's last event -> the network's",
              "decision (or the command leaving for the actuator). A deadline is the next package's close.", "",
              f"Written by {provenance()}.", ""]
    return "\n".join(lines)

