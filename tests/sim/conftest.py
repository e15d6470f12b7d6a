"""Helpers for the simulated-lab tests: fleets on free UDP ports, a running lab, cflib links.

Every cflib link opened through :func:`links` is closed when the test ends
(``close_link`` takes up to ~1 s per link), and every lab is stopped and its
sockets closed.
"""

from __future__ import annotations

import threading
import time

import pytest

from scaffold_agents.launch.localize import free_udp_ports
from scaffold_agents.runtime.config import Fleet, parse_fleet
from scaffold_agents.sim.lab import Lab

udp_ports = free_udp_ports  # free UDP ports outside cflib's scan range (scaffold_agents/launch/localize.py)


def fleet_toml(ports: list[int], *, extra: str = "", robot_type: str = "", starts: list[tuple] | None = None) -> str:
    robots = []
    for k, port in enumerate(ports):
        x, y, z = starts[k] if starts else (1.0 + k, 1.0, 0.0)
        robots.append(
            f"""
[[robots]]
id = "cf{k + 1}"
priority = {k}
uri = "udp://127.0.0.1:{port}"
start = [{x}, {y}, {z}]
goal = [{x}, 8.0, 0.0]
"""
        )
    return f"""
name = "simtest"
[arena]
min = [0.0, 0.0, 0.0]
max = [12.0, 10.0, 3.0]
[robot_types.crazyflie]
mass_kg = 0.032
{robot_type}
{''.join(robots)}
{extra}
"""


def make_fleet(count: int = 1, **kwargs) -> Fleet:
    return parse_fleet(fleet_toml(udp_ports(count), **kwargs))


@pytest.fixture
def lab_factory():
    """Start labs in background threads; stopped and closed at the end of the test."""
    labs: list[Lab] = []

    def start(fleet: Fleet, **kwargs) -> Lab:
        kwargs.setdefault("crowd", None)
        lab = Lab(fleet, **kwargs).start()
        labs.append(lab)
        return lab

    yield start
    for lab in labs:
        lab.close()


@pytest.fixture
def links():
    """Open cflib links with a bounded wait; every one is closed at the end of the test."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    opened = []

    def connect(uri: str, timeout_s: float = 10.0, wait_params: bool = True):
        scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=None))
        done = threading.Event()
        error: list[BaseException] = []

        def opener() -> None:
            try:
                scf.open_link()
                if wait_params:
                    scf.wait_for_params()
            except BaseException as exc:  # pragma: no cover - reported below
                error.append(exc)
            finally:
                done.set()

        threading.Thread(target=opener, daemon=True).start()
        opened.append(scf)
        if not done.wait(timeout_s):
            raise AssertionError(f"cflib did not connect to {uri} within {timeout_s} s")
        if error:
            raise error[0]
        return scf

    yield connect

    def close(scf) -> None:
        try:
            scf.close_link()
        except Exception:
            pass

    # cflib's close_link can take ~1 s (its packet thread's queue timeout): close them all at once.
    closers = [threading.Thread(target=close, args=(scf,), daemon=True) for scf in opened]
    for thread in closers:
        thread.start()
    for thread in closers:
        thread.join(timeout=5.0)


def wait_until(predicate, timeout_s: float, period_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())


class ExtposeFeeder:
    """Sends every drone's true pose as extpose at 100 Hz, as the robot process does with mocap."""

    def __init__(self, lab: Lab, cfs: dict[int, object], rate_hz: float = 100.0) -> None:
        self.lab, self.cfs, self.period = lab, cfs, 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from scaffold_agents.sim.physics import quaternions

        while not self._stop.wait(self.period):
            snap = self.lab.snapshot()
            quats = quaternions(snap.robot_attitudes)
            for i, cf in self.cfs.items():
                x, y, z = snap.robot_positions[i]
                qx, qy, qz, qw = quats[i]
                cf.extpos.send_extpose(float(x), float(y), float(z), float(qx), float(qy), float(qz), float(qw))

    def __enter__(self) -> "ExtposeFeeder":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
