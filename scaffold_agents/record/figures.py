"""The run's figures (PNG, matplotlib's Agg backend: no display needed).

- ``paths.png``: top-down arena, obstacles, each robot's true path with the
  TEB box of its plan in force every few seconds, start and goal, the humans'
  true paths, and a red cross at every contact;
- ``separations.png``: the smallest robot-robot and robot-human distances
  and robot-obstacle clearance over time, with the contact thresholds;
- ``beta.png``: each robot's model confidence beta for every human over time;
- ``prediction.png``: the human predictor re-run from the recorded human poses
  at one instant (see :mod:`scaffold_agents.record.snapshot`).

Beside them the report writes ``replay.gif`` (:mod:`scaffold_agents.record.replay_animation`).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from scaffold_agents.record import metrics as m  # noqa: E402

TEB_BOX_PERIOD_S = 4.0
DPI = 110


def _colors(count: int) -> list:
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(count)]


def _arena(ax, fleet) -> None:
    (x0, y0, _), (x1, y1, _) = fleet.arena.min, fleet.arena.max
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.2, ec="black"))
    for obstacle in fleet.obstacles:
        (ox0, oy0, _), (ox1, oy1, _) = obstacle.min, obstacle.max
        ax.add_patch(Rectangle((ox0, oy0), ox1 - ox0, oy1 - oy0, fc="0.75", ec="0.4", lw=0.8))
        ax.text((ox0 + ox1) / 2, (oy0 + oy1) / 2, obstacle.name, ha="center", va="center", fontsize=6, color="0.25")
    margin = 0.03 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - margin, x1 + margin)
    ax.set_ylim(y0 - margin, y1 + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def paths_figure(path: Path, run, score, metrics: dict) -> None:
    fleet = run.fleet
    fig, ax = plt.subplots(figsize=(9, 9 * max(0.4, min(1.5, (fleet.arena.max[1] - fleet.arena.min[1])
                                                        / (fleet.arena.max[0] - fleet.arena.min[0]))) + 0.6))
    _arena(ax, fleet)
    for h in range(score.human_pos.shape[1]):
        xy = score.human_pos[:, h, :2]
        ok = np.isfinite(xy).all(axis=1)
        if ok.any():
            ax.plot(xy[ok, 0], xy[ok, 1], color="0.45", lw=0.8, ls="--")
            last = xy[ok][-1]
            ax.add_patch(Circle(last, score.human_radii[h], fc="none", ec="0.45", lw=0.8))
            ax.text(last[0], last[1] + score.human_radii[h] + 0.1, score.truth_human_ids[h], fontsize=6,
                    color="0.35", ha="center")
    for r, (robot, color) in enumerate(zip(fleet.robots, _colors(len(fleet.robots)))):
        xy = score.robot_pos[:, r, :2]
        ok = np.isfinite(xy).all(axis=1)
        if ok.any():
            ax.plot(xy[ok, 0], xy[ok, 1], color=color, lw=1.6, label=robot.id)
        ax.plot(*robot.start[:2], "o", color=color, ms=5)
        ax.plot(*robot.goal[:2], "*", color=color, ms=11, mec="black", mew=0.5)
        plans = run.plans.get(robot.id, [])
        if plans and score.t.size:
            made = np.array([p.made_at for p in plans])
            airborne_t = score.t[score.airborne[:, r]]
            if airborne_t.size:
                for t in np.arange(airborne_t[0], airborne_t[-1] + 1e-9, TEB_BOX_PERIOD_S):
                    k = int(m.plan_in_force_index(made, np.array([t]))[0])
                    if k < 0:
                        continue
                    ref = m.interpolate_path(plans[k].times, plans[k].positions, np.array([t]))[0]
                    if not np.isfinite(ref).all():
                        continue
                    hx, hy = plans[k].teb[0], plans[k].teb[1]
                    ax.add_patch(Rectangle((ref[0] - hx, ref[1] - hy), 2 * hx, 2 * hy, fc=color, alpha=0.18,
                                           ec=color, lw=0.6))
    for kind, marker in (("robot_robot", "x"), ("robot_human", "x"), ("robot_static", "x")):
        for entry in score.contact_points.get(kind, []):
            ax.plot(entry[0], entry[1], marker, color="red", ms=10, mew=2)
    c = metrics["collisions"]
    def shown(v):
        return "n/a" if v is None else v
    ax.set_title(f"paths (truth), TEB boxes every {TEB_BOX_PERIOD_S:g} s, humans dashed; collisions "
                 f"r-r {shown(c['robot_robot'])}, r-h {shown(c['robot_human'])}, r-static {shown(c['robot_static'])}",
                 fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def separations_figure(path: Path, run, score, metrics: dict) -> None:
    fig, ax = plt.subplots(figsize=(10, 4.5))
    t0 = score.t[0] if score.t.size else 0.0
    t = score.t - t0
    radii = score.robot_radii
    series = score.series
    if np.isfinite(series["robot_robot"]).any():
        ax.plot(t, series["robot_robot"], label="min robot-robot distance", color="tab:blue", lw=1.2)
        if radii.size >= 2:
            ax.axhline(2 * radii.max(), color="tab:blue", ls=":", lw=1, label="robot-robot contact (2 radii)")
    if np.isfinite(series["robot_human"]).any():
        ax.plot(t, series["robot_human"], label="min robot-human horizontal distance", color="tab:orange", lw=1.2)
        if score.human_radii.size:
            ax.axhline(radii.max() + score.human_radii.max(), color="tab:orange", ls=":", lw=1,
                       label="robot-human contact")
    if np.isfinite(series["robot_static"]).any():
        ax.plot(t, series["robot_static"], label="min robot-obstacle clearance", color="tab:green", lw=1.2)
        ax.axhline(0.0, color="tab:green", ls=":", lw=1)
    ax.set_xlabel("time since first truth sample (s)")
    ax.set_ylabel("m")
    ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
    top = np.nanmax([np.nanmax(s) if np.isfinite(s).any() else 0.0 for s in series.values()] + [1.0])
    ax.set_ylim(top=min(top * 1.05, 8.0))
    ax.set_title("separations over time (ground truth; y clipped at 8 m)", fontsize=10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def beta_figure(path: Path, run, score) -> bool:
    robots = [r.id for r in run.fleet.robots if run.statuses.get(r.id) and any(run.statuses[r.id].human_beta)]
    if not robots:
        return False
    humans = sorted({h for rid in robots for sample in run.statuses[rid].human_beta for h in sample},
                    key=lambda s: (len(s), s))
    colors = dict(zip(humans, _colors(len(humans))))
    fig, axes = plt.subplots(len(robots), 1, figsize=(10, 1.8 + 1.7 * len(robots)), sharex=True, squeeze=False)
    t0 = min(run.statuses[rid].t[0] for rid in robots)
    for ax, rid in zip(axes[:, 0], robots):
        status = run.statuses[rid]
        times = np.array(status.t) - t0
        for human in humans:
            values = np.array([sample.get(human, np.nan) for sample in status.human_beta])
            if np.isfinite(values).any():
                ax.plot(times, values, color=colors[human], lw=1.0, label=human)
        ax.set_yscale("log")
        ax.set_ylabel(f"{rid}\nbeta")
        ax.grid(alpha=0.3, which="both")
    axes[-1, 0].set_xlabel("time (s)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle("model confidence beta per human, as each robot reports it (Status.human_beta)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    if handles:
        fig.legend(handles, labels, loc="center right", fontsize=7, title="human", title_fontsize=7)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return True


def write_figures(run_dir: Path, run, score, metrics: dict) -> tuple[list[Path], list[str]]:
    """Write every figure that the run has data for; return the files and notes on any skipped."""
    written: list[Path] = []
    notes: list[str] = []
    paths_figure(run_dir / "paths.png", run, score, metrics)
    written.append(run_dir / "paths.png")
    if score.t.size:
        separations_figure(run_dir / "separations.png", run, score, metrics)
        written.append(run_dir / "separations.png")
    else:
        notes.append("separations.png skipped: no ground truth")
    if beta_figure(run_dir / "beta.png", run, score):
        written.append(run_dir / "beta.png")
    else:
        notes.append("beta.png skipped: no robot reported human_beta")
    from scaffold_agents.record.snapshot import prediction_figure

    ok, note = prediction_figure(run_dir / "prediction.png", run, score)
    if ok:
        written.append(run_dir / "prediction.png")
    if note:
        notes.append(note)
    return written, notes
