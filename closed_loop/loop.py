"""The closed neuromorphic-perception-to-action (nPA) loop of the paper.

    PinballSim --frame--> Display --> EventCamera (128x128 ROI)      (sim.pipeline)
       ^                                   | events (ON only)
       |                              StreamPackager(AECP 500 ev / 16.7 ms)
       |                                   | package [t_start, t_end)
       |                        program.step(events re-timed, d ms)  (any backend)
       |                                   | Recording
       |                         LoopDecoder -> (x, y, v, phi)        (closed_loop.decoder)
       |                                   |
       +---- flipper commands <---- StrikePolicy                     (closed_loop.policy)

Simulated time and latency (all in game time):

1. A package closes at ``t_end`` (AECP: 500 ON events or 16.7 ms); the
   packager sees the stream frame by frame, so it is handled at the end of
   the game frame in which it closed. Its length is the accumulation window.
2. The package's events are re-timed into the program's next steps: the
   program runs ``d = max(1, round(duration_ms))`` whole 1 ms steps and the
   event times are scaled linearly from ``[t_start, t_end)`` onto
   ``[program.t, program.t + d)`` ms. The program thus sees every package,
   in order, with its internal timing kept to within the rounding (program
   time and game time drift apart by the rounding; no latency is derived
   from program time).
3. The decision from that package is available at ``t_dec = t_end + L_net``,
   ``L_net`` = the longest sum of synaptic delays from the input to an
   output population of the graph (1 + 1 + 2 + 1 = 5 ms for the sP
   network: the paper's "5 ms network latency"). A full package therefore
   gives the paper's reaction time 16.7 + 5 = 21.7 ms.
4. The command is applied at the first game frame that starts at or after
   ``t_dec`` (and never before the frame being simulated): a binary gate then
   sweeps within that frame. The frame quantisation (0..16.7 ms at 60 fps) is
   reported as ``command_delay_ms`` (mean t_apply - t_end).
5. The policy predicts the ball position ``horizon`` ahead: "paper" = the
   package duration + L_net (the paper's constant-velocity step); "apply" =
   from the time the decoded state refers to until the middle of the frame in
   which the command acts (it knows the frame quantisation).

Wall time of every ``program.step`` is measured (``step_ms_*``); it is the
simulation's cost on this machine, not part of the simulated latency.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.display import Display
from events.packaging import AECP, StreamPackager
from sim.pinball import PinballSim
from sim.pipeline import EventPipeline
from snn_graph.program import EVENT_DTYPE
from pinball_model.state import BallState

from .decoder import LoopDecoder
from .policy import NOMINAL_SIZE, StrikePolicy, parse_size

DECODERS = ("network", "oracle")
HORIZONS = ("paper", "apply")
#: the decoder's and policy's settings by name (``ClosedLoop`` keywords). "paper": the paper's loop (the
#: readout's angle, speed from successive positions, horizon package + latency, nominal region, a strike on
#: every entry). "tracked": beyond the paper, the winner of ``snn-pinball tune --stage loop``
#: (``experiments.loop_tune``, docs/tuning/loop.md): velocity from a least-squares track, one strike per
#: approach, the horizon until the command acts.
LOOPS = {
    "paper": {"phi_source": "readout", "track_n": 4, "rearm_px": 0.0, "size": 5, "horizon": "paper"},
    "tracked": {"phi_source": "track", "track_n": 5, "rearm_px": 40.0, "size": 4, "horizon": "apply"},
}


def loop_settings(name: str) -> dict:
    """``LOOPS[name]``, with a clear error for an unknown name."""
    if name not in LOOPS:
        raise ValueError(f"unknown loop {name!r}: choose one of {sorted(LOOPS)}")
    return dict(LOOPS[name])


def network_latency_ms(graph) -> float:
    """Longest sum of synaptic delays (ms) from a SpikeSource to any population,
    along feed-forward projections (recurrent ones, e.g. lateral inhibition,
    are not on the input-output path)."""
    import networkx as nx

    g = nx.DiGraph()
    g.add_nodes_from(graph.populations)
    for p in graph.projections:
        if p.recurrent or p.pre == p.post:
            continue
        d = float(np.max(np.asarray(p.delay, dtype=np.float64)))
        if g.has_edge(p.pre, p.post):
            d = max(d, g[p.pre][p.post]["delay"])
        g.add_edge(p.pre, p.post, delay=d)
    best = {}
    for n in nx.topological_sort(g):
        preds = list(g.predecessors(n))
        best[n] = max((best[u] + g[u][n]["delay"] for u in preds), default=0.0)
    return float(max(best.values(), default=0.0))


def retime(events: np.ndarray, t_start_us: int, t_end_us: int, step0: int, n_steps: int,
           dt_ms: float = 1.0) -> np.ndarray:
    """Map event times from ``[t_start, t_end)`` (µs) linearly onto the
    program's steps ``[step0, step0 + n_steps)``; order is kept."""
    if not len(events):
        return events.copy()
    a = step0 * dt_ms * 1000.0
    span_new = n_steps * dt_ms * 1000.0
    span_old = max(t_end_us - t_start_us, 1)
    if _retimed is not None and events.dtype == EVENT_DTYPE:
        return _retimed(events, float(t_start_us), a, span_new / span_old, a + span_new - 1)
    out = events.copy()
    t = a + (events["t"].astype(np.float64) - t_start_us) * (span_new / span_old)
    out["t"] = np.clip(np.floor(t), a, a + span_new - 1).astype(np.int64)
    return out


def _retimed_py(events, t0, a, scale, last):
    """A copy of ``events`` (``EVENT_DTYPE``) with the new times floor(a + (t - t0) * scale) within
    [a, last], the numpy path's operations in its order, one pass (a closed loop retimes every package)."""
    out = np.empty(events.shape[0], EVENT_DTYPE)
    for k in range(events.shape[0]):
        out[k] = events[k]
        v = math.floor(a + (np.float64(events[k]["t"]) - t0) * scale)
        out[k]["t"] = np.int64(min(max(v, a), last))
    return out


try:
    from numba import njit

    _retimed = njit(cache=True, nogil=True)(_retimed_py)
except ImportError:  # the numpy path serves
    _retimed = None


@dataclass
class Trace:
    """What the loop did, for pictures: per frame the true ball, per package
    the decoded and predicted positions, per command the frame and flipper.

    With ``video_s`` > 0 it also keeps, for the first ``video_s`` seconds of
    game, what a video of the game draws (``experiments.video``): per frame
    the scene and the camera's events (``scenes``), per package the decoded
    state, the prediction and the network's activity (``packages``). Set it
    before ``run()`` (``loop.trace = Trace(video_s=20)``); memory grows with
    ``video_s``, not with the game."""

    frames: list = field(default_factory=list)     # (episode, t_s, x, y)
    decisions: list = field(default_factory=list)  # (episode, t_end_s, x, y, px, py) decoded, predicted
    commands: list = field(default_factory=list)   # (episode, frame, t_s, left, right, x_true, y_true)
    hits: list = field(default_factory=list)       # (episode, t_s, x, y, side)
    video_s: float = 0.0
    scenes: list = field(default_factory=list)     # VideoFrame per game frame while t_s <= video_s
    packages: list = field(default_factory=list)   # VideoPackage per package closed while t_end_s <= video_s

    def keeps(self, t_s: float) -> bool:
        """Whether game time ``t_s`` lies in the part kept for a video."""
        return self.video_s > 0 and t_s <= self.video_s + 1e-9

    def add_frame(self, frame: int, info, scene, events: np.ndarray) -> None:
        xyp = np.empty((len(events), 3), dtype=np.uint16)
        if len(events):
            xyp[:, 0], xyp[:, 1], xyp[:, 2] = events["x"], events["y"], events["p"] > 0
        self.scenes.append(VideoFrame(frame, info.episode, info.t_s, scene, xyp))

    def add_package(self, frame: int, episode: int, pk, state, prediction, rec) -> None:
        ds = readout = None
        if rec is not None:  # the sP network's populations; a network without them shows none
            from pinball_model.builder import DIRECTIONS, ds_name
            from pinball_model.decode import N_READOUT

            sp = rec.spikes
            ds = np.array([len(sp[ds_name(a)][0]) if ds_name(a) in sp else 0 for a in DIRECTIONS], np.int32)
            if "angle_readout" in sp:
                readout = rec.per_neuron("angle_readout", N_READOUT).astype(np.int32)
        st = None if state is None else (state.x, state.y, state.v, state.phi_deg)
        self.packages.append(VideoPackage(frame, episode, pk.t_start_us / 1e6, pk.t_end_us / 1e6, len(pk), st,
                                          prediction, ds, readout))


@dataclass(frozen=True)
class VideoFrame:
    """One game frame for a video: ``scene`` (``sim.render.Scene`` at the frame's end) and the camera's
    events of the frame, ``events[:, 0:3]`` = x, y, ON (1) / OFF (0) in camera px."""

    frame: int
    episode: int
    t_s: float
    scene: object
    events: np.ndarray


@dataclass(frozen=True)
class VideoPackage:
    """One package for a video, handled at the end of game frame ``frame``: its window and event count,
    the decoded ``state`` (x, y, v, phi_deg) or None, the policy's ``prediction`` (x, y) or None, the
    spike counts of the DS populations (ordered as ``pinball_model.builder.DIRECTIONS``) and of the 36
    angle-readout neurons (None with the oracle decoder)."""

    frame: int
    episode: int
    t_start_s: float
    t_end_s: float
    n_events: int
    state: tuple | None
    prediction: tuple | None
    ds: np.ndarray | None
    readout: np.ndarray | None


class ClosedLoop:
    """The nPA loop on one backend. ``run() -> dict`` of metrics (JSON-able).

    ``program``: the sP network compiled for any target with ``step()``
    (reference, torch, brian2; ``backends.compile``): the loop never compiles
    one itself, and needs none with the oracle decoder; ``regime``: binary/solid;
    ``seed``: game and camera seed; ``size``: strike region s1..s9;
    ``n_episodes``: balls to play; ``decoder``: "network" (spikes) or
    "oracle" (the simulator's true state: the policy's ceiling);
    ``latency_ms``: None = the graph's synaptic-delay latency;
    ``max_sim_s`` stops the run (finished episodes are counted);
    ``max_episode_s`` ends a ball that never drains (the sim's timeout);
    ``phi_source``, ``track_n``: the decoder's direction (and with "track"
    speed) source (``closed_loop.decoder``); ``rearm_px``: the policy's
    re-arming distance (``closed_loop.policy``; 0 = the paper's policy).
    """

    def __init__(self, program=None, regime: str = "binary", seed: int = 0, size=NOMINAL_SIZE,
                 n_episodes: int = 10, decoder: str = "network", latency_ms: float | None = None,
                 horizon: str = "paper", trigger: str = "enter", position: str = "cluster",
                 phi_source: str = "readout", speed_model=None, refresh_hz: float | None = 60.0,
                 camera: str = "evk4", n_evt: int = 500, dt_max_ms: float = 16.7, fps: float = 60.0,
                 progress: bool = False,
                 trace: bool = False, max_sim_s: float | None = None, max_episode_s: float = 60.0,
                 table="upstream", rearm_px: float = 0.0, track_n: int = 4):
        if decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {DECODERS}, got {decoder!r}")
        if horizon not in HORIZONS:
            raise ValueError(f"horizon must be one of {HORIZONS}, got {horizon!r}")
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
        if decoder == "network" and program is None:
            raise ValueError("the network decoder needs a compiled program: "
                             "ClosedLoop(backends.compile(load_pinball(), 'torch'), ...)")
        self.backend = program.target if program is not None else "oracle"
        self.regime, self.seed = regime, int(seed)
        self.size, self.n_episodes, self.decoder_kind = parse_size(size), int(n_episodes), decoder
        self.horizon, self.fps, self.progress = horizon, float(fps), progress
        self.refresh_hz, self.camera_preset = refresh_hz, camera
        self.packer = AECP(n_evt, dt_max_ms, positive_only=True)
        self.max_sim_s = max_sim_s if max_sim_s is not None else (max_episode_s + 5.0) * self.n_episodes
        self.program = program
        self.graph = program.graph if program is not None else None
        if latency_ms is None:
            latency_ms = network_latency_ms(self.graph) if self.graph is not None else 5.0
        self.latency_s = float(latency_ms) / 1000.0
        self.sim = PinballSim(regime, seed=self.seed, fps=self.fps, log_ground_truth=False,
                              max_episode_s=max_episode_s, table=table)
        self.table_name = self.sim.table.name or "custom"
        self.policy = StrikePolicy(regime, self.size, self.sim.table, latency_s=self.latency_s, trigger=trigger,
                                   rearm_px=rearm_px)
        self.view = self.sim.view(128)
        self.decoder = LoopDecoder(self.view, speed_model=speed_model, position=position, phi_source=phi_source,
                                   track_n=track_n)
        self.trace = Trace() if trace else None

    # ------------------------------------------------------------------
    def run(self) -> dict:
        sim = self.sim
        sim.reset()
        self.policy.reset()
        self.decoder.reset()
        if self.program is not None:
            self.program.reset()
        camera = None
        if self.camera_preset != "evk4":
            from sim.camera import EventCamera

            camera = EventCamera(self.camera_preset, self.view.shape, seed=self.seed)
        pipe = EventPipeline(sim, Display(self.refresh_hz), camera, seed=self.seed)
        packager = StreamPackager(self.packer, int(round(sim.t * 1e6)))
        pending: dict[int, list[bool]] = {}
        step_wall, loop_wall_0 = [], time.perf_counter()
        n_pk = n_seen = n_events = 0
        durations, cmd_delays, geo = [], [], [0, 0]  # geo: commands, geometric hits
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=self.n_episodes, unit="ep", desc=f"{self.backend} {self.regime} s{self.size}")
        info = None
        tr = self.trace
        while len(sim.episodes) < self.n_episodes and sim.t < self.max_sim_s:
            frame = sim.frame
            cmd = pending.pop(frame, None)
            left, right = (cmd if cmd is not None else (False, False))
            bx, by = (info.x, info.y) if info is not None else (sim.x, sim.y)
            if cmd is not None and tr is not None:
                tr.commands.append((len(sim.episodes), frame, frame / self.fps, left, right, bx, by))
            n_done = len(sim.episodes)
            info, ev = pipe.step(left, right)
            if cmd is not None:
                # the paper's hit criterion: the true ball in the strike region during the
                # frame in which the flipper acts (its path sampled at 5 points)
                ex, ey = (info.x, info.y) if len(sim.episodes) == n_done else (bx, by)
                for side, want in enumerate((left, right)):
                    if want:
                        geo[0] += 1
                        geo[1] += any(self.policy.regions[side].contains(bx + a * (ex - bx), by + a * (ey - by))
                                      for a in (0.0, 0.25, 0.5, 0.75, 1.0))
            if tr is not None:
                tr.frames.append((info.episode, info.t_s, info.x, info.y))
                if tr.keeps(info.t_s):
                    tr.add_frame(frame, info, sim.scene(), ev)
                if info.hit_left or info.hit_right:
                    tr.hits.append((n_done, info.t_s, info.x, info.y, "left" if info.hit_left else "right"))
            if bar is not None and len(sim.episodes) > n_done:
                bar.update(len(sim.episodes) - n_done)
            now_us = int(round(sim.t * 1e6))
            for pk in packager.feed(ev, now_us):
                n_pk += 1
                n_events += len(pk)
                dur_s = (pk.t_end_us - pk.t_start_us) / 1e6
                durations.append(dur_s)
                t_end_s = pk.t_end_us / 1e6
                if self.decoder_kind == "network":
                    d = max(1, int(round(dur_s * 1000.0 / self.program.dt)))
                    ev_p = retime(pk.events, pk.t_start_us, pk.t_end_us, self.program.t, d, self.program.dt)
                    w0 = time.perf_counter()
                    rec = self.program.step(ev_p, d * self.program.dt)
                    step_wall.append(time.perf_counter() - w0)
                    state = self.decoder.decode(rec, pk.t_start_us / 1e6, t_end_s)
                else:
                    state = BallState.from_velocity(info.x, info.y, info.vx, info.vy, sim.t)
                n_seen += state is not None
                t_dec = t_end_s + self.latency_s
                f_cmd = max(int(math.ceil(t_dec * self.fps - 1e-9)), sim.frame)
                h = None
                if self.horizon == "apply" and state is not None:
                    h = max((f_cmd + 0.5) / self.fps - state.t_s, 0.0)
                lft, rgt = self.policy.act(state, dur_s, horizon_s=h)
                if tr is not None and state is not None:
                    tr.decisions.append((len(sim.episodes), t_end_s, state.x, state.y,
                                         *self.policy.last_prediction))
                if tr is not None and tr.keeps(t_end_s):
                    tr.add_package(frame, len(sim.episodes), pk, state, self.policy.last_prediction,
                                   rec if self.decoder_kind == "network" else None)
                if lft or rgt:
                    cur = pending.setdefault(f_cmd, [False, False])
                    cur[0] |= lft
                    cur[1] |= rgt
                    cmd_delays.append(f_cmd / self.fps - t_end_s)
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - loop_wall_0
        m = sim.metrics()
        sw = np.asarray(step_wall) * 1000.0
        dur = np.asarray(durations) * 1000.0
        m.update(
            backend=self.backend if self.decoder_kind == "network" else "oracle", regime=self.regime,
            seed=self.seed, size=self.size, decoder=self.decoder_kind, horizon=self.horizon,
            episodes_requested=self.n_episodes, table=self.table_name, sim_s=float(sim.t),
            wall_s=float(wall),
            realtime_factor=float(sim.t / wall) if wall > 0 else 0.0,
            packages=n_pk, events=n_events, seen_fraction=n_seen / n_pk if n_pk else 0.0,
            package_ms_mean=float(dur.mean()) if len(dur) else 0.0,
            latency_net_ms=self.latency_s * 1000.0,
            reaction_ms_mean=float(dur.mean() + self.latency_s * 1000.0) if len(dur) else 0.0,
            command_delay_ms_mean=float(np.mean(cmd_delays) * 1000.0) if cmd_delays else 0.0,
            step_ms_mean=float(sw.mean()) if len(sw) else 0.0,
            step_ms_p95=float(np.percentile(sw, 95)) if len(sw) else 0.0,
            step_ms_max=float(sw.max()) if len(sw) else 0.0,
            loop_ms_per_package=float(wall * 1000.0 / n_pk) if n_pk else 0.0,
            geometric_hits=geo[1], geometric_hit_rate=geo[1] / geo[0] if geo[0] else 0.0,
            episode_table=[e.to_dict() for e in sim.episodes],
        )
        return m
