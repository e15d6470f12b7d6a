"""``scaffold bench prediction``: human-prediction speed and calibration.

Timing (the paper's settings: deploy/paper.toml, 25 x 20 m, 0.25 m cells, 2 s
horizon at 0.1 s, 5 betas, 11 goals). Ten simulated humans walk the paper's
crossings back and forth among each other (social forces). Mocap reaches the
predictor at ~100 Hz with timing jitter, dropouts, repeated positions and
occasional gaps. One *cycle* per human is what a robot's planning loop does
every 0.1 s: every ``observe()`` since the previous cycle plus one
``predict()`` (which includes building the summed-area tables the collision
query uses). ``update_predict_ms_*`` are wall-clock percentiles of that, per
human per cycle, on this machine (``time.perf_counter``, predictor calls only).

Calibration. Every cycle (sims) or every observation (real files), the 95 %
credible set of the grids 1 s and 2 s ahead is checked against where the
person really was at that time (linearly interpolated between recorded
positions; samples whose truth is not bracketed by frames at most 0.4 s apart
are skipped). Populations:

- ``sim_model``: humans that follow the predictor's own model (Boltzmann
  actions, hidden speed/beta/goal redrawn at the mixing rate);
- ``sim_interacting``: the crowd simulator's humans, which the model does not
  describe (social forces, pass-on-the-right, obstacle avoidance);
- ``pedestrians/<file>``: real ETH/UCY pedestrians (frame, id, x, y; 0.4 s per
  10 frames). The arena is the data's bounding box plus 1 m, there are no
  obstacles, the goals are inferred from where tracks start and end
  (:func:`~scaffold_agents.human_pred.goals.infer_goals`), and every other
  setting is the paper's.

Each is reported for the confidence-aware predictor (``adaptive``) and for the
same predictor with beta fixed to one value (``fixed_beta``, default the most
confident beta, and no unexplained state): no confidence adaptation.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from scaffold_agents.errors import UserError
from scaffold_agents.human_pred.calibration import CoverageTally
from scaffold_agents.human_pred.goals import infer_goals
from scaffold_agents.human_pred.model import boltzmann, q_at_points
from scaffold_agents.human_pred.predictor import HumanPredictor, ModelSettings, PredictionModel
from scaffold_agents.human_pred.risk import CollisionRisk
from scaffold_agents.robot.block_settings import model_from_fleet

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FLEET = ROOT / "deploy" / "paper.toml"
# The ETH/UCY scenes kept in the repository (data/pedestrians/README.md: provenance and credit).
DEFAULT_DATA_DIR = ROOT / "data" / "pedestrians"
FRAME_S = 0.04  # 0.4 s per 10 frames
# The fixed-beta predictor has no confidence adaptation at all: no unexplained state either.
FIXED_SETTINGS = ModelSettings(unexplained_prior=0.0)
LOOKAHEADS = (1.0, 2.0)


def _progress(message: str) -> None:
    print(f"[bench prediction] {message}", file=sys.stderr, flush=True)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", action="append", metavar="FILE", help="a pedestrian file (frame id x y); repeatable. "
                        "Default: every *.txt in the repository's data/pedestrians")
    parser.add_argument("--fleet", default=str(DEFAULT_FLEET),
                        help="fleet file for the simulated runs (default: deploy/paper.toml)")
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds per simulated population")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fixed-beta", type=float, default=None,
                        help="beta of the fixed-beta predictor (default: the largest)")
    parser.add_argument("--no-sim", action="store_true", help="skip the simulated populations (and the timing)")
    parser.add_argument("--no-data", action="store_true", help="skip the real pedestrian files")
    parser.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                        help="replay the pedestrian files K times faster (people K times as fast); K > 0, default 1")


# -- observations ----------------------------------------------------------------------


def mocap_stream(truth_t: np.ndarray, truth_xy: np.ndarray, rng: np.random.Generator, noise_m: float) -> list:
    """Per human, the (t, xy) a mocap system would deliver from truth sampled at ``truth_t``.

    ~100 Hz with 0-2 ms jitter, 2 % dropped frames, 2 % frames that repeat the
    previous position, and on average one 0.3 s gap per 50 s.
    """
    streams = []
    n_t, n_h, _ = truth_xy.shape
    for h in range(n_h):
        out = []
        last = None
        gap_until = -1.0
        for k in range(n_t):
            t = truth_t[k]
            if t < gap_until:
                continue
            if rng.random() < 0.01 * 0.02:
                gap_until = t + 0.3
                continue
            if rng.random() < 0.02:
                continue
            stamp = t + rng.uniform(0.0, 0.002)
            if last is not None and rng.random() < 0.02:
                xy = last
            else:
                xy = truth_xy[k, h] + rng.normal(0.0, noise_m, 2)
            out.append((stamp, xy))
            last = xy
        streams.append(out)
    return streams


def truth_at(times: np.ndarray, xy: np.ndarray, t: float, max_gap_s: float) -> np.ndarray | None:
    """Linear interpolation of a recorded track at t, or None if t is not bracketed closely."""
    i = int(np.searchsorted(times, t - 1e-9))
    if i >= len(times):
        return None
    if abs(times[i] - t) < 1e-6:
        return xy[i]
    if i == 0 or times[i] - times[i - 1] > max_gap_s + 1e-6:
        return None
    f = (t - times[i - 1]) / (times[i] - times[i - 1])
    return xy[i - 1] + f * (xy[i] - xy[i - 1])


# -- simulated populations -------------------------------------------------------------


def simulate_interacting(fleet, duration_s: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Truth (T,), (T, H, 2) at 100 Hz: the fleet's humans crossing back and forth, among moving robots."""
    from scaffold_agents.sim.humans import Crowd, SimHuman

    humans = [SimHuman(h.id, h.start, (tuple(h.goals[-1]), tuple(h.start)), h.speed_mps, h.radius_m, "loop")
              for h in fleet.humans]
    arena = ((fleet.arena.min[0], fleet.arena.min[1]), (fleet.arena.max[0], fleet.arena.max[1]))
    obstacles = [((o.min[0], o.min[1]), (o.max[0], o.max[1])) for o in fleet.obstacles]
    crowd = Crowd(humans, arena, obstacles, seed)
    starts = np.array([r.start for r in fleet.robots], dtype=float)
    goals = np.array([r.goal for r in fleet.robots], dtype=float)
    dt = 0.01
    n = int(round(duration_s / dt)) + 1
    times = np.arange(n) * dt
    xy = np.empty((n, len(humans), 2))
    for k in range(n):
        # Robots glide start -> goal and back at 0.4 m/s, so humans also dodge them.
        span = np.linalg.norm(goals - starts, axis=1)
        phase = (0.4 * times[k] / span) % 2.0
        f = np.where(phase < 1.0, phase, 2.0 - phase)[:, None]
        xy[k] = crowd.positions
        crowd.step(dt, starts + f * (goals - starts))
    return times, xy


def simulate_model_walkers(model: PredictionModel, n_humans: int, duration_s: float,
                           seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Truth at 100 Hz for humans that follow the model: every dt a Boltzmann action at the
    current (continuous) position, at the hidden speed, with (speed, beta, goal) redrawn from
    the prior with the model's mixing probability per step. A walker within half a step of
    its goal (the centre of the goal's cell, as in the model) has arrived and stands on it."""
    rng = np.random.default_rng(seed)
    grid = model.grid
    free_cells = np.argwhere(grid.free)
    starts: list[list[float]] = []
    while len(starts) < n_humans:
        i, j = free_cells[rng.integers(len(free_cells))]
        starts.append([grid.cell_centres_x[i], grid.cell_centres_y[j]])
    pos = np.array(starts)
    # The chains' prior (the model's unexplained state has no motion model to simulate).
    prior = model.prior / model.prior.sum()
    hidden = rng.choice(model.n_chains, size=n_humans, p=prior)
    dt = model.time_step
    n_steps = int(round(duration_s / dt))
    sub = 10  # 100 Hz truth
    times = np.arange(n_steps * sub + 1) * (dt / sub)
    xy = np.empty((len(times), n_humans, 2))
    n_speeds, n_betas, n_goals = model.shape
    for k in range(n_steps):
        redraw = rng.random(n_humans) < model.mixing_step
        hidden[redraw] = rng.choice(model.n_chains, size=int(redraw.sum()), p=prior)
        v, b, g = np.unravel_index(hidden, model.shape)
        q = q_at_points(grid, model.graph, model.goal_points, model.actions, model.step_length, pos)  # (H, G, A)
        nxt = pos.copy()
        for h in range(n_humans):
            if np.linalg.norm(pos[h] - model.goal_points[g[h]]) < 0.5 * model.speeds[v[h]] * dt:
                nxt[h] = model.goal_points[g[h]]
                continue
            policy = boltzmann(q[h, g[h]], model.betas[b[h] : b[h] + 1])[0]
            u = rng.choice(len(policy), p=policy)
            cand = pos[h] + model.speeds[v[h]] * dt * model.directions[u]
            if grid.contains(cand) and not grid.point_in_obstacle(cand):
                nxt[h] = cand
        for s in range(sub):
            xy[k * sub + s] = pos + (nxt - pos) * (s / sub)
        pos = nxt
    xy[-1] = pos
    return times, xy


def run_sim_population(
    models: dict[str, PredictionModel],
    truth_t: np.ndarray,
    truth_xy: np.ndarray,
    rng: np.random.Generator,
    noise_m: float,
    timing: dict | None = None,
) -> dict:
    """Feed mocap streams to one predictor per human and model; score every 0.1 s cycle."""
    streams = mocap_stream(truth_t, truth_xy, rng, noise_m)
    n_h = truth_xy.shape[1]
    result = {}
    for name, model in models.items():
        predictors = [HumanPredictor(model, f"h{h}") for h in range(n_h)]
        tally = CoverageTally(LOOKAHEADS)
        cursor = [0] * n_h
        cycle_ms, cpu_ms, predict_ms, observe_us = [], [], [], []
        betas, chains, unexplained = [], [], []
        last_predictions: list = []
        n_cycles = int((truth_t[-1] - 2.0) / model.time_step)
        for c in range(1, n_cycles):
            t_now = c * model.time_step
            last_predictions = []
            for h in range(n_h):
                p = predictors[h]
                stream = streams[h]
                start = time.perf_counter()
                cpu_start = time.thread_time()
                n_obs = 0
                while cursor[h] < len(stream) and stream[cursor[h]][0] <= t_now:
                    stamp, xy = stream[cursor[h]]
                    p.observe(stamp, xy)
                    cursor[h] += 1
                    n_obs += 1
                mid = time.perf_counter()
                if p.n_observations == 0:
                    continue
                prediction = p.predict(t_now)
                end = time.perf_counter()
                cpu_ms.append((time.thread_time() - cpu_start) * 1e3)
                cycle_ms.append((end - start) * 1e3)
                predict_ms.append((end - mid) * 1e3)
                if n_obs:
                    observe_us.append((mid - start) * 1e6 / n_obs)
                last_predictions.append(prediction)
                betas.append(prediction.expected_beta)
                unexplained.append(prediction.unexplained_probability)
                chains.append(prediction.n_chains_propagated)
                for lookahead in LOOKAHEADS:
                    k = int(round(lookahead / model.time_step))
                    truth = truth_at(truth_t, truth_xy[:, h], prediction.times[k], 0.02)
                    if truth is not None:
                        tally.add(prediction, lookahead, truth)
        summary = tally.summary()
        summary["mean_expected_beta"] = round(float(np.mean(betas)), 3)
        summary["mean_unexplained_probability"] = round(float(np.mean(unexplained)), 4)
        summary["mean_chains_propagated"] = round(float(np.mean(chains)), 2)
        result[name] = summary
        if timing is not None and name == "adaptive":
            timing.update(
                update_predict_ms_p50=round(float(np.percentile(cycle_ms, 50)), 3),
                update_predict_ms_p90=round(float(np.percentile(cycle_ms, 90)), 3),
                update_predict_ms_p99=round(float(np.percentile(cycle_ms, 99)), 3),
                update_predict_ms_max=round(float(np.max(cycle_ms)), 3),
                update_predict_cpu_ms_p50=round(float(np.percentile(cpu_ms, 50)), 3),
                update_predict_cpu_ms_p99=round(float(np.percentile(cpu_ms, 99)), 3),
                predict_ms_p50=round(float(np.percentile(predict_ms, 50)), 3),
                predict_ms_p99=round(float(np.percentile(predict_ms, 99)), 3),
                observe_us_p50=round(float(np.percentile(observe_us, 50)), 2),
                observations_per_cycle=round(
                    len(observe_us) and float(sum(len(s) for s in streams) / len(cycle_ms)), 2),
                n_cycles=len(cycle_ms),
            )
            timing.update(_risk_timing(last_predictions))
    return result


def _risk_timing(predictions: list) -> dict:
    """Build the collision-risk object from one cycle's predictions and time 2000-query batches."""
    start = time.perf_counter()
    risk = CollisionRisk(predictions)
    build_ms = (time.perf_counter() - start) * 1e3
    rng = np.random.default_rng(1)
    n = 2000
    t0 = max(p.observed_at for p in predictions)
    xy = rng.uniform([0, 0], [25, 20], size=(n, 2))
    t = t0 + rng.uniform(0, 2.5, size=n)
    hw = np.array([0.6, 0.6])
    risk.probability(xy, t, hw)
    runs = []
    for _ in range(20):
        start = time.perf_counter()
        risk.probability(xy, t, hw)
        runs.append(time.perf_counter() - start)
    return {
        "risk_build_ms": round(build_ms, 3),
        "risk_query_us_per_1000": round(float(np.median(runs)) * 1e6 / n * 1000, 1),
        "risk_humans": len(predictions),
    }


# -- real pedestrians ------------------------------------------------------------------


def load_pedestrians(path: Path, time_scale: float = 1.0) -> tuple[np.ndarray, dict]:
    """Rows (frame, id, x, y) and per id (times, xy) sorted by time.

    ``time_scale`` K replays the file K times faster: a frame's time is ``frame * 0.04 s / K``.
    """
    try:
        rows = np.loadtxt(path, ndmin=2)
    except (OSError, ValueError) as exc:
        raise UserError(f"pedestrian file {path}: cannot read it as 'frame id x y' rows: {exc}") from None
    if rows.shape[1] < 4 or not np.isfinite(rows[:, :4]).all() or len(rows) < 2:
        raise UserError(f"pedestrian file {path}: needs at least two rows of 4 finite numbers (frame id x y)")
    tracks = {}
    for pid in np.unique(rows[:, 1]):
        track = rows[rows[:, 1] == pid]
        track = track[np.argsort(track[:, 0], kind="stable")]
        tracks[pid] = (track[:, 0] * FRAME_S / time_scale, track[:, 2:4].copy())
    return rows, tracks


def run_pedestrians(path: Path, fleet, fixed_beta: float, time_scale: float = 1.0) -> dict:
    """Calibration of the adaptive and fixed-beta predictors on one file, replayed ``time_scale`` times faster."""
    rows, tracks = load_pedestrians(path, time_scale)
    frame_s = FRAME_S / time_scale
    lo = rows[:, 2:4].min(axis=0) - 1.0
    hi = rows[:, 2:4].max(axis=0) + 1.0
    goals = infer_goals([xy for _, xy in tracks.values()])
    p = fleet.prediction
    common = dict(
        arena_min=tuple(lo),
        arena_max=tuple(hi),
        obstacles=[],
        goals=goals,
        resolution_m=p.grid_resolution_m,
        horizon_s=p.horizon_s,
        time_step_s=p.time_step_s,
        speed_mps=p.human_speed_mps,
        mixing_per_s=p.mixing_per_s,
    )
    models = {
        "adaptive": PredictionModel(betas=list(p.betas), **common),
        "fixed_beta": PredictionModel(betas=[fixed_beta], settings=FIXED_SETTINGS, **common),
    }
    order = np.lexsort((rows[:, 1], rows[:, 0]))
    out = {"pedestrians": len(tracks), "observations": len(rows), "time_scale": time_scale,
           "goals": [[round(float(x), 2), round(float(y), 2)] for x, y in goals]}
    for name, model in models.items():
        predictors: dict = {}
        tally = CoverageTally(LOOKAHEADS)
        betas, unexplained = [], []
        for r in order:
            frame, pid, x, y = rows[r, :4]
            t = frame * frame_s
            predictor = predictors.setdefault(pid, HumanPredictor(model, str(pid)))
            predictor.observe(t, (x, y))
            prediction = predictor.predict(t)
            betas.append(prediction.expected_beta)
            unexplained.append(prediction.unexplained_probability)
            times, xy = tracks[pid]
            for lookahead in LOOKAHEADS:
                k = int(round(lookahead / model.time_step))
                # Truth only between frames at most one recording interval apart.
                truth = truth_at(times, xy, prediction.times[k], 10 * frame_s)
                if truth is not None:
                    tally.add(prediction, lookahead, truth)
        summary = tally.summary()
        summary["mean_expected_beta"] = round(float(np.mean(betas)), 3)
        summary["mean_unexplained_probability"] = round(float(np.mean(unexplained)), 4)
        out[name] = summary
    return out


def run(args: argparse.Namespace) -> dict:
    from scaffold_agents.runtime.config import load_fleet

    fleet = load_fleet(args.fleet)
    fixed_beta = args.fixed_beta if args.fixed_beta is not None else max(fleet.prediction.betas)
    if not (np.isfinite(fixed_beta) and fixed_beta > 0):
        raise UserError(f"--fixed-beta must be positive, got {fixed_beta}")
    if not (np.isfinite(args.time_scale) and args.time_scale > 0):
        raise UserError(f"--time-scale must be a finite number > 0 (K times faster), got {args.time_scale}")
    if args.no_data:
        data = []
    elif args.data:
        data = [Path(d) for d in args.data]
    else:
        data = sorted(DEFAULT_DATA_DIR.glob("*.txt"))
        if not data:
            raise UserError(f"no pedestrian files (*.txt) in {DEFAULT_DATA_DIR}; pass --data FILE or --no-data")
    for path in data:
        if not path.is_file():
            raise UserError(f"pedestrian file {path}: no such file")
    result: dict = {}
    p = fleet.prediction
    if not args.no_sim:
        start = time.perf_counter()
        adaptive = model_from_fleet(fleet)
        build_s = time.perf_counter() - start
        fixed = model_from_fleet(fleet, FIXED_SETTINGS, betas=[fixed_beta])
        result["settings"] = {
            "fleet": str(args.fleet),
            "arena_m": [fleet.arena.max[0] - fleet.arena.min[0], fleet.arena.max[1] - fleet.arena.min[1]],
            "grid_resolution_m": p.grid_resolution_m,
            "horizon_s": p.horizon_s,
            "time_step_s": p.time_step_s,
            "betas": list(p.betas),
            "goals": len(adaptive.goals),
            "speed_classes_mps": [round(float(v), 3) for v in adaptive.speeds],
            "chains": adaptive.n_chains,
            "max_chains_propagated": adaptive.settings.max_chains,
            "window_cells": adaptive.window_size,
            "fixed_beta": fixed_beta,
            "model_build_s": round(build_s, 3),
        }
        result["timed"] = (
            "per human per 0.1 s cycle: all observe() calls since the previous cycle (mocap ~100 Hz with jitter, "
            "dropouts, repeats, gaps) + one predict() including its summed-area tables; perf_counter around "
            "predictor calls only; 10 interacting humans in the paper scenario"
        )
        timing: dict = {}
        models = {"adaptive": adaptive, "fixed_beta": fixed}
        _progress(f"simulating {len(fleet.humans)} interacting humans for {args.duration:g} s")
        t_int, xy_int = simulate_interacting(fleet, args.duration, args.seed)
        _progress("predicting the interacting humans (timed)")
        load_before = os.getloadavg()[0]
        interacting = run_sim_population(models, t_int, xy_int, np.random.default_rng(args.seed + 1),
                                         fleet.mocap.noise_m, timing)
        timing["load_average_1min"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
        timing["cpus"] = os.cpu_count()
        result.update(timing)
        _progress("simulating and predicting model-following humans")
        t_mod, xy_mod = simulate_model_walkers(adaptive, max(1, len(fleet.humans)), args.duration, args.seed + 2)
        model_following = run_sim_population(models, t_mod, xy_mod, np.random.default_rng(args.seed + 3),
                                             fleet.mocap.noise_m)
        result["calibration"] = {"sim_model": model_following, "sim_interacting": interacting, "pedestrians": {}}
    else:
        result["calibration"] = {"pedestrians": {}}
    for path in data:
        _progress(f"real pedestrians: {path.name}")
        result["calibration"]["pedestrians"][path.stem] = run_pedestrians(path, fleet, fixed_beta, args.time_scale)
    peds = result["calibration"]["pedestrians"]
    if peds:
        result["pedestrians_coverage_2s_min"] = min(v["adaptive"]["coverage_2s"] for v in peds.values())
        result["pedestrians_set_area_m2"] = {k: v["adaptive"]["set_area_m2"] for k, v in peds.items()}
    return result
