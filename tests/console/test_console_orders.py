"""The console's web server with a real zenoh session: its views draw what is on the wire, its orders reach the
command keys as ``scaffold command`` puts them, and a bad order (a click outside the arena, an unknown robot,
malformed JSON) is refused with its reason while nothing is sent."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from scaffold_agents.console.fleet_view import FleetView
from scaffold_agents.console.live import LiveSource
from scaffold_agents.console.orders import Orders
from scaffold_agents.console.web import WebServer, make_app
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh, load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.fleets import localized_fleet
from tests.util import Inbox, wait_for

pytestmark = pytest.mark.process  # zenoh sessions and a web server on loopback

PEER = Zenoh(mode="peer")


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    fleet = load_fleet(localized_fleet("pair", tmp_path_factory.mktemp("orders")))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    commands = Inbox()
    with Transport.open(PEER, listen=[endpoint]) as robots, Transport.open(PEER, connect=[endpoint]) as operator:
        robots.subscribe(f"{keys.prefix(fleet.name)}/cmd/**", commands, expected=wire.Command)
        view = FleetView(fleet)
        view.subscribe(operator)
        app = make_app(LiveSource(fleet, view), Orders(operator, fleet, "alice", repeat=1).order)
        with WebServer(app, port=free_port()) as server:
            yield fleet, server.url, robots, commands


def _post(url: str, body: bytes) -> tuple[int, dict]:
    request = urllib.request.Request(url + "api/command", data=body, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as error:
        return error.code, json.loads(error.read())


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as response:
        return json.loads(response.read())


def test_the_view_shows_a_pose_and_a_plan_put_on_the_wire(console):
    fleet, url, robots, _ = console
    now = time.time()
    times = now + np.arange(0, 3.0, 0.1)
    positions = np.column_stack([1 + 0.4 * (times - now), np.full(times.size, 1.0), np.full(times.size, 1.0)])
    plan = wire.Plan(robot_id="cf1", priority=0, seq=7, made_at=now, committed_until=now + 1.0, times=times,
                     positions=positions, velocities=np.zeros_like(positions), teb_m=(0.1, 0.1, 0.05),
                     body_radius_m=0.1, speed_limit_mps=0.4, goal=(7.0, 5.0, 1.0))

    def view_has_both():
        robots.publish(keys.mocap(fleet.name, "cf1"), wire.Pose(body="cf1", t=time.time(), position=(1.5, 1.0, 1.0)))
        robots.publish(keys.plan(fleet.name, "cf1"), plan)
        cf1 = _get(url + "api/view")["robots"][0]
        return cf1["position"] == [1.5, 1.0, 1.0] and cf1["plan_seq"] == 7

    assert wait_for(view_has_both, timeout=10, period=0.2)
    cf1 = _get(url + "api/view")["robots"][0]
    assert cf1["teb_m"] == [0.1, 0.1, 0.05]
    # The committed piece ends at committed_until (1 s of the 3 s plan); the rest goes on from there.
    assert cf1["committed"][-1][0] == pytest.approx(1.4, abs=0.05)
    assert cf1["rest"][0] == cf1["committed"][-1] and cf1["rest"][-1][0] == pytest.approx(2.16, abs=0.05)
    assert _get(url + "api/arena")["arena"] == {"min": [0.0, 0.0, 0.0], "max": [8.0, 6.0, 2.5]}


def test_a_goto_click_becomes_the_command_scaffold_command_sends(console):
    fleet, url, _, commands = console
    status, answer = _post(url, json.dumps({"target": "cf2", "action": "goto", "goal": [2.5, 3.0]}).encode())
    assert status == 200, answer
    assert wait_for(lambda: len(commands) >= 1, timeout=5)
    received = commands.snapshot()[-1]
    assert received.key == keys.command(fleet.name, "cf2", "alice")
    assert received.message.action == "goto" and received.message.sender == "alice"
    assert received.message.goal == (2.5, 3.0, fleet.planner.flight_height_m)  # a map click flies at flight height


@pytest.mark.parametrize(("body", "reason"), [
    (b'{"target": "cf1", "action": "goto", "goal": [9.5, 3.0]}', "outside the arena"),
    (b'{"target": "cf1", "action": "goto", "goal": [1.0, "x"]}', "expected [x, y] or [x, y, z]"),
    (b'{"target": "cf1", "action": "goto"}', "goto needs"),
    (b'{"target": "cf1", "action": "land", "goal": [1.0, 1.0]}', "goto only"),
    (b'{"target": "cf9", "action": "estop"}', "no robot 'cf9'"),
    (b'{"target": "cf1", "action": "fly"}', "unknown action"),
    (b'{"target": "cf1", "action": "estop", "why": 1}', "unknown field"),
    (b'["cf1", "estop"]', "JSON object"),
    (b'{"target": "cf1", "act', "JSON object"),
    (b'\xff\xfe', "JSON object"),
])
def test_a_bad_order_is_refused_with_its_reason_and_nothing_is_sent(console, body, reason):
    _, url, _, commands = console
    before = len(commands)
    status, answer = _post(url, body)
    assert status == 400 and reason in answer["error"], answer
    time.sleep(0.2)
    assert len(commands) == before
