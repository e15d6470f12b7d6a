"""The prediction snapshot: the human predictor re-run from the log, drawn at one instant.

The instant is the closest robot-human approach of the run (ground truth),
or the middle of the log when there is none. Each human's predictor is fed
the human's recorded mocap poses up to that instant (what a robot saw, not the
truth) and asked for its occupancy over the horizon; the figure shows, per
cell, the largest occupancy probability over the horizon's steps, with the
humans' true positions then and their true paths over the horizon, and each
robot's plan over the same interval.

The predictor is :mod:`scaffold_agents.human_pred.predictor`; when it cannot
be built (not installed yet, or an API it does not have) the figure is skipped
with a note saying why, and the rest of the report is unaffected.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from scaffold_agents.record import metrics as m  # noqa: E402

# Belief older than this has mixed away; feeding less history keeps the report quick.
HISTORY_S = 30.0


def snapshot_time(run, score) -> float | None:
    series = getattr(score, "series", {}).get("robot_human")
    if series is not None and np.isfinite(series).any():
        return float(score.t[int(np.nanargmin(series))])
    if score.t.size:
        return float(score.t[score.t.size // 2])
    if run.first_log_time is not None:
        return 0.5 * (run.first_log_time + run.last_log_time)
    return None


def build_model(fleet):
    """The same static model the robots build from the fleet file."""
    from scaffold_agents.robot.block_settings import model_from_fleet

    return model_from_fleet(fleet)


def predict_at(run, t_star: float, model) -> dict:
    """Each human's prediction at ``t_star`` from its mocap poses in the last HISTORY_S seconds."""
    from scaffold_agents.human_pred.predictor import HumanPredictor, PredictionError

    out = {}
    for human in run.fleet.humans:
        if human.id not in run.poses:
            continue
        t, xyz = run.poses[human.id]
        keep = (t <= t_star) & (t >= t_star - HISTORY_S)
        if not keep.any():
            continue
        predictor = HumanPredictor(model, human.id)
        for ti, p in zip(t[keep], xyz[keep]):
            try:
                predictor.observe(float(ti), p[:2])
            except PredictionError:
                continue  # a pose the predictor refuses (outside the arena): a robot would skip it too
        try:
            out[human.id] = predictor.predict(t_star)
        except PredictionError:
            continue
    return out


def prediction_figure(path: Path, run, score) -> tuple[bool, str]:
    """Draw the snapshot; (written, note) where the note explains a skip."""
    t_star = snapshot_time(run, score)
    if t_star is None:
        return False, "prediction.png skipped: the log is empty"
    if not any(h.id in run.poses for h in run.fleet.humans):
        return False, "prediction.png skipped: no human mocap poses in the log"
    try:
        model = build_model(run.fleet)
        predictions = predict_at(run, t_star, model)
    except (ImportError, AttributeError, TypeError) as exc:
        return False, f"prediction.png skipped: the human predictor is not usable here ({type(exc).__name__}: {exc})"
    if not predictions:
        return False, "prediction.png skipped: no human had poses before the snapshot instant"
    from scaffold_agents.record.figures import _arena, _colors

    fleet = run.fleet
    horizon = fleet.prediction.horizon_s
    fig, ax = plt.subplots(figsize=(9, 8))
    _arena(ax, fleet)
    norm = LogNorm(vmin=1e-4, vmax=1.0)
    image = None
    for prediction in predictions.values():
        steps = (prediction.times >= t_star - 1e-9) & (prediction.times <= t_star + horizon + 1e-9)
        occupancy = np.asarray(prediction.occupancy[steps] if steps.any() else prediction.occupancy)
        peak = occupancy.max(axis=0)
        size = peak.shape[0] * prediction.resolution
        x0, y0 = prediction.origin
        masked = np.ma.masked_less(peak.T, 1e-4)
        image = ax.imshow(masked, origin="lower", extent=(x0, x0 + size, y0, y0 + size), cmap="magma_r",
                          norm=norm, alpha=0.85, interpolation="nearest", zorder=2)
        ax.plot(*prediction.position, "k.", ms=4, zorder=4)
        ax.text(prediction.position[0] + 0.2, prediction.position[1] + 0.2,
                f"{prediction.human_id} β≈{prediction.expected_beta:.2g}", fontsize=6, zorder=5)
    if score.t.size:
        k = int(np.argmin(np.abs(score.t - t_star)))
        window = (score.t >= t_star) & (score.t <= t_star + horizon)
        for h in range(score.human_pos.shape[1]):
            future = score.human_pos[window, h, :2]
            ok = np.isfinite(future).all(axis=1)
            if ok.any():
                ax.plot(future[ok, 0], future[ok, 1], color="tab:cyan", lw=1.2, zorder=3)
        for r, (robot, color) in enumerate(zip(fleet.robots, _colors(len(fleet.robots)))):
            pos = score.robot_pos[k, r]
            if np.isfinite(pos).all():
                ax.plot(pos[0], pos[1], "o", color=color, ms=6, mec="black", zorder=6, label=robot.id)
            plans = run.plans.get(robot.id, [])
            if plans:
                made = np.array([p.made_at for p in plans])
                i = int(m.plan_in_force_index(made, np.array([t_star]))[0])
                if i >= 0:
                    ts = np.linspace(t_star, t_star + horizon, 21)
                    ref = m.interpolate_path(plans[i].times, plans[i].positions, ts)
                    ax.plot(ref[:, 0], ref[:, 1], color=color, lw=2, zorder=6)
    if image is not None:
        fig.colorbar(image, ax=ax, shrink=0.7, label=f"max occupancy probability over the next {horizon:g} s")
    t0 = score.t[0] if score.t.size else t_star
    ax.set_title(f"prediction snapshot at t = {t_star - t0:.1f} s (closest robot-human approach); "
                 "cyan: true human paths, thick: robot plans", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True, ""
