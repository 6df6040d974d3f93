"""snn-pinball record / frames / play (headless, scripted keys)."""

import csv
import os

import numpy as np
import pytest

from snn_compile.pinball_cli import main


def test_record_minimal_writes_events_and_ground_truth(tmp_path):
    out = tmp_path / "ev.npz"
    assert main(["record", "--sim", "minimal", "--direction", "90", "--speed", "600", "--duration", "0.5",
                 "--quiet", "--out", str(out)]) == 0
    z = np.load(out)
    ev, gt = z["events"], z["ground_truth"]
    assert len(ev) > 1000 and set(ev.dtype.names) == {"x", "y", "t", "p"}
    assert np.allclose(gt["speed"], 600.0) and np.allclose(gt["vy"], -600.0)
    on = ev[ev["p"] == 1]
    assert np.polyfit(on["t"] / 1e6, on["y"].astype(float), 1)[0] < -200  # moving up in the ROI: 300 px/s


def test_record_interactive(tmp_path):
    out = tmp_path / "i.npz"
    assert main(["record", "--sim", "interactive", "--regime", "solid", "--trigger-rate", "4", "--duration", "1",
                 "--quiet", "--out", str(out)]) == 0
    z = np.load(out)
    assert len(z["ground_truth"]) >= 60 * 8 and str(z["regime"]) == "solid"


@pytest.mark.parametrize("argv,word", [
    (["record", "--speed", "fast"], "--speed"),
    (["record", "--speed", "1500"], "outside"),
    (["record", "--refresh", "0"], "--refresh"),
    (["record", "--duration", "-1"], "--duration"),
    (["record", "--out", "/no/such/dir/x.npz"], "does not exist"),
    (["play"], "--human"),
])
def test_bad_arguments_are_clear_errors(argv, word, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert word in err and "Fix:" in err


def test_frames_writes_the_cti_vs_aecp_figure(tmp_path, capsys):
    out = tmp_path / "f.png"
    assert main(["frames", "--speeds", "200,1000", "--out", str(out), "--frames-dir", str(tmp_path / "fr")]) == 0
    assert out.stat().st_size > 5000 and len(os.listdir(tmp_path / "fr")) == 4
    assert "AECP" in capsys.readouterr().out


def test_human_play_headless_with_scripted_keys(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    import pygame

    from sim.human import play

    def keys(frame):  # press left every 15 frames and right every 20, as a player would
        if frame % 15 == 5:
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_LEFT))
        if frame % 20 == 7:
            pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_RIGHT))

    out = tmp_path / "human.csv"
    eps = play("solid", balls=2, out_csv=str(out), max_frames=3000, realtime=False, on_frame=keys, player="t")
    rows = list(csv.DictReader(open(out)))
    assert len(rows) == len(eps) == 2
    assert sum(int(r["actions"]) for r in rows) > 0
    assert all(int(r["hits"]) + int(r["misses"]) <= int(r["actions"]) for r in rows)
    assert rows[0]["regime"] == "solid" and rows[0]["end"] in ("drain", "timeout")
    # and through the CLI, frame-capped, no keys
    assert main(["play", "--human", "--balls", "2", "--max-frames", "30", "--fast", "--out", str(tmp_path / "c.csv")]) == 0
    assert (tmp_path / "c.csv").exists()
