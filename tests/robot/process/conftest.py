"""A running simulated lab with real robot processes, watched over zenoh.

Everything is a real OS process (router, ``scaffold sim``, one ``scaffold robot``
per drone) started through the launcher's ProcessGroup, so the tests fly the
same code as ``scaffold launch``; every process is stopped by PID at the end.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from scaffold_agents.launch.processes import ProcessGroup, scaffold_command, wait_crtp, wait_tcp
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Fleet, load_fleet
from scaffold_agents.runtime.transport import Received, Transport


@dataclass
class Watch:
    fleet: Fleet
    statuses: dict[str, list[wire.Status]] = field(default_factory=dict)
    truths: list[wire.Truth] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_status(self, received: Received) -> None:
        with self.lock:
            self.statuses.setdefault(received.message.robot_id, []).append(received.message)

    def on_truth(self, received: Received) -> None:
        with self.lock:
            self.truths.append(received.message)

    def mode(self, robot_id: str) -> str | None:
        with self.lock:
            history = self.statuses.get(robot_id)
            return history[-1].mode if history else None

    def last_status(self, robot_id: str) -> wire.Status | None:
        with self.lock:
            history = self.statuses.get(robot_id)
            return history[-1] if history else None

    def truth_position(self, robot_id: str) -> np.ndarray | None:
        with self.lock:
            if not self.truths:
                return None
            truth = self.truths[-1]
        return truth.positions[truth.ids.index(robot_id)]

    def truth_history(self) -> list[wire.Truth]:
        with self.lock:
            return list(self.truths)

    def wait(self, predicate, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}; modes: "
                             + ", ".join(f"{r}={self.mode(r)}" for r in self.statuses))


class Lab:
    def __init__(self, fleet_path: Path, log_dir: Path) -> None:
        self.fleet_path = fleet_path
        self.fleet = load_fleet(fleet_path)
        self.group = ProcessGroup(log_dir)
        self.robots: dict[str, object] = {}
        self.transport: Transport | None = None
        self.watch = Watch(self.fleet)

    def start(self) -> "Lab":
        endpoint = self.fleet.zenoh.router
        host, port = endpoint.split("/")[1].rsplit(":", 1)
        router = self.group.start("router", scaffold_command("router", "--listen", endpoint))
        assert wait_tcp(host, int(port), 15, router), router.tail()
        sim = self.group.start("sim", scaffold_command("sim", "--fleet", str(self.fleet_path)))
        for robot in self.fleet.robots:
            assert wait_crtp("127.0.0.1", robot.udp_port, 30, sim), sim.tail()
        self.transport = Transport.open(self.fleet.zenoh)
        self.transport.subscribe(keys.statuses_all(self.fleet.name), self.watch.on_status, expected=wire.Status)
        self.transport.subscribe(keys.truth_all(self.fleet.name), self.watch.on_truth, expected=wire.Truth)
        return self

    def start_robot(self, robot_id: str, *extra: str):
        child = self.group.start(f"robot-{robot_id}", scaffold_command(
            "robot", "--fleet", str(self.fleet_path), "--id", robot_id, *extra))
        self.robots[robot_id] = child
        return child

    def command(self, target: str, action: str, goal=None) -> float:
        now = time.time()
        self.transport.publish(keys.command(self.fleet.name, target, "test"),
                               wire.Command(target=target, action=action, sender="test", t=now, goal=goal))
        return now

    def stop(self) -> None:
        if self.transport is not None:
            self.transport.close()
        self.group.stop_all(8.0)

    def logs(self) -> str:
        return "\n".join(f"--- {c.name}\n{c.tail(15)}" for c in self.group.children)


@pytest.fixture
def lab_factory(tmp_path):
    labs: list[Lab] = []

    def make(fleet_path: Path) -> Lab:
        lab = Lab(fleet_path, tmp_path / "logs").start()
        labs.append(lab)
        return lab

    yield make
    for lab in labs:
        lab.stop()
