"""The live loop's report as a user reads it (closed_loop/live.py): the latency percentiles worked by hand,
and the summary and the Markdown report of a report written out by hand, line for line. The loop's runs
that produce such reports are in tests/test_live.py."""

from __future__ import annotations

import json

import pytest

from closed_loop.live import _fmt, percentiles, render_markdown, summary_lines
from snn_graph.cache import project_version


def test_percentiles_of_four_latencies_by_hand():
    """numpy's default (linear) percentiles of 1, 2, 3, 4 ms: rank q (n - 1), so p50 = 2.5, p95 = 1 + 0.95 x 3
    = 3.85, p99 = 3.97; a None (a package with no command) is not a latency."""
    p = percentiles([None, 4.0, 1.0, 3.0, 2.0])
    assert p == {"n": 4, "p50": 2.5, "p95": pytest.approx(3.85), "p99": pytest.approx(3.97), "max": 4.0}
    assert percentiles([None]) == {"n": 0, "p50": None, "p95": None, "p99": None, "max": None}
    assert _fmt(p) == "p50 2.5 ms, p95 3.8 ms, p99 4.0 ms (max 4.0; n = 4)"  # 3.85 is 3.8499... in floats
    assert _fmt(percentiles([])) == "none"


def report(**over) -> dict:
    """A report as LiveLoop.report writes one, every figure chosen by hand."""
    lat = {"n": 4, "p50": 1.25, "p95": 2.5, "p99": 3.75, "max": 4.0}
    r = {"ended": "stream closed", "wall_s": 12.34, "backend": "torch", "source": "dv", "actuator": "udp://10.0.0.2:5005",
         "packages_closed": 120, "steps": 100, "behind_policy": "merge", "packages_merged": 20, "packages_dropped": 0,
         "package_growth": {"enabled": True, "n_evt": 500, "n_evt_max": 2000,
                            "steps_by_n_evt": {"500": 60, "1000": 30, "2000": 10},
                            "step_cost_ms": {"fixed": 0.25, "per_1000_events": 0.0625}},
         "deadline_misses": 3, "deadline_miss_fraction": 3 / 99,
         "latency_event_to_decision_ms": lat, "latency_event_to_command_ms": {"n": 0},
         "latency_close_to_decision_ms": lat, "commands": {"left": 7, "right": 5}, "commands_sent": 12,
         "commands_dropped": 1, "acks": 11,
         "game": {"episodes": 2, "hits": 4, "actions": 9, "hit_rate": 4 / 9},
         "events_in": 1234567, "events_stepped": 654321,
         "source_stats": {"dropped_events": 8, "corrupt_chunks": 2}, "warnings": []}
    r.update(over)
    return r


def test_the_summary_of_a_report_line_for_line():
    assert summary_lines(report()) == [
        "ended: stream closed after 12.3 s on torch (dv -> udp://10.0.0.2:5005)",
        "packages: 120 closed, 100 network steps; behind policy 'merge': 20 merged, 0 dropped",
        "packages grew under load: 500 -> up to 2000 events (steps by count: 500: 60, 1000: 30, 2000: 10; a step "
        "costs 0.25 ms + 0.062 ms per 1,000 events)",
        "deadline misses: 3 (3.0 % of packages with a next package)",
        "event -> decision: p50 1.2 ms, p95 2.5 ms, p99 3.8 ms (max 4.0; n = 4)",
        "event -> command:  none",
        "package close -> decision: p50 1.2 ms, p95 2.5 ms, p99 3.8 ms (max 4.0; n = 4)",
        "commands: 7 left, 5 right; sent 12, dropped 1, acks 11",
        "game: 2 balls, 4 hits of 9 flipper actions (hit rate 44.4 %)",
        "events: 1,234,567 in, 654,321 stepped (ON events in packages); source skipped 8 events and 2 corrupt chunks",
    ]


@pytest.mark.parametrize("growth", [None, {"enabled": False, "n_evt": 500, "n_evt_max": 500},
                                    {"enabled": True, "n_evt": 500, "n_evt_max": 500}])
def test_no_growth_line_when_packages_did_not_grow_and_no_game_line_without_a_game(growth):
    lines = summary_lines(report(package_growth=growth, game=None))
    assert len(lines) == 8
    assert not any(x.startswith(("packages grew", "game:")) for x in lines)


def test_the_markdown_report_and_its_warnings_section():
    warned = render_markdown(report(warnings=["actuator udp://10.0.0.2:5005: reconnected"])).splitlines()
    assert warned[:3] == ["# Live run", "", "- ended: stream closed after 12.3 s on torch (dv -> udp://10.0.0.2:5005)"]
    k = warned.index("## Warnings")
    assert warned[k:k + 4] == ["## Warnings", "", "- actuator udp://10.0.0.2:5005: reconnected", ""]
    assert warned[k + 4:k + 6] == [
        "Latencies are wall-clock on this machine: arrival of a package's last event -> the network's",
        "decision (or the command leaving for the actuator). A deadline is the next package's close."]
    assert warned[-1].startswith(f"Written by snn-compile {project_version()} (source fingerprint ")
    quiet = render_markdown(report()).splitlines()
    assert "## Warnings" not in quiet and len(quiet) == len(warned) - 4


def test_the_json_report_says_what_wrote_it(tmp_path):
    """``LiveLoop.write``: the report as JSON with ``written_by`` (the version and source fingerprint
    ``--version`` prints) beside its figures."""
    from closed_loop.live import LiveLoop

    loop = LiveLoop.__new__(LiveLoop)  # the writer alone: no network, no stream
    loop.out, loop.records = tmp_path, []
    loop.write(report())
    got = json.loads((tmp_path / "live_report.json").read_text())
    assert got["written_by"].startswith(f"snn-compile {project_version()} (source fingerprint ")
    assert got["deadline_misses"] == 3 and got["package_growth"]["steps_by_n_evt"] == {"500": 60, "1000": 30, "2000": 10}
    assert (tmp_path / "live_packages.csv").read_text().splitlines()[0].startswith("index,t_start_us,t_end_us,")


class _Named:
    """A source with a name, its statistics and (optionally) a game's counts."""

    def __init__(self, name=None, game=None):
        from events.live import SourceStats

        if name is not None:
            self.name = name
        if game is not None:
            self.game_metrics = lambda: game
        self.stats = SourceStats(chunks=4, events=900)


def _loop(records, closes, source):
    """A LiveLoop holding only what ``report`` reads, its packages written by hand."""
    from types import SimpleNamespace

    from closed_loop.actuators import NullActuator
    from closed_loop.live import LiveLoop
    from events.packaging import AECP

    loop = LiveLoop.__new__(LiveLoop)
    loop.records, loop.closes, loop.source = records, closes, source
    loop.actuator, loop.packer, loop.behind, loop.dropped_packages = NullActuator(), AECP(), "merge", 0
    loop.program, loop.table = SimpleNamespace(target="reference"), SimpleNamespace(name="hand")
    loop.grow, loop.cost_a, loop.cost_b, loop.latency_s, loop.late_events = False, 0.0, 0.0, 0.004, 0
    loop.late_ms = 0.0
    return loop


def test_the_report_of_three_packages_by_hand():
    """Closes at 1, 2 and 3 s. Package 0 (closed first) done at 1.5 s, before the next close: on time.
    Package 1 (two merged, closed second) done at 3.5 s, after the next close at 3 s: a miss. Package 2 has
    no next close, so no deadline: 1 miss of 2. Latencies: done - arrival = 500, 1000, 250 ms."""
    from closed_loop.live import PackageRecord

    recs = [PackageRecord(0, 0, 1000, 100, 1, 1.0, 1.0, 1.5, None, False, False, True, close_index=0),
            PackageRecord(1, 1000, 3000, 300, 2, 2.5, 3.0, 3.5, 3.6, True, False, False, close_index=1),
            PackageRecord(2, 3000, 4000, 50, 1, 3.75, 3.9, 4.0, None, False, False, True, close_index=2)]
    r = _loop(recs, [1.0, 2.0, 3.0], _Named("dv", game={"episodes": 1})).report("stream closed", 4.2)
    assert [x.deadline_s for x in recs] == [2.0, 3.0, None] and [x.missed for x in recs] == [False, True, False]
    assert (r["deadline_misses"], r["deadline_miss_fraction"], r["packages_merged"], r["steps"]) == (1, 0.5, 1, 3)
    assert r["packages_closed"] == 3 and r["events_stepped"] == 450 and r["events_in"] == 900
    assert r["ball_seen_fraction"] == pytest.approx(2 / 3)
    assert r["latency_event_to_decision_ms"]["p50"] == pytest.approx(500.0)
    assert r["latency_event_to_decision_ms"]["max"] == pytest.approx(1000.0)
    assert r["latency_event_to_command_ms"] == {"n": 1, "p50": pytest.approx(1100.0), "p95": pytest.approx(1100.0),
                                               "p99": pytest.approx(1100.0), "max": pytest.approx(1100.0)}
    assert r["commands"] == {"left": 1, "right": 0} and r["network_latency_ms"] == pytest.approx(4.0)
    assert (r["source"], r["game"], r["table"], r["backend"]) == ("dv", {"episodes": 1}, "hand", "reference")


def test_the_report_of_no_package_from_a_source_without_a_name():
    r = _loop([], [], _Named()).report("stream stalled for 5 s", 5.0)
    assert (r["steps"], r["deadline_misses"], r["deadline_miss_fraction"], r["ball_seen_fraction"]) == (0, 0, 0.0, 0.0)
    assert r["source"] == "source" and r["game"] is None
