"""What a launch does when one of its processes dies (``scaffold launch --on-failure``).

- ``continue`` (the default): a robot process that dies is reported (a progress
  line, ``launch.json``, ``metrics.json``'s ``launch``) and the other robots fly
  on; the router and the simulated lab are restarted after 0.5, 1, 2, 4, 8 s of
  backoff (a service that stayed up for ``STABLE_S`` starts from 0.5 s again;
  one that dies six times in a row ends the run). Any other process dying (the
  recorder, the delay proxy) ends the run: without it the run cannot be scored
  or is no longer the run that was asked for.
- ``stop``: the first unexpected death ends the run (outcome ``child_died``).
"""

from __future__ import annotations

import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

from scaffold_agents.errors import UserError
from scaffold_agents.launch.processes import Child, ProcessGroup

ON_FAILURE = ("continue", "stop")
RESTART_BACKOFF_S = (0.5, 1.0, 2.0, 4.0, 8.0)
STABLE_S = 30.0  # up this long: the next death is a new incident, not the same one again


def exit_text(code: int | None) -> str:
    """``exit code 3`` or ``killed by SIGKILL``."""
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class Service:
    """A process the launch restarts: ``start`` starts it and waits until it serves (UserError if not)."""

    name: str
    start: Callable[[], Child]
    started_at: float = field(default_factory=time.monotonic)
    deaths_in_a_row: int = 0


class Supervisor:
    """Watches a launch's children; decides, per death, whether the run goes on."""

    def __init__(self, group: ProcessGroup, on_failure: str, say: Callable[[str], None], elapsed: Callable[[], float],
                 stop: threading.Event) -> None:
        if on_failure not in ON_FAILURE:
            raise UserError(f"--on-failure {on_failure!r}: expected one of {', '.join(ON_FAILURE)}")
        self.group = group
        self.on_failure = on_failure
        self.say = say
        self.elapsed = elapsed
        self.stop = stop
        self.services: dict[str, Service] = {}
        self.failures: list[dict] = []  # every unexpected death, in order
        self.restarts: Counter[str] = Counter()
        self.dead_robots: set[str] = set()

    def supervise(self, name: str, start: Callable[[], Child]) -> Child:
        """Start ``name`` now and restart it whenever it dies (policy ``continue``)."""
        child = start()
        self.services[name] = Service(name, start)
        return child

    def check(self) -> str | None:
        """Deal with every child that died since the last call; why the run must end, or None."""
        for child in list(self.group.children):
            if child.expected_exit or child.returncode() is None:
                continue
            child.expected_exit = True  # dealt with here, once
            how = exit_text(child.returncode())
            self.failures.append({"process": child.name, "pid": child.pid, "how": how,
                                  "t_s": round(self.elapsed(), 2)})
            if self.on_failure == "stop":
                return f"{child.name} (pid {child.pid}) {how}:\n{child.tail()}"
            if child.name.startswith("robot-"):
                robot_id = child.name.removeprefix("robot-")
                self.dead_robots.add(robot_id)
                self.say(f"{robot_id} process died (pid {child.pid}, {how}): the others fly on")
            elif child.name in self.services:
                why = self._restart(self.services[child.name], child, how)
                if why is not None:
                    return why
            else:
                return f"{child.name} (pid {child.pid}) {how}; a launch cannot go on without it:\n{child.tail()}"
        return None

    def _restart(self, service: Service, dead: Child, how: str) -> str | None:
        if time.monotonic() - service.started_at >= STABLE_S:
            service.deaths_in_a_row = 0
        if service.deaths_in_a_row >= len(RESTART_BACKOFF_S):
            return f"{service.name} died {service.deaths_in_a_row + 1} times in a row (last: {how}):\n{dead.tail()}"
        wait_s = RESTART_BACKOFF_S[service.deaths_in_a_row]
        service.deaths_in_a_row += 1
        self.say(f"{service.name} died (pid {dead.pid}, {how}): restarting in {wait_s:g} s")
        if self.stop.wait(wait_s):
            return None  # the user stopped the run meanwhile; the main loop ends it
        service.started_at = time.monotonic()
        try:
            child = service.start()
        except UserError as exc:
            self.say(f"{service.name} did not come back: {str(exc).splitlines()[0]}")
            return None  # its child is dead again: the next check backs off further
        self.restarts[service.name] += 1
        self.say(f"{service.name} back (pid {child.pid}, restart {self.restarts[service.name]})")
        return None

    def report(self) -> dict:
        """What ``launch.json`` (and ``metrics.json``'s ``launch``) says about failures."""
        return {"on_failure": self.on_failure, "failures": list(self.failures),
                "robots_died": sorted(self.dead_robots), "restarts": dict(self.restarts)}
