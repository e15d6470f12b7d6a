"""The recorder's Foxglove scene: the wire messages it logs, also drawn in Foxglove's schemas.

Fed on the recorder's writer thread with every message it writes (in receive order); every
``period_s`` of receive time it writes one ``foxglove.SceneUpdate`` (``/scene``), one
``foxglove.FrameTransforms`` (``/tf``) and a ``foxglove.Log`` (``/planner``) per planner outcome
that changed, all built by console/foxglove_scene.py from one snapshot: the log shows in Foxglove
what the live bridge (``scaffold foxglove``) serves.
"""

from __future__ import annotations

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.foxglove_scene import PLANNER_TOPIC, SCENE_TOPIC, TF_TOPIC, SceneBuilder
from scaffold_agents.record.mcap_log import LogWriter
from scaffold_agents.runtime import wire
from scaffold_agents.runtime.config import Fleet

SCENE_PERIOD_S = 0.1  # 10 Hz, the planners' rate: a replay shows every plan


class SceneLog:
    """Writes the Foxglove channels of one log; not thread-safe (the writer thread calls it)."""

    def __init__(self, fleet: Fleet, writer: LogWriter, period_s: float = SCENE_PERIOD_S) -> None:
        self.view = FleetView(fleet)
        self.builder = SceneBuilder(fleet)
        self.writer = writer
        self.period_s = period_s
        self._next_t: float | None = None
        self.scenes_written = 0

    def add(self, message: wire.Message, received_at: float) -> None:
        self.view.on_message(message)
        if self._next_t is None:
            self._next_t = received_at + self.period_s
        elif received_at >= self._next_t:
            self.write(received_at)
            # On the grid, unless the recorder fell behind by more than a period: then from now.
            self._next_t = max(self._next_t + self.period_s, received_at)

    def write(self, t: float) -> None:
        snapshot = self.view.snapshot(t)
        self.writer.write_foxglove(SCENE_TOPIC, self.builder.scene(snapshot), t)
        self.writer.write_foxglove(TF_TOPIC, self.builder.transforms(snapshot), t)
        for line in self.builder.planner_logs(snapshot):
            self.writer.write_foxglove(PLANNER_TOPIC, line, t)
        self.scenes_written += 1
