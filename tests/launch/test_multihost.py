"""Robots as separate hosts: each robot process in its own network namespace, flying the pair
scenario against the lab and the router in the root namespace, only over veth links."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest

from scaffold_agents.launch import netns
from scaffold_agents.launch.processes import ProcessGroup, scaffold_command, wait_crtp, wait_tcp
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.fleets import PAIR_SHORTENED, ROOT, free_udp_ports

REASON = netns.unavailable_reason()
pytestmark = [pytest.mark.skipif(REASON is not None, reason=f"network namespaces unavailable: {REASON}"), pytest.mark.process]


def test_pair_flies_with_each_robot_on_its_own_host(tmp_path):
    port = free_port()
    with netns.NamespaceLab(2) as hosts:
        text = (ROOT / "deploy" / "pair.toml").read_text()
        for old, new in PAIR_SHORTENED.items():
            text = text.replace(old, new)
        text = text.replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}")
        udp = free_udp_ports(2)
        # Each drone's radio is reachable from its robot's host only: the lab serves it on that link.
        for i, (old, new) in enumerate(zip(re.findall(r"udp://127\.0\.0\.1:\d+", text), udp)):
            text = text.replace(old, f"udp://{hosts[i].host_ip}:{new}")
        fleet_path = tmp_path / "pair.toml"
        fleet_path.write_text(text)
        fleet = load_fleet(fleet_path)
        group = ProcessGroup(tmp_path / "logs")
        statuses: dict[str, wire.Status] = {}
        truths: list[wire.Truth] = []
        lock = threading.Lock()
        monitor = None
        robots = []
        try:
            listen = [f"tcp/127.0.0.1:{port}"] + [f"tcp/{h.host_ip}:{port}" for h in hosts.namespaces]
            router = group.start("router", scaffold_command("router", *sum((["--listen", e] for e in listen), [])))
            assert wait_tcp("127.0.0.1", port, 15, router), router.tail()
            sim = group.start("sim", scaffold_command("sim", "--fleet", str(fleet_path)))
            for robot, host in zip(fleet.robots, hosts.namespaces):
                assert wait_crtp(host.host_ip, robot.udp_port, 30, sim), sim.tail()
            monitor = Transport.open(fleet.zenoh)

            def on_status(r):
                with lock:
                    statuses[r.message.robot_id] = r.message

            def on_truth(r):
                with lock:
                    truths.append(r.message)

            monitor.subscribe(keys.statuses_all(fleet.name), on_status, expected=wire.Status)
            monitor.subscribe(keys.truth_all(fleet.name), on_truth, expected=wire.Truth)
            for robot, host in zip(fleet.robots, hosts.namespaces):
                log = open(tmp_path / "logs" / f"robot-{robot.id}.log", "wb")
                robots.append(hosts.popen(host.index, scaffold_command(
                    "robot", "--fleet", str(fleet_path), "--id", robot.id,
                    "--connect", f"tcp/{host.host_ip}:{port}"), stdout=log, stderr=log))
            deadline = time.monotonic() + 150
            while time.monotonic() < deadline:
                with lock:
                    done = len(statuses) == 2 and all(s.mode == "landed" for s in statuses.values())
                if done:
                    break
                assert all(p.poll() is None for p in robots), "a robot process died"
                time.sleep(0.2)
            with lock:
                assert done, {k: v.mode for k, v in statuses.items()}
                assert all(s.goal_reached for s in statuses.values())
                history = list(truths)
            # Each robot heard the other one: its peer's plans crossed two veth links and the router.
            for rid, other in (("cf1", "cf2"), ("cf2", "cf1")):
                assert other in statuses[rid].message_ages_ms
            ids = history[0].ids
            a, b = ids.index("cf1"), ids.index("cf2")
            separation = min(float(np.linalg.norm(t.positions[a] - t.positions[b])) for t in history)
            assert separation > history[0].radii[a] + history[0].radii[b]
        finally:
            for proc in robots:
                if proc.poll() is None:
                    proc.terminate()
            for proc in robots:
                try:
                    proc.wait(timeout=20)
                except Exception:
                    proc.kill()
                    proc.wait(timeout=5)
            if monitor is not None:
                monitor.close()
            group.stop_all(8.0)
