"""Mocap test helpers: a peer-to-peer zenoh link, an in-process bridge, a scriptable mock backend."""

from __future__ import annotations

import threading
import time

import motioncapture
import pytest

from scaffold_agents.mocap.bridge import Bridge, BridgeSettings
from scaffold_agents.mocap.naming import BodyMap
from scaffold_agents.mocap.systems import mock_rigid_bodies
from scaffold_agents.mocap.tracker import FrameProcessor, TrackerSettings
from scaffold_agents.runtime.config import Zenoh, parse_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.mocap.fleets import fleet_text
from tests.util import Inbox, wait_for  # noqa: F401  (re-exported for the mocap tests)

PEER = Zenoh(mode="peer")




class ScriptedMock:
    """The package's real mock backend, with a script: stop (block forever), raise, or hide bodies.

    ``stop_after`` frames: waitForNextFrame() then blocks like a library whose server vanished
    (until ``release`` is set at teardown). ``raise_after`` frames: it raises like a dropped link.
    """

    def __init__(self, spec: str, frequency: int = 100, stop_after: int | None = None,
                 raise_after: int | None = None) -> None:
        self.inner = motioncapture.connect("mock", {"rigid_bodies": spec, "frequency": str(frequency)})
        self.stop_after = stop_after
        self.raise_after = raise_after
        self.frames = 0
        self.hidden: set[str] = set()
        self.release = threading.Event()
        self.last_frame_wall: float | None = None
        self.stopped = threading.Event()

    def waitForNextFrame(self) -> None:  # noqa: N802
        if self.stop_after is not None and self.frames >= self.stop_after:
            self.stopped.set()
            self.release.wait(30)
            raise RuntimeError("released at teardown")
        if self.raise_after is not None and self.frames >= self.raise_after:
            self.stopped.set()
            raise RuntimeError("connection to the mocap server lost")
        self.inner.waitForNextFrame()
        self.frames += 1
        self.last_frame_wall = time.time()

    @property
    def rigidBodies(self):  # noqa: N802
        bodies = self.inner.rigidBodies
        return {name: body for name, body in bodies.items() if name not in self.hidden}


@pytest.fixture
def fleet():
    return parse_fleet(fleet_text())


@pytest.fixture
def link():
    """(bridge's transport, observer's transport), peer to peer on a free loopback port."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bridge_side = Transport.open(PEER, listen=[endpoint])
    observer = Transport.open(PEER, connect=[endpoint])
    yield bridge_side, observer
    observer.close()
    bridge_side.close()


@pytest.fixture
def run_bridge():
    """Start a Bridge in a thread; stopped at teardown."""
    started = []

    def start(fleet, transport, connect, *, latency_s=0.0, lost_after_s=0.1, frozen_after_s=0.0, **settings):
        processor = FrameProcessor(
            BodyMap.from_fleet(fleet),
            TrackerSettings(source="mock", latency_s=latency_s, lost_after_s=lost_after_s,
                            frozen_after_s=frozen_after_s),
            arena=fleet.arena,
        )
        defaults = dict(fleet=fleet.name, system="mock", expected_rate_hz=100.0, status_period_s=0.2)
        bridge = Bridge(processor, connect, transport, BridgeSettings(**{**defaults, **settings}))
        stop = threading.Event()
        result = {}
        thread = threading.Thread(target=lambda: result.setdefault("code", bridge.run(stop)), daemon=True)
        thread.start()
        started.append((bridge, stop, thread))
        return bridge, stop, thread, result

    yield start
    for bridge, stop, thread in started:
        stop.set()
        thread.join(timeout=5)


@pytest.fixture
def backends():
    """Make ScriptedMocks that are all released when the test ends."""
    made: list[ScriptedMock] = []

    def make(fleet, extra: str = "", **script) -> ScriptedMock:
        spec = mock_rigid_bodies(fleet) + (";" + extra if extra else "")
        backend = ScriptedMock(spec, **script)
        made.append(backend)
        return backend

    yield make
    for backend in made:
        backend.release.set()
