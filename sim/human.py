"""Human play of the interactive PinballSim in a pygame window.

Left/right arrow (or A / L) trigger the flippers on key press: a held key
does not repeat, as in the paper's user studies, and the solid regime's
cooldown (one trigger per 10 frames) applies. After every ball the episode
table (hits, actions, contacts) is written to a CSV, so new human baselines
can be collected. Runs headless with SDL_VIDEODRIVER=dummy.
"""

from __future__ import annotations

import csv
import os

import numpy as np

from snn_graph.atomic import atomic_open

from .pinball import EpisodeStats, PinballSim
from .render import Renderer, View

CSV_FIELDS = ["player", "regime", "episode", "frames", "actions", "hits", "misses", "bounces", "wall_contacts",
              "rejected", "relaunches", "end"]


def write_episodes(path, episodes: list[EpisodeStats], regime: str, player: str = "") -> None:
    with atomic_open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=CSV_FIELDS)
        w.writeheader()
        for e in episodes:
            w.writerow({"player": player, "regime": regime, **e.to_dict()})


def play(regime: str = "binary", balls: int = 100, out_csv: str = "human_episodes.csv", seed: int = 0,
         fps: float = 60.0, scale: float = 1.5, max_frames: int | None = None, realtime: bool = True,
         player: str = "", on_frame=None) -> list[EpisodeStats]:
    """Play ``balls`` episodes; returns the episode table (also written to ``out_csv``).

    ``max_frames`` stops early (tests); ``realtime=False`` does not wait for
    the frame clock; ``on_frame(frame)`` is called before each frame's input
    is read (tests post scripted key events there).
    """
    import pygame

    sim = PinballSim(regime, seed=seed, fps=fps, log_ground_truth=False)
    t = sim.table
    out_w = int(round(t.width * scale))
    view = View(0.0, 0.0, t.width, out_w, height=t.height)
    renderer = Renderer(view, t)
    pygame.init()
    try:
        screen = pygame.display.set_mode((view.shape[1], view.shape[0]))
        pygame.display.set_caption(f"PinballSim ({regime} flippers) - left/right arrows, Esc quits")
        clock = pygame.time.Clock()
        font = pygame.font.Font(None, 22)
        left_keys = {pygame.K_LEFT, pygame.K_a}
        right_keys = {pygame.K_RIGHT, pygame.K_l}
        frame, written, running = 0, 0, True
        while running and len(sim.episodes) < balls and (max_frames is None or frame < max_frames):
            if on_frame is not None:
                on_frame(frame)
            left = right = False
            for ev in pygame.event.get():
                if ev.type == pygame.QUIT or (ev.type == pygame.KEYDOWN and ev.key == pygame.K_ESCAPE):
                    running = False
                elif ev.type == pygame.KEYDOWN:
                    left |= ev.key in left_keys
                    right |= ev.key in right_keys
            sim.step(left, right)
            frame += 1
            img = renderer.render(sim.scene())
            rgb = np.repeat((np.clip(img, 0, 1) * 255).astype(np.uint8).T[:, :, None], 3, axis=2)
            surf = pygame.surfarray.make_surface(rgb)
            x0, y0, s = t.fov
            pygame.draw.rect(surf, (255, 255, 255), pygame.Rect(int(x0 * scale), int(y0 * scale),
                                                                int(s * scale), int(s * scale)), 1)
            screen.blit(surf, (0, 0))
            m = sim.stats
            txt = f"ball {len(sim.episodes) + 1}/{balls}  hits {m.hits}  actions {m.actions}"
            screen.blit(font.render(txt, True, (255, 200, 0)), (6, 6))
            pygame.display.flip()
            if len(sim.episodes) > written:  # save after every ball, so a quit loses nothing
                write_episodes(out_csv, sim.episodes, regime, player)
                written = len(sim.episodes)
            if realtime:
                clock.tick(fps)
    finally:
        pygame.quit()
    write_episodes(out_csv, sim.episodes, regime, player)
    return sim.episodes


def headless_env() -> None:
    """Let pygame open its window without a display (tests, servers)."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
