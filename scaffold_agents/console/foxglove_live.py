"""The live Foxglove bridge: foxglove-sdk's WebSocket server, fed from a FleetView at a fixed rate.

Runs in ``scaffold foxglove`` alone, or inside ``scaffold console --foxglove PORT`` on the console's
own FleetView (one zenoh session and one decoding of the fleet's messages for both).
"""

from __future__ import annotations

import logging
import threading
import time

import foxglove
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.foxglove_scene import PLANNER_TOPIC, SCENE_TOPIC, TF_TOPIC, SceneBuilder
from scaffold_agents.console.process import HOST
from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Fleet

log = logging.getLogger("scaffold.foxglove")


class LiveScene:
    """foxglove-sdk channels in their own context; :meth:`publish` sends one snapshot on all of them."""

    def __init__(self, fleet: Fleet, view: FleetView, context: foxglove.Context) -> None:
        self.view = view
        self.builder = SceneBuilder(fleet)
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self.tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self.planner = LogChannel(PLANNER_TOPIC, context=context)
        self.published = 0

    def publish(self) -> None:
        snapshot = self.view.snapshot(time.time())
        stamp_ns = int(snapshot.t * 1e9)
        self.scene.log(self.builder.scene(snapshot), log_time=stamp_ns)
        self.tf.log(self.builder.transforms(snapshot), log_time=stamp_ns)
        for line in self.builder.planner_logs(snapshot):
            self.planner.log(line, log_time=stamp_ns)
        self.published += 1


class FoxgloveBridge:
    """The server and a thread publishing ``rate_hz`` scenes, as a context manager."""

    def __init__(self, fleet: Fleet, view: FleetView, port: int, rate_hz: float = 10.0) -> None:
        self.fleet = fleet
        self.port = port
        self.period_s = 1.0 / rate_hz
        self._context = foxglove.Context()
        self.scene = LiveScene(fleet, view, self._context)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="scaffold-foxglove", daemon=True)
        self._server: foxglove.WebSocketServer | None = None
        self.url = f"ws://{HOST}:{port}"

    def start(self) -> "FoxgloveBridge":
        try:
            self._server = foxglove.start_server(name=f"scaffold {self.fleet.name}", host=HOST, port=self.port,
                                                 context=self._context)
        except Exception as exc:  # the sdk raises its own error types for a taken port
            raise UserError(f"cannot serve Foxglove on {HOST}:{self.port}: {exc}") from None
        self._thread.start()
        return self

    def _run(self) -> None:
        next_at = time.monotonic()
        while not self._stop.is_set():
            try:
                self.scene.publish()
            except Exception:  # one bad frame must not end the bridge: say so and go on
                log.exception("a scene update failed")
            next_at = max(next_at + self.period_s, time.monotonic() - self.period_s)
            self._stop.wait(max(0.0, next_at - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self._server is not None:
            self._server.stop()

    def __enter__(self) -> "FoxgloveBridge":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
