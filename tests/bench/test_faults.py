"""``scaffold bench faults``: its measurement helpers on synthetic logs, its fault hooks (the lab's
and the delay proxy's control ports, garbage liveliness tokens), and two cheap cases end to end
against real processes."""

from __future__ import annotations

import json
import selectors
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from scaffold_agents.bench import faults
from scaffold_agents.errors import UserError
from scaffold_agents.launch.child import processes_matching
from scaffold_agents.launch.delay_proxy import DelayProxy, Link
from scaffold_agents.runtime import control, keys
from scaffold_agents.runtime.config import Mocap, Zenoh, load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport, zenoh_config
from scaffold_agents.sim.control import LabControl
from scaffold_agents.sim.mocap import MocapSystem
from scaffold_agents.sim.udp_server import CrtpServer
from tests.fleets import ROOT, localized_fleet, shortened_pair
from tests.util import wait_for

T = 1_800_000_000.0


# -- measurements --------------------------------------------------------------------------

def test_peer_loss_is_read_from_the_survivors_log_line_for_that_victim_after_the_fault():
    log = "\n".join([
        f"2026-01-01 cf2 scaffold.robot WARNING: peer cf1 lost (liveliness) at {T - 5:.3f}",  # before the fault
        f"2026-01-01 cf2 scaffold.robot INFO: peer cf1 alive again at {T - 4:.3f}",
        f"2026-01-01 cf2 scaffold.robot WARNING: peer cf3 lost (liveliness) at {T + 0.010:.3f}",  # another peer
        f"2026-01-01 cf2 scaffold.robot WARNING: peer cf1 lost (liveliness) at {T + 0.042:.3f}",
    ])
    assert faults.peer_loss_ms(log, "cf1", T) == pytest.approx(42.0, abs=0.5)
    assert faults.peer_loss_ms(log, "cf4", T) is None
    assert faults.peer_loss_ms("", "cf1", T) is None


def test_motors_off_is_the_first_truth_sample_after_the_fault_with_the_motors_off():
    t = T + np.arange(10) * 0.02
    on = np.array([True, False, True, True, True, True, False, False, False, False])  # off once before the fault
    assert faults.motors_off_ms(t, on, T + 0.03) == pytest.approx(90.0)
    assert faults.motors_off_ms(t, np.ones(10, bool), T) is None


def test_modes_after_the_fault_start_with_the_mode_it_struck_in():
    times = [T - 0.4, T - 0.2, T + 0.2, T + 0.4, T + 0.6]
    modes = ["taking_off", "flying", "flying", "holding", "flying"]
    assert faults.modes_after(times, modes, T) == ["flying", "holding", "flying"]


def test_the_bounds_of_issue_18_per_case():
    row = {"contacts": 0, "recorder_dropped": 0, "survivors": ["cf2"], "survivors_at_goal": ["cf2"],
           "peer_loss_detected_ms": 100.0}
    assert all(faults.checks(faults.CASES["kill_robot"], row, 1000).values())
    assert not faults.checks(faults.CASES["kill_robot"], {**row, "peer_loss_detected_ms": 100.5}, 1000)[
        "peer_loss_within_100ms"]
    assert not faults.checks(faults.CASES["kill_robot"], {**row, "survivors_at_goal": []}, 1000)["survivors_at_goal"]
    stop = faults.CASES["stop_robot_3s"]
    assert faults.checks(stop, {**row, "peer_loss_detected_ms": 1200.0}, 1000)["peer_loss_within_lease_plus_200ms"]
    assert not faults.checks(stop, {**row, "peer_loss_detected_ms": None}, 1000)["peer_loss_within_lease_plus_200ms"]
    assert not faults.checks(stop, {**row, "contacts": 1}, 1000)["no_contact"]
    estop = faults.checks(faults.CASES["estop_all"], {**row, "victim_motors_off_ms": 101.0}, 1000)
    assert estop == {"no_contact": True, "recorder_dropped_0": True, "motors_off_within_100ms": False}


def test_case_names_are_checked():
    assert [c.name for c in faults.parse_cases("estop_all, garbage")] == ["estop_all", "garbage"]
    assert len(faults.parse_cases(None)) == 10
    for bad in ("estop", "garbage,garbage", ","):
        with pytest.raises(UserError, match="--cases"):
            faults.parse_cases(bad)


def test_a_case_fleet_has_free_ports_and_the_control_ports_its_case_needs(tmp_path):
    source = localized_fleet("pair", tmp_path)
    path, lab_port, link_port = faults.case_fleet(source, tmp_path, faults.CASES["delay_spike_300ms"])
    fleet = load_fleet(path)
    assert lab_port is None and fleet.sim.control_port is None
    assert [(link.robot, link.control_port) for link in fleet.links] == [("cf1", link_port)]
    path, lab_port, _ = faults.case_fleet(source, tmp_path, faults.CASES["mocap_dropout_3s"])
    assert load_fleet(path).sim.control_port == lab_port and not load_fleet(path).links


# -- the hooks -------------------------------------------------------------------------------

def test_the_lab_control_hides_a_body_and_loses_crtp_datagrams_and_refuses_bad_orders():
    port = free_port(socket.SOCK_DGRAM)
    mocap = MocapSystem(Mocap(noise_m=0.0), np.random.default_rng(0), ["cf1", "h1"], T)
    selector = selectors.DefaultSelector()
    udp = free_port(socket.SOCK_DGRAM)
    server = CrtpServer([("cf1", f"udp://127.0.0.1:{udp}")], [object()], selector)
    lab = LabControl(port, mocap, server)
    answers: list[dict] = []

    def ask(request) -> dict:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(2.0)
            sock.sendto(request if isinstance(request, bytes) else json.dumps(request).encode(), ("127.0.0.1", port))
            time.sleep(0.05)
            lab.handle(T)
            answers.append(json.loads(sock.recv(4096)))
            return answers[-1]

    try:
        assert ask({"op": "occlude", "body": "cf1", "for_s": 0.5}) == {"ok": True, "t": T, "body": "cf1",
                                                                        "until": T + 0.5}
        positions, quats = np.zeros((2, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
        assert mocap.capture(T + 0.49, positions, quats).body_ids == ("h1",)
        assert mocap.capture(T + 0.5, positions, quats).body_ids == ("cf1", "h1")
        assert ask({"op": "crtp_loss", "robot": "cf1", "p": 0.5})["ok"]
        link = server.links[0]
        lost = sum(link.lose(T + k) for k in range(1000))
        assert 400 < lost < 600 and link.stats.lost == lost
        for bad, why in (({"op": "occlude", "body": "nobody", "for_s": 1}, "no body"),
                         ({"op": "occlude", "body": "cf1", "for_s": -1}, "for_s"),
                         ({"op": "crtp_loss", "robot": "cf1", "p": 1.5}, "'p'"),
                         ({"op": "explode"}, "unknown op"), (b"\xff{", "JSON")):
            reply = ask(bad)
            assert not reply["ok"] and why in reply["error"], reply
    finally:
        lab.close()
        server.close()
        selector.close()


def test_a_delay_spike_on_a_proxied_link_comes_and_goes():
    upstream = socket.create_server(("127.0.0.1", 0))
    up_port = upstream.getsockname()[1]

    def echo():
        conn, _ = upstream.accept()
        with conn:
            while data := conn.recv(4096):
                conn.sendall(data)

    threading.Thread(target=echo, daemon=True).start()
    control_port, listen = free_port(socket.SOCK_DGRAM), free_port()
    with DelayProxy([Link("127.0.0.1", listen, "127.0.0.1", up_port, control_port=control_port)]):
        with socket.create_connection(("127.0.0.1", listen), timeout=5) as conn:
            def round_trip() -> float:
                start = time.monotonic()
                conn.sendall(b"x")
                conn.recv(16)
                return time.monotonic() - start

            assert round_trip() < 0.1
            reply = control.send(control_port, {"op": "delay", "delay_ms": 150, "for_s": 0.6})
            assert reply["ok"] and reply["until"] > reply["t"]
            assert 0.28 < round_trip() < 0.6  # 150 ms each way
            time.sleep(0.7)
            assert round_trip() < 0.1
            with pytest.raises(control.ControlError, match="delay_ms"):
                control.send(control_port, {"op": "delay", "delay_ms": -1, "for_s": 1})
    upstream.close()


@pytest.mark.process
def test_liveliness_tokens_that_are_not_a_fleet_robots_are_rejected_or_ignored():
    port = free_port()
    router = zenoh.open(zenoh_config(Zenoh(mode="router"), listen=[f"tcp/127.0.0.1:{port}"]))
    client = Zenoh(mode="client", connect=[f"tcp/127.0.0.1:{port}"])
    events: list[tuple[str, bool]] = []
    try:
        with Transport.open(client) as watcher, Transport.open(client) as other:
            watcher.watch_liveliness(keys.alive_all("lab"), lambda key, up: events.append((key, up)))
            other.declare_token("scaffold/lab/alive/robot/9-not-an-id")
            other.declare_token(keys.alive("lab", "ghost"))
            assert wait_for(lambda: watcher.rejections.snapshot().get("key") == 1 and events, 10)
            assert events == [(keys.alive("lab", "ghost"), True)]  # a valid key: the node decides (below)
    finally:
        router.close()


@pytest.fixture(scope="module")
def pair_node():
    from scaffold_agents.eval.drone_link import SimDroneLink
    from scaffold_agents.eval.episode import SimClock
    from scaffold_agents.eval.network import LinkModel, SimNetwork
    from scaffold_agents.robot.blocks import build_blocks
    from scaffold_agents.robot.node import RobotNode
    from scaffold_agents.sim.core import SimCore

    fleet = load_fleet(ROOT / "deploy" / "pair.toml")
    clock = SimClock(T)
    network = SimNetwork({r.id: LinkModel(0.0, 0.0, 0.0) for r in fleet.robots}, seed=1)
    return RobotNode(fleet, "cf2", clock=clock, bus=network.bus("cf2", clock),
                     link=SimDroneLink(SimCore(fleet, T).firmware("cf2"), clock), blocks=build_blocks(fleet, "cf2"))


def test_a_robot_takes_a_token_for_a_robot_the_fleet_does_not_have_for_no_peer(pair_node):
    pair_node.on_liveliness(keys.alive(pair_node.fleet.name, "ghost"), True)
    pair_node.on_liveliness(keys.alive(pair_node.fleet.name, "ghost"), False)
    assert "ghost" not in [p.robot_id for p in pair_node.peers.snapshot()]
    pair_node._peer_plans(T)  # raised for every cycle once (no fleet entry for "ghost")


def test_a_robot_whose_drone_is_locked_fails_instead_of_flying_on(pair_node):
    from dataclasses import dataclass

    from scaffold_agents.robot.crazyflie_link import LinkHealth

    @dataclass
    class LockedLink:
        inner: object

        def health(self):  # bit 6 of supervisor.info: locked (the watchdog cut the motors)
            return LinkHealth(True, 4.0, 1.0, 1 << 6, 0.0)

        def __getattr__(self, name):
            return getattr(self.inner, name)

    link, pair_node.link = pair_node.link, LockedLink(pair_node.link)
    try:
        pair_node.mission.mode = "flying"
        pair_node.tracking_tick()
        assert pair_node.mission.mode == "failed" and "locked" in pair_node.mission.detail
    finally:
        pair_node.link = link


# -- two cheap cases, end to end ---------------------------------------------------------------



@pytest.mark.process
def test_estop_all_and_garbage_against_real_processes(tmp_path):
    fleet = shortened_pair(tmp_path)
    out = tmp_path / "faults"
    proc = subprocess.run(
        [sys.executable, "-m", "scaffold_agents.cli", "bench", "faults", "--cases", "estop_all,garbage", "--json",
         "--out", str(out), "--fleet", str(fleet), "--timeout", "90"],
        capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    assert proc.stdout.strip(), proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert not processes_matching(str(out)), "processes left behind"
    assert result["lease_ms"] == 1000 and result["bounds"]["peer_loss_sigstop_ms"] == 1200
    estop, garbage = result["cases"]["estop_all"], result["cases"]["garbage"]
    for row in (estop, garbage):
        assert row["contacts"] == 0 and row["recorder_dropped"] == 0, row
        assert row["survivors"] == ["cf1", "cf2"] and not row["log_problems"], row
    assert estop["victim_motors_off_ms"] is not None and estop["victim_motors_off_ms"] <= 100, estop
    assert set(estop["motors_off_ms_by_robot"]) == {"cf1", "cf2"}
    assert all(modes[-1] == "estopped" for modes in estop["modes_after_fault"].values()), estop
    assert garbage["survivors_at_goal"] == ["cf1", "cf2"], garbage
    assert min(garbage["rejected_by_robot"].values()) > 100 and garbage["rejected_by_recorder"] > 100, garbage
    assert result["pass"], {k: v.get("checks") for k, v in result["cases"].items()}


def test_log_problems_count_tracebacks_and_errors_and_keep_late_planning_apart(tmp_path):
    (tmp_path / "robot-cf1.log").write_text(
        "2026-12-21 09:18:08,294 cf1 scaffold.robot ERROR: planning cycle failed: the planning worker did not "
        "answer within 2.0 s\n2026-12-21 09:18:09,000 cf1 scaffold.transport WARNING: rejected message\n")
    (tmp_path / "recorder.log").write_text("Traceback (most recent call last):\n  x\nValueError: y\n"
                                           "2026-12-21 09:18:10,000 rec scaffold.record ERROR: writer stopped\n")
    (tmp_path / "lab.log").write_text("2026-12-21 09:18:10,000 lab scaffold.sim INFO: all fine\n")
    problems, late = faults.log_problems(tmp_path)
    assert problems == {"recorder": 2}
    assert late == {"robot-cf1": 1}
