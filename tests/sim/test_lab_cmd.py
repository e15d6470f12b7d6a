"""``scaffold sim`` as an OS process: it serves CRTP, publishes on Zenoh, stops cleanly, fails clearly."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.sim.conftest import fleet_toml, udp_ports, wait_until

pytestmark = [pytest.mark.timeout(60), pytest.mark.process]

SCAFFOLD = [sys.executable, "-m", "scaffold_agents.cli", "sim"]


def probe(port: int, timeout_s: float) -> bool:
    """A CRTP null packet, as cflib's scan sends; any answer means a Crazyflie is there."""
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(0.1)
        while time.monotonic() < deadline:
            try:
                sock.sendto(b"\xff", ("127.0.0.1", port))
                return bool(sock.recvfrom(64)[0])
            except OSError:
                time.sleep(0.05)
    return False


def test_sim_serves_crtp_publishes_mocap_and_stops_on_sigterm(spawn, tmp_path):
    ports = udp_ports(2)
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_toml(ports))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    child = spawn(SCAFFOLD + ["--fleet", str(path), "--mode", "peer", "--listen", endpoint, "--status-every", "1"],
                  stderr=subprocess.PIPE, text=True)
    assert all(probe(port, 20.0) for port in ports)
    poses: list = []
    lock = threading.Lock()

    def on_pose(received):
        with lock:
            poses.append(received.message)

    with Transport.open(Zenoh(mode="peer"), connect=[endpoint]) as observer:
        observer.subscribe(keys.mocap_all("simtest"), on_pose, expected=wire.Pose)
        assert wait_until(lambda: len(poses) > 100, 10.0)
    with lock:
        assert {p.body for p in poses} == {"cf1", "cf2"}
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=10) == 0
    err = child.stderr.read()
    assert "2 Crazyflies" in err and "cpu=" in err
    assert not probe(ports[0], 0.3)  # the sockets are closed


def test_sim_without_zenoh_runs_for_its_duration(spawn, tmp_path):
    ports = udp_ports(1)
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_toml(ports))
    started = time.monotonic()
    child = spawn(SCAFFOLD + ["--fleet", str(path), "--no-zenoh", "--duration", "2"], stderr=subprocess.PIPE, text=True)
    assert probe(ports[0], 20.0)
    assert child.wait(timeout=30) == 0
    assert time.monotonic() - started >= 2.0


def test_bad_fleet_file_is_one_line_and_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[arena]\nmin = [0, 0, 0]\n")
    result = subprocess.run(SCAFFOLD + ["--fleet", str(path), "--no-zenoh"], capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scaffold sim: error: fleet file")


def test_a_taken_port_is_a_clear_error(tmp_path):
    ports = udp_ports(1)
    path = tmp_path / "fleet.toml"
    path.write_text(fleet_toml(ports))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as squatter:
        squatter.bind(("127.0.0.1", ports[0]))
        result = subprocess.run(SCAFFOLD + ["--fleet", str(path), "--no-zenoh", "--duration", "1"],
                                capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "cannot listen on 127.0.0.1:%d" % ports[0] in result.stderr
    assert "Traceback" not in result.stderr
