"""``replay.gif``: the run's top view as a time-stamped animation, drawn with pillow.

Each frame is one instant of the lab's ground truth: every robot where it truly was (ringed red
once its motors are off), the TEB box and the plan in force then (the committed piece thick, the
rest thin), every person where they were (an orange disc of their radius), the run's clock in the
corner. Frames are ``FRAME_DT_S`` of flight apart (at most ``MAX_FRAMES``: a long run is sampled
more sparsely) and play at ``FPS``.

Drawn with PIL's ImageDraw rather than matplotlib: a frame costs ~1 ms instead of ~100 ms, so the
report (which every launch writes) stays as fast as it was.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from scaffold_agents.console.fleet_view import split_plan
from scaffold_agents.record.run_data import PlanRecord, RunData, Truth
from scaffold_agents.runtime.config import Fleet

REPLAY_NAME = "replay.gif"
FPS = 10
FRAME_DT_S = 0.25  # of flight per frame: at FPS, 2.5x real time
MAX_FRAMES = 400
PIXELS_PER_M = 60.0
MARGIN_PX = 24
ROBOT_COLORS = [(31, 119, 180), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194), (23, 190, 207),
                (188, 189, 34), (127, 127, 127)]
HUMAN_COLOR = (255, 127, 14)


@dataclass(frozen=True)
class _Canvas:
    """Arena metres to image pixels (y up in the arena, down in the image)."""

    x0: float
    y0: float
    height_px: int

    def px(self, x: float, y: float) -> tuple[float, float]:
        return MARGIN_PX + (x - self.x0) * PIXELS_PER_M, self.height_px - MARGIN_PX - (y - self.y0) * PIXELS_PER_M


def _background(fleet: Fleet) -> tuple[Image.Image, _Canvas]:
    (x0, y0, _), (x1, y1, _) = fleet.arena.min, fleet.arena.max
    size = (int((x1 - x0) * PIXELS_PER_M) + 2 * MARGIN_PX, int((y1 - y0) * PIXELS_PER_M) + 2 * MARGIN_PX)
    image = Image.new("RGB", size, "white")
    canvas = _Canvas(x0, y0, size[1])
    draw = ImageDraw.Draw(image)
    draw.rectangle([*canvas.px(x0, y1), *canvas.px(x1, y0)], outline="black")
    for obstacle in fleet.obstacles:
        draw.rectangle([*canvas.px(obstacle.min[0], obstacle.max[1]), *canvas.px(obstacle.max[0], obstacle.min[1])],
                       fill=(190, 190, 190), outline=(100, 100, 100))
    return image, canvas


def _plan_at(plans: list[PlanRecord], t: float) -> PlanRecord | None:
    """The robot's plan in force at ``t``: the last one received by then."""
    received = [p.received_at for p in plans]
    k = int(np.searchsorted(received, t, side="right")) - 1
    return plans[k] if k >= 0 else None


def _line(draw: ImageDraw.ImageDraw, canvas: _Canvas, points: np.ndarray, color: tuple, width: int) -> None:
    if len(points) > 1:
        draw.line([canvas.px(x, y) for x, y in points[:, :2].tolist()], fill=color, width=width)


def _draw_robot(draw: ImageDraw.ImageDraw, canvas: _Canvas, truth: Truth, k: int, i: int, plan: PlanRecord | None,
                color: tuple[int, int, int]) -> None:
    x, y = truth.positions[k, i, :2]
    if not np.isfinite([x, y]).all():
        return
    if plan is not None:
        committed, rest = split_plan(plan, float(truth.t[k]))
        _line(draw, canvas, rest, _light(color), 1)
        _line(draw, canvas, committed, color, 4)
        tx, ty = plan.teb[0], plan.teb[1]
        draw.rectangle([*canvas.px(x - tx, y + ty), *canvas.px(x + tx, y - ty)], outline=color)
    cx, cy = canvas.px(x, y)
    r = max(3.0, truth.radii[i] * PIXELS_PER_M)
    draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=color,
                 outline=(220, 0, 0) if not truth.motors_on[k, i] else color, width=2)
    draw.text((cx + r + 2, cy - r - 10), truth.ids[i], fill=(0, 0, 0))


def _frame(background: Image.Image, canvas: _Canvas, run: RunData, truth: Truth, k: int, t0: float) -> Image.Image:
    image = background.copy()
    draw = ImageDraw.Draw(image)
    robots = truth.of_kind("robot")
    for slot, i in enumerate(robots):
        plan = _plan_at(run.plans.get(truth.ids[i], []), float(truth.t[k]))
        _draw_robot(draw, canvas, truth, k, i, plan, ROBOT_COLORS[slot % len(ROBOT_COLORS)])
    for i in truth.of_kind("human"):
        x, y = truth.positions[k, i, :2]
        if np.isfinite([x, y]).all():
            cx, cy = canvas.px(x, y)
            r = max(3.0, truth.radii[i] * PIXELS_PER_M)
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=HUMAN_COLOR)
            draw.text((cx + r + 2, cy + 2), truth.ids[i], fill=(0, 0, 0))
    draw.text((6, 5), f"{run.fleet.name}  t = {float(truth.t[k]) - t0:6.2f} s  ({FRAME_DT_S * FPS:g}x real time)",
              fill=(0, 0, 0))
    return image


def frame_indices(t: np.ndarray, frame_dt_s: float = FRAME_DT_S, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Truth samples ``frame_dt_s`` apart (wider if the run needs more than ``max_frames``)."""
    if t.size == 0:
        return np.zeros(0, dtype=int)
    step = max(frame_dt_s, float(t[-1] - t[0]) / max(1, max_frames - 1))
    wanted = np.arange(float(t[0]), float(t[-1]) + 1e-9, step)
    return np.unique(np.clip(np.searchsorted(t, wanted), 0, t.size - 1))


def replay_animation(path: Path, run: RunData) -> tuple[bool, str]:
    """Write the animation; ``(False, why)`` when the run has no ground truth to animate."""
    truth = run.truth
    if truth is None or truth.t.size < 2:
        return False, f"{path.name} skipped: no ground truth"
    background, canvas = _background(run.fleet)
    t0 = float(truth.t[0])
    palette = _palette()
    frames = [_frame(background, canvas, run, truth, int(k), t0).quantize(palette=palette, dither=Image.Dither.NONE)
              for k in frame_indices(truth.t)]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / FPS), loop=0, optimize=False)
    return True, ""


def _palette() -> Image.Image:
    """One palette of every colour drawn: mapping each frame onto it is ~10x faster than GIF's own per-frame
    quantization (2.5 s for 115 frames), and exact for these flat colours."""
    colors = [(255, 255, 255), (0, 0, 0), (190, 190, 190), (100, 100, 100), (220, 0, 0), HUMAN_COLOR]
    for color in ROBOT_COLORS:
        colors += [color, _light(color)]
    swatch = Image.new("RGB", (len(colors), 1))
    swatch.putdata(colors)
    return swatch.quantize(colors=len(colors), dither=Image.Dither.NONE)


def _light(color: tuple[int, int, int]) -> tuple[int, int, int]:
    r, g, b = (int(c + (255 - c) * 0.55) for c in color)
    return r, g, b
