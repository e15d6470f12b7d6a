"""The lab's outputs on Zenoh: mocap poses and ground truth, in the fleet's wire format.

* every visible body of every mocap frame: a ``wire.Pose`` on
  ``scaffold/<fleet>/mocap/<body>`` (``t`` = capture time, ``seq`` = that
  body's pose count, ``source`` = "sim"), exactly what the real mocap bridge
  publishes;
* every ground-truth sample: one ``wire.Truth`` on
  ``scaffold/<fleet>/truth/bodies`` with every robot and human (true
  position, true position rate, radius, motors on).

Publishing never raises into the lab's loop: a message that does not
validate (it would take a diverged simulation) or a zenoh error is counted
and logged at most once per ``LOG_PERIOD_S``.
"""

from __future__ import annotations

import logging
import time
from collections import Counter

import numpy as np

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet
from scaffold_agents.runtime.transport import Transport
from scaffold_agents.sim.lab import TruthSnapshot
from scaffold_agents.sim.mocap import MocapFrame

log = logging.getLogger("scaffold.sim")

LOG_PERIOD_S = 5.0
SOURCE = "sim"


class ZenohSink:
    def __init__(self, transport: Transport, fleet: Fleet) -> None:
        self.transport = transport
        self.fleet_name = fleet.name
        self._pose_keys: dict[str, str] = {}
        self.truth_key = keys.truth(fleet.name)
        self._radius = {r.id: r.body_radius_m for r in fleet.robots}
        self._radius.update({h.id: h.radius_m for h in fleet.humans})
        self.published = Counter[str]()
        self.failures = Counter[str]()
        self._last_log = 0.0

    def _pose_key(self, body: str) -> str:
        key = self._pose_keys.get(body)
        if key is None:
            key = self._pose_keys[body] = keys.mocap(self.fleet_name, body)
        return key

    def _failed(self, what: str, exc: Exception) -> None:
        self.failures[what] += 1
        now = time.monotonic()
        if now - self._last_log >= LOG_PERIOD_S:
            self._last_log = now
            log.warning("could not publish %s (%d failures so far): %s", what, sum(self.failures.values()), exc)

    def mocap(self, frame: MocapFrame) -> None:
        positions = frame.positions.tolist()
        orientations = frame.quaternions.tolist()
        velocities = frame.velocities.tolist()
        sequence = frame.sequence.tolist()
        for k, body in enumerate(frame.body_ids):
            try:
                pose = wire.Pose(
                    body=body, t=frame.time, position=tuple(positions[k]), orientation=tuple(orientations[k]),
                    velocity=tuple(velocities[k]), seq=sequence[k], source=SOURCE,
                )
                self.transport.publish(self._pose_key(body), pose)
                self.published["pose"] += 1
            except Exception as exc:
                self._failed("pose", exc)

    def truth(self, snapshot: TruthSnapshot) -> None:
        try:
            ids = list(snapshot.robot_ids) + list(snapshot.human_ids)
            n_robots = len(snapshot.robot_ids)
            kinds: list[wire.BodyKind] = ["robot" if k < n_robots else "human"
                                          for k in range(n_robots + len(snapshot.human_ids))]
            message = wire.Truth(
                t=snapshot.time,
                ids=ids,
                kinds=kinds,
                positions=np.vstack([snapshot.robot_positions, snapshot.human_positions]),
                velocities=np.vstack([snapshot.robot_velocities, snapshot.human_velocities]),
                radii=np.array([self._radius.get(i, 0.1) for i in ids], dtype=float),
                motors_on=[bool(x > 0.0) for x in snapshot.robot_thrust_n] + [False] * len(snapshot.human_ids),
            )
            self.transport.publish(self.truth_key, message)
            self.published["truth"] += 1
        except Exception as exc:
            self._failed("truth", exc)

    def close(self) -> None:
        self.transport.close()
