"""A :class:`~scaffold_agents.console.fleet_view.Snapshot` in Foxglove's standard schemas (foxglove-sdk).

- ``/scene`` ``foxglove.SceneUpdate``: the arena (its outline), the obstacles (cubes), every robot
  (a sphere at its mocap pose, its TEB box, its committed plan piece thick and the rest thin), every
  person (a cylinder at its mocap pose and a flat disc: where a walker at the model's speed can be
  within the prediction horizon);
- ``/tf`` ``foxglove.FrameTransforms``: ``world`` -> ``<body>`` for every body with a pose;
- ``/planner`` ``foxglove.Log``: a line each time a robot's planner outcome (plan state, status detail) changes.

Entity ids are ``arena``, ``obstacle/<name>``, ``robot/<id>``, ``human/<id>``; every frame is ``world``
(the fleet's mocap frame, metres, z up). The whole scene is sent each time: a late viewer sees it all.
"""

from __future__ import annotations

import foxglove.messages as fg
import numpy as np

from scaffold_agents.console.fleet_view import HumanView, RobotView, Snapshot
from scaffold_agents.runtime.config import Fleet

WORLD = "world"
SCENE_TOPIC = "/scene"
TF_TOPIC = "/tf"
PLANNER_TOPIC = "/planner"
ROBOT_RGB = (0.08, 0.40, 0.75)
ESTOP_RGB = (0.78, 0.16, 0.16)
TEB_COLOR = fg.Color(r=0.08, g=0.40, b=0.75, a=0.25)
HUMAN_COLOR = fg.Color(r=0.94, g=0.42, b=0.0, a=1.0)
REACH_COLOR = fg.Color(r=0.94, g=0.42, b=0.0, a=0.2)
OBSTACLE_COLOR = fg.Color(r=0.5, g=0.5, b=0.5, a=0.8)
ARENA_COLOR = fg.Color(r=0.2, g=0.2, b=0.2, a=1.0)
HUMAN_HEIGHT_M = 1.7
HUMAN_RADIUS_M = 0.25
MAX_PLAN_POINTS = 60


def _pose(x: float, y: float, z: float) -> fg.Pose:
    return fg.Pose(position=fg.Vector3(x=x, y=y, z=z), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _line(points: np.ndarray, thickness: float, color: fg.Color) -> fg.LinePrimitive:
    if len(points) > MAX_PLAN_POINTS:
        points = points[np.unique(np.linspace(0, len(points) - 1, MAX_PLAN_POINTS).round().astype(int))]
    return fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_pose(0, 0, 0), thickness=thickness,
                            scale_invariant=True, points=[fg.Point3(x=p[0], y=p[1], z=p[2]) for p in points.tolist()],
                            color=color)


def _box(lo: tuple[float, ...], hi: tuple[float, ...], color: fg.Color) -> fg.CubePrimitive:
    centre = [(a + b) / 2 for a, b in zip(lo, hi)]
    return fg.CubePrimitive(pose=_pose(*centre), size=fg.Vector3(x=hi[0] - lo[0], y=hi[1] - lo[1], z=hi[2] - lo[2]),
                            color=color)


def static_entities(fleet: Fleet, stamp: fg.Timestamp) -> list[fg.SceneEntity]:
    """The arena's outline at floor and ceiling, and its obstacles."""
    lo, hi = fleet.arena.min, fleet.arena.max
    corners = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1]), (lo[0], lo[1])]
    outline = [np.array([(x, y, z) for x, y in corners]) for z in (lo[2], hi[2])]
    arena = fg.SceneEntity(timestamp=stamp, frame_id=WORLD, id="arena",
                           lines=[_line(points, 1.0, ARENA_COLOR) for points in outline])
    obstacles = [fg.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"obstacle/{o.name}",
                                cubes=[_box(o.min, o.max, OBSTACLE_COLOR)]) for o in fleet.obstacles]
    return [arena, *obstacles]


def robot_entity(robot: RobotView, stamp: fg.Timestamp, radius_m: float) -> fg.SceneEntity | None:
    if robot.position is None:
        return None
    x, y, z = robot.position
    estopped = robot.status is not None and robot.status.mode == "estopped"
    rgb = ESTOP_RGB if estopped else ROBOT_RGB
    color = fg.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
    cubes = []
    if robot.teb_m is not None:
        tx, ty, tz = robot.teb_m
        cubes.append(_box((x - tx, y - ty, z - tz), (x + tx, y + ty, z + tz), TEB_COLOR))
    lines = [_line(robot.committed, 4.0, color)] if len(robot.committed) > 1 else []
    if len(robot.rest) > 1:
        lines.append(_line(robot.rest, 1.5, fg.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=0.5)))
    mode = robot.status.mode.value if robot.status is not None else "-"
    label = fg.TextPrimitive(pose=_pose(x, y, z + 0.25), billboard=True, font_size=14.0, scale_invariant=True,
                             color=fg.Color(r=0, g=0, b=0, a=1), text=f"{robot.id} {mode}")
    sphere = fg.SpherePrimitive(pose=_pose(x, y, z), size=fg.Vector3(x=2 * radius_m, y=2 * radius_m, z=2 * radius_m),
                                color=color)
    return fg.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"robot/{robot.id}", spheres=[sphere], cubes=cubes,
                          lines=lines, texts=[label])


def human_entity(human: HumanView, stamp: fg.Timestamp, radius_m: float = HUMAN_RADIUS_M) -> fg.SceneEntity:
    x, y, _ = human.position
    body = fg.CylinderPrimitive(pose=_pose(x, y, HUMAN_HEIGHT_M / 2), bottom_scale=1.0, top_scale=1.0,
                                size=fg.Vector3(x=2 * radius_m, y=2 * radius_m, z=HUMAN_HEIGHT_M),
                                color=HUMAN_COLOR)
    reach = fg.CylinderPrimitive(pose=_pose(x, y, 0.01), bottom_scale=1.0, top_scale=1.0,
                                 size=fg.Vector3(x=2 * human.reach_m, y=2 * human.reach_m, z=0.02), color=REACH_COLOR)
    beta = ", ".join(f"{rid} {b:.2f}" for rid, b in sorted(human.beta.items()))
    label = fg.TextPrimitive(pose=_pose(x, y, HUMAN_HEIGHT_M + 0.2), billboard=True, font_size=14.0,
                             scale_invariant=True, color=fg.Color(r=0, g=0, b=0, a=1),
                             text=human.id + (f" beta {beta}" if beta else ""))
    return fg.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"human/{human.id}", cylinders=[body, reach],
                          texts=[label])


class SceneBuilder:
    """Turns snapshots into Foxglove messages; remembers each robot's planner outcome to log its changes."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._radius = {r.id: r.body_radius_m for r in fleet.robots}
        self._human_radius = {h.id: h.radius_m for h in fleet.humans}
        self._outcomes: dict[str, str] = {}

    def scene(self, snapshot: Snapshot) -> fg.SceneUpdate:
        stamp = fg.Timestamp.from_epoch_secs(snapshot.t)
        entities = static_entities(self.fleet, stamp)
        for robot in snapshot.robots:
            entity = robot_entity(robot, stamp, self._radius[robot.id])
            if entity is not None:
                entities.append(entity)
        entities += [human_entity(h, stamp, self._human_radius.get(h.id, HUMAN_RADIUS_M)) for h in snapshot.humans]
        return fg.SceneUpdate(entities=entities)

    def transforms(self, snapshot: Snapshot) -> fg.FrameTransforms:
        stamp = fg.Timestamp.from_epoch_secs(snapshot.t)
        bodies = [(r.id, r.position) for r in snapshot.robots if r.position is not None]
        bodies += [(h.id, h.position) for h in snapshot.humans]
        return fg.FrameTransforms(transforms=[
            fg.FrameTransform(timestamp=stamp, parent_frame_id=WORLD, child_frame_id=name,
                              translation=fg.Vector3(x=p[0], y=p[1], z=p[2]),
                              rotation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)) for name, p in bodies])

    def planner_logs(self, snapshot: Snapshot) -> list[fg.Log]:
        """One ``foxglove.Log`` per robot whose planner outcome changed since the last snapshot."""
        logs = []
        for robot in snapshot.robots:
            if robot.plan_state is None:
                continue
            detail = robot.status.detail if robot.status is not None else ""
            outcome = f"{robot.plan_state}" + (f": {detail}" if detail else "")
            if self._outcomes.get(robot.id) == outcome:
                continue
            self._outcomes[robot.id] = outcome
            level = fg.LogLevel.Info if robot.plan_state == "nominal" else fg.LogLevel.Warning
            logs.append(fg.Log(timestamp=fg.Timestamp.from_epoch_secs(snapshot.t), level=level,
                               message=f"plan {robot.plan_seq}: {outcome}", name=robot.id))
        return logs
