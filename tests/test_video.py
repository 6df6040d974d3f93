"""The video of a closed-loop game (experiments.video, ``snn-pinball loop --video``)."""

import sys

import numpy as np
import pytest
from PIL import Image

from closed_loop.loop import ClosedLoop, Trace
from experiments import video as V
from snn_graph.errors import InputError

VIDEO_S = 2.0


def _rgb(hex_colour):
    h = hex_colour.lstrip("#")
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=np.float64)


def _near(img, colour, tol=60.0):
    """Mask of the pixels of ``img`` (rows, cols, 3) within ``tol`` of ``colour`` (RGB 0..255)."""
    return np.linalg.norm(img.astype(np.float64) - colour, axis=-1) < tol


def _frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
        return out


@pytest.fixture(scope="module")
def game():
    """2.5 s of game with the sP network on torch, the first 2 s kept for a video."""
    from backends import compile
    from pinball_model import load_pinball

    loop = ClosedLoop(compile(load_pinball(), "torch"), regime="binary", seed=0, n_episodes=5, trace=True,
                      max_sim_s=VIDEO_S + 0.5)
    loop.trace = Trace(video_s=VIDEO_S)
    m = loop.run()
    return loop, m


def test_the_trace_keeps_only_the_video_part(game):
    loop, _ = game
    tr = loop.trace
    assert len(tr.frames) == 150  # the whole game, 2.5 s at 60 fps
    assert len(tr.scenes) == 120 and tr.scenes[-1].t_s == pytest.approx(VIDEO_S)
    assert [s.frame for s in tr.scenes] == list(range(120))
    assert tr.packages and max(p.t_end_s for p in tr.packages) <= VIDEO_S + 1e-9
    assert sum(len(s.events) for s in tr.scenes) > 0
    assert set(np.concatenate([s.events[:, 2] for s in tr.scenes])) == {0, 1}  # ON and OFF events
    seen = [p for p in tr.packages if p.state is not None]
    assert seen and all(p.prediction is not None for p in seen)
    assert all(p.ds.shape == (8,) and p.readout.shape == (36,) for p in tr.packages)
    assert sum(int(p.ds.sum()) for p in tr.packages) > 0 and sum(int(p.readout.sum()) for p in tr.packages) > 0
    assert not Trace().keeps(0.5)  # without video_s nothing is kept


def test_frame_plan_covers_every_game_frame_once():
    assert V.frame_plan(120, 60.0, 30.0) == [(2 * k, 2 * k + 2) for k in range(60)]
    assert V.frame_plan(3, 60.0, 60.0) == [(0, 1), (1, 2), (2, 3)]
    for n, fps in ((121, 30.0), (50, 25.0), (7, 13.0)):
        plan = V.frame_plan(n, 60.0, fps)
        assert plan[0][0] == 0 and plan[-1][1] == n
        assert all(a < b and b == c for (a, b), (c, _) in zip(plan, plan[1:]))
        assert len(plan) == int(np.ceil(n * fps / 60.0 - 1e-9))
    with pytest.raises(InputError, match="video-fps"):
        V.frame_plan(10, 60.0, 120.0)


def test_gif_shows_the_game_the_commands_and_the_report_embeds_it(game, tmp_path):
    from experiments.game_report import write_game

    loop, m = game
    path = tmp_path / "clip.gif"
    info = V.write_video(loop, path, fps=30.0)
    assert path.is_file() and not list(tmp_path.glob(".*tmp*"))  # written atomically: no temporary left
    frames = _frames(path)
    assert len(frames) == info.n_frames == 60  # 120 game frames at 60 fps shown at 30 fps
    assert frames[0].shape == (V.FIG_PX[1], V.FIG_PX[0], 3)
    # the flipper a command acts on is filled with the highlight colour, the other one is not
    tr = loop.trace
    hl = _rgb(V.HIGHLIGHT)
    acted = [k for k, c in enumerate(info.commands) if any(c)]
    idle = [k for k, c in enumerate(info.commands) if not any(c)]
    assert acted and idle
    for c in tr.commands:  # every command acting in the clip flags the video frame that covers its game frame
        if c[1] < 120:
            k = c[1] // 2
            assert (not c[3] or info.commands[k][0]) and (not c[4] or info.commands[k][1])
    assert len(acted) == len({c[1] // 2 for c in tr.commands if c[1] < 120})

    def highlight_at_flipper(k, side):
        _, b = V.frame_plan(120, 60.0, 30.0)[k]
        ax_, ay_, bx_, by_, *_ = tr.scenes[b - 1].scene.capsules[side]
        c, r = info.to_px((ax_ + bx_) / 2, (ay_ + by_) / 2)
        box = frames[k][int(r) - 6:int(r) + 7, int(c) - 6:int(c) + 7]
        return int(_near(box, hl).sum())

    for k in acted:
        for side in (0, 1):
            if info.commands[k][side]:
                assert highlight_at_flipper(k, side) >= 5, (k, side)
            else:
                assert highlight_at_flipper(k, side) == 0, (k, side)
    for k in idle:
        assert highlight_at_flipper(k, 0) == 0 and highlight_at_flipper(k, 1) == 0, k
    # the camera's ON events are drawn in the camera panel
    c0, r0, c1, r1 = (int(round(v)) for v in info.camera_box)
    on = [int(_near(f[r0:r1, c0:c1], np.array(V.ON_RGB) * 255, 40).sum()) for f in frames]
    assert max(on) > 20
    # the video's frames differ (the game moves): not one picture repeated
    assert sum(not np.array_equal(a, b) for a, b in zip(frames, frames[1:])) >= 50
    out = tmp_path / "report"
    write_game(loop, m, out, video=path)
    assert "![the game](../clip.gif)" in (out / "report.md").read_text()
    write_game(loop, m, out, video=tmp_path / "missing.gif")
    assert "missing.gif" not in (out / "report.md").read_text()


def test_mp4_is_written_with_ffmpeg(game, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    loop, _ = game
    info = V.write_video(loop, tmp_path / "clip.mp4", fps=15.0)
    assert info.n_frames == 30
    data = (tmp_path / "clip.mp4").read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 10_000


def test_unknown_suffix_and_missing_ffmpeg_are_clear_errors(tmp_path, monkeypatch, capsys):
    from snn_compile.pinball_cli import main

    with pytest.raises(InputError, match=r"\.avi.*\n.*OUT\.gif"):
        V.check_video_path(tmp_path / "x.avi")
    with pytest.raises(InputError, match="suffix"):
        V.check_video_path(tmp_path / "x")
    # the CLI checks before it plays: exit 2, one error line, no traceback, nothing written
    assert main(["loop", "--decoder", "oracle", "--episodes", "1", "--out", str(tmp_path / "g"),
                 "--video", str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snn-pinball: error: --video") and "Traceback" not in err
    assert not (tmp_path / "g").exists()
    assert main(["loop", "--decoder", "oracle", "--episodes", "1", "--out", str(tmp_path / "g"),
                 "--video", str(tmp_path / "x.gif"), "--video-s", "0"]) == 2
    assert "--video-s" in capsys.readouterr().err
    # no ffmpeg anywhere: .mp4 is refused with the way out
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    monkeypatch.setattr(V.shutil, "which", lambda name: None)
    with pytest.raises(InputError, match=r"(?s)ffmpeg.*\.gif.*imageio-ffmpeg"):
        V.check_video_path(tmp_path / "x.mp4")
    assert V.check_video_path(tmp_path / "x.gif") == tmp_path / "x.gif"
