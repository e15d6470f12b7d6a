"""Robots as separate hosts: processes in network namespaces that reach a router only over veth links."""

import json
import subprocess
import sys
import time

import pytest
import zenoh

from scaffold_agents.launch import netns
from scaffold_agents.record.mcap_log import read_log
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import zenoh_config
from tests.util import wait_for_line

REASON = netns.unavailable_reason()
pytestmark = [pytest.mark.skipif(REASON is not None, reason=f"network namespaces unavailable: {REASON}"), pytest.mark.process]

CONNECT_PROBE = """
import socket, sys
host, port = sys.argv[1], int(sys.argv[2])
try:
    socket.create_connection((host, port), timeout=1.0).close()
    print("connected")
except OSError as exc:
    print(type(exc).__name__, exc.errno)
"""


def fleet_file(path, endpoint):
    path.write_text(f"""name = "bench"
[arena]
min = [0.0, 0.0, 0.0]
max = [10.0, 8.0, 3.0]
[[robots]]
id = "cf1"
priority = 0
uri = "udp://127.0.0.1:19850"
start = [1.0, 1.0, 0.0]
goal = [5.0, 5.0, 0.0]
[zenoh]
mode = "client"
connect = ["{endpoint}"]
insecure = true
""")
    return path


def test_two_namespaces_talk_through_the_root_router_only(tmp_path, spawn):
    port = free_port()
    with netns.NamespaceLab(2) as lab:
        a, b = lab[0], lab[1]
        assert a.host_ip != b.host_ip and a.ns_ip.rsplit(".", 2)[0] == b.ns_ip.rsplit(".", 2)[0]
        router = zenoh.open(zenoh_config(Zenoh(mode="router"),
                                         listen=[f"tcp/{a.host_ip}:{port}", f"tcp/{b.host_ip}:{port}"]))
        try:
            # What a process inside namespace a can reach: its own link to the root namespace, nothing else.
            probe = lambda host: lab.run(0, [sys.executable, "-c", CONNECT_PROBE, host, str(port)]).stdout.strip()
            assert probe(a.host_ip) == "connected"
            assert probe("127.0.0.1").startswith("ConnectionRefusedError")  # its loopback is its own
            assert probe(b.ns_ip).startswith("OSError")  # no route to the other namespace
            assert probe(b.host_ip).startswith("OSError")

            fleet = fleet_file(tmp_path / "bench.toml", f"tcp/{b.host_ip}:{port}")
            run_dir = tmp_path / "run"
            recorder = spawn(b.command([sys.executable, "-m", "scaffold_agents.cli", "record", "--fleet", str(fleet),
                                        "--out", str(run_dir), "--json"]),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            wait_for_line(recorder.stderr, "recording")
            time.sleep(1.0)
            publisher = spawn(a.command([sys.executable, "-m", "scaffold_agents.bench.pose_stream", "--connect",
                                         f"tcp/{a.host_ip}:{port}", "--rate", "100", "--count", "200"]))
            assert publisher.wait(timeout=30) == 0
            time.sleep(0.5)
            recorder.terminate()
            out, _ = recorder.communicate(timeout=20)
            assert recorder.returncode == 0
            summary = json.loads(out.strip().splitlines()[-1])
        finally:
            router.close()
    seqs = [json.loads(r.data)["seq"] for r in read_log(run_dir / "log.mcap") if r.topic == "scaffold/bench/mocap/cf1"]
    assert len(seqs) >= 190 and seqs == sorted(seqs) and seqs[-1] == 199
    assert summary["messages"] == len(seqs)
    leftovers = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert all(ns.name not in leftovers for ns in (a, b))


def test_leftovers_of_a_dead_owner_are_removed():
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    name = f"{netns.DEFAULT_PREFIX}-{dead.pid}-beef-0"
    host_if = f"{netns.DEFAULT_PREFIX}beefh0"
    subprocess.run(["ip", "netns", "add", name], check=True)
    subprocess.run(["ip", "link", "add", host_if, "type", "veth", "peer", "name", f"{netns.DEFAULT_PREFIX}beefn0"],
                   check=True)
    subprocess.run(["ip", "link", "set", "dev", host_if, "alias", f"{netns.ALIAS_MARK}{dead.pid}"], check=True)
    removed = netns.cleanup_leftovers()
    assert name in removed and host_if in removed
    assert name not in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert subprocess.run(["ip", "link", "show", host_if], capture_output=True).returncode != 0


def test_a_live_lab_survives_cleanup():
    with netns.NamespaceLab(1) as lab:
        assert lab[0].name not in netns.cleanup_leftovers()
        assert lab.run(0, ["ip", "-o", "addr", "show", "dev", lab[0].ns_if]).stdout.count(lab[0].ns_ip) == 1
    assert lab.namespaces == []
