"""The console and the Foxglove bridge on a real flight: ``scaffold launch --console P --foxglove Q`` on the
pair fleet, the page driven in headless Chromium (Debian's, through Playwright), the bridge read by a
Foxglove WebSocket client, ground truth from the simulated lab. One launch serves every test here, in order:
the page and the bridge while the robots fly, then the e-stop from the page, then the run folder."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from scaffold_agents.launch.child import processes_matching
from scaffold_agents.record.mcap_log import topics_in
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.console import foxglove_client
from tests.fleets import localized_fleet
from tests.util import wait_for

pytestmark = pytest.mark.process

CHROMIUM = "/usr/bin/chromium"
# As the machine's probe ran it: no sandbox as root, and no background traffic to a closed network.
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
MAX_DRAWN_ERROR_M = 0.2
MIN_VIEW_HZ = 5.0
MAX_ESTOP_S = 0.2


@dataclass
class Lab:
    """What the simulated lab says is true, and the mocap poses the fleet sees, as they arrive."""

    robots: list[str]
    truths: list[wire.Truth] = field(default_factory=list)
    poses: dict[str, wire.Pose] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_truth(self, received) -> None:
        with self.lock:
            self.truths.append(received.message)

    def on_pose(self, received) -> None:
        with self.lock:
            self.poses[received.message.body] = received.message

    def latest(self) -> wire.Truth | None:
        with self.lock:
            return self.truths[-1] if self.truths else None

    def since(self, t: float) -> list[wire.Truth]:
        with self.lock:
            return [s for s in self.truths if s.t >= t]

    def robot_positions(self, truth: wire.Truth) -> dict[str, np.ndarray]:
        return {name: truth.positions[i] for i, name in enumerate(truth.ids) if name in self.robots}

    def motors(self, truth: wire.Truth) -> list[bool]:
        return [on for name, on in zip(truth.ids, truth.motors_on) if name in self.robots]

    def all_airborne(self) -> bool:
        truth = self.latest()
        return truth is not None and all(self.motors(truth)) and \
            all(p[2] > 0.5 for p in self.robot_positions(truth).values())


@dataclass
class Flight:
    run_dir: Path
    console_url: str
    foxglove_url: str
    lab: Lab
    proc: subprocess.Popen
    output: Path


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def _stop(proc: subprocess.Popen) -> None:
    for signum, wait_s in ((signal.SIGINT, 60), (signal.SIGKILL, 10)):
        if proc.poll() is not None:
            return
        os.killpg(proc.pid, signum)
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture(scope="module")
def chromium():
    """Debian's Chromium through Playwright, or the reason there is none (the Foxglove checks need no browser)."""
    if not os.path.exists(CHROMIUM):
        yield f"no Chromium at {CHROMIUM} (Debian's chromium package; .ci/run installs it with apt)"
        return
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        yield "playwright (the test extra) is not installed"
        return
    with sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=60_000)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def browser(chromium):
    if isinstance(chromium, str):
        pytest.skip(chromium)
    return chromium


@pytest.fixture(scope="module")
def flight(tmp_path_factory, chromium):  # the browser first: it starts while the fleet prepares
    folder = tmp_path_factory.mktemp("console")
    fleet_path = localized_fleet("pair", folder)
    fleet = load_fleet(fleet_path)
    console_port, foxglove_port = free_port(), free_port()
    run_dir, output = folder / "run", folder / "launch.out"
    with open(output, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "scaffold_agents.cli", "launch", "--fleet", str(fleet_path), "--out", str(run_dir),
             "--console", str(console_port), "--foxglove", str(foxglove_port), "--timeout", "120", "--json"],
            stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
    lab = Lab([r.id for r in fleet.robots])
    try:
        assert wait_for(lambda: proc.poll() is not None or (_listening(console_port) and _listening(foxglove_port)),
                        timeout=240, period=0.2) and proc.poll() is None, output.read_text()[-3000:]
        with Transport.open(fleet.zenoh) as transport:
            transport.subscribe(keys.truth(fleet.name), lab.on_truth, expected=wire.Truth)
            transport.subscribe(keys.mocap_all(fleet.name), lab.on_pose, expected=wire.Pose, min_interval_s=0.02)
            yield Flight(run_dir, f"http://127.0.0.1:{console_port}/", f"ws://127.0.0.1:{foxglove_port}", lab,
                         proc, output)
    finally:
        _stop(proc)
        assert not processes_matching(str(folder)), "processes left behind"


@pytest.fixture(scope="module")
def page(browser, flight):
    page = browser.new_page(viewport={"width": 1500, "height": 800})
    page.goto(flight.console_url, timeout=30_000)
    yield page
    page.close()


def _airborne(flight: Flight) -> None:
    assert wait_for(flight.lab.all_airborne, timeout=90, period=0.05), \
        f"the robots never flew: {flight.output.read_text()[-2000:]}"


def test_page_draws_every_robot_at_its_mocap_pose_at_5hz(flight, page):
    _airborne(flight)
    counters = "() => [window.scaffoldConsole.frames, window.scaffoldConsole.freshFrames, performance.now()]"
    frames0, fresh0, t0 = page.evaluate(counters)
    errors = []
    for _ in range(15):
        drawn = page.evaluate("() => window.scaffoldConsole.drawn")
        with flight.lab.lock:
            mocap = {rid: flight.lab.poses[rid].position for rid in flight.lab.robots}
        for rid, position in mocap.items():
            errors.append(float(np.hypot(drawn[rid]["x"] - position[0], drawn[rid]["y"] - position[1])))
        time.sleep(0.2)
    frames1, fresh1, t1 = page.evaluate(counters)
    elapsed = (t1 - t0) / 1000
    rate, fresh_rate = (frames1 - frames0) / elapsed, (fresh1 - fresh0) / elapsed
    print(f"drawn vs mocap: max {max(errors):.3f} m over {len(errors)}; view {rate:.1f} Hz, "
          f"{fresh_rate:.1f} Hz with a newer pose")
    assert max(errors) <= MAX_DRAWN_ERROR_M
    assert rate >= MIN_VIEW_HZ and fresh_rate >= MIN_VIEW_HZ
    # The table shows every robot's mode, as its status carries it.
    for rid in flight.lab.robots:
        assert page.inner_text(f"#robot-{rid} td:nth-child(2)") in ("taking_off", "flying", "holding")


def _truth_at(lab: Lab, t: float) -> wire.Truth:
    """The lab's sample nearest ``t`` (the scene's stamp: when the bridge drew it)."""
    with lab.lock:
        return min(lab.truths, key=lambda s: abs(s.t - t))


def test_foxglove_scene_puts_every_robot_at_its_true_position(flight):
    _airborne(flight)
    updates = foxglove_client.receive(flight.foxglove_url, "/scene", count=10, timeout_s=15)
    assert len(updates) >= 5, f"{len(updates)} scene updates in 15 s"
    errors = []
    for _, scene in updates:
        entities = {e.id: e for e in scene.entities}
        stamp = entities["arena"].timestamp.seconds + 1e-9 * entities["arena"].timestamp.nanos
        truth = _truth_at(flight.lab, stamp)
        for rid, position in flight.lab.robot_positions(truth).items():
            sphere = entities[f"robot/{rid}"].spheres[0].pose.position
            errors.append(float(np.linalg.norm([sphere.x - position[0], sphere.y - position[1],
                                                sphere.z - position[2]])))
        assert {"arena", "human/h1", "human/h2"} <= set(entities)
    print(f"foxglove scene vs truth: max {max(errors):.3f} m over {len(errors)}")
    assert max(errors) <= MAX_DRAWN_ERROR_M


def test_estop_all_from_the_page_cuts_every_motor_within_200ms(flight, page):
    _airborne(flight)
    page.screenshot(path=str(flight.run_dir / "console.png"))
    before = time.time()
    page.click("#estop-all")
    assert wait_for(lambda: any(not any(flight.lab.motors(s)) for s in flight.lab.since(before)), timeout=5), \
        "the motors still run 5 s after e-stop all"
    # From the click as the page saw it (its click handler's wall clock) to the lab's first sample with
    # every motor off: the lab samples its truth at 50 Hz, so this is at most 20 ms late.
    clicked = page.evaluate("() => window.scaffoldConsole.orders.at(-1)")
    assert clicked["action"] == "estop" and clicked["target"] == "all"
    clicked = clicked["clicked_at"]
    assert before - 0.05 <= clicked
    cut = next(s for s in flight.lab.since(clicked) if not any(flight.lab.motors(s)))
    print(f"e-stop all: every motor off {1000 * (cut.t - clicked):.0f} ms after the click")
    assert cut.t - clicked <= MAX_ESTOP_S
    assert wait_for(lambda: "sent estop to all" in page.inner_text("#message"), timeout=5)


def test_run_folder_has_the_foxglove_scene_the_replay_and_the_screenshot(flight, chromium):
    # Every robot e-stopped (or, with no browser, landed) ends the mission: the launch stops and writes the report.
    flight.proc.wait(timeout=120)
    schemas = set(topics_in(flight.run_dir / "log.mcap").values())
    assert {"foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.Log"} <= schemas
    assert (flight.run_dir / "replay.gif").read_bytes()[:6] == b"GIF89a"
    if not isinstance(chromium, str):
        assert (flight.run_dir / "console.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_run_replays_in_the_page_with_pause_and_scrub(flight, browser):
    flight.proc.wait(timeout=120)
    port = free_port()
    replay = subprocess.Popen([sys.executable, "-m", "scaffold_agents.cli", "console", "--run", str(flight.run_dir),
                               "--port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              stdin=subprocess.DEVNULL, start_new_session=True)
    page = browser.new_page(viewport={"width": 1500, "height": 800})
    try:
        assert wait_for(lambda: replay.poll() is not None or _listening(port), timeout=60) and replay.poll() is None
        page.goto(f"http://127.0.0.1:{port}/", timeout=30_000)
        page.wait_for_function("() => window.scaffoldConsole.frames > 3", timeout=10_000)
        assert page.is_hidden("#fleet-buttons")  # a replay sends no orders
        page.click("#play")  # pause
        page.locator("#scrub").fill("400")
        page.wait_for_timeout(500)
        t = page.evaluate("() => window.scaffoldConsole.replay.t")
        drawn = page.evaluate("() => window.scaffoldConsole.drawn")
        page.wait_for_timeout(500)
        assert page.evaluate("() => window.scaffoldConsole.replay.t") == t  # paused
        with flight.lab.lock:
            first, last = flight.lab.truths[0].t, flight.lab.truths[-1].t
        assert first - 5 < t < last
        for rid in flight.lab.robots:
            truth = flight.lab.robot_positions(_truth_at(flight.lab, drawn[rid]["pose_t"]))[rid]
            assert np.hypot(drawn[rid]["x"] - truth[0], drawn[rid]["y"] - truth[1]) <= MAX_DRAWN_ERROR_M
    finally:
        page.close()
        _stop(replay)
