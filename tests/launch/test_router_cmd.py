"""``scaffold router``: its help, its errors for bad flags, and a real router that carries messages.

Real processes on free ports; every wait is bounded and every child is stopped by PID."""

from __future__ import annotations

import subprocess
import time

import pytest

from scaffold_agents.launch.processes import ProcessGroup, scaffold_command, wait_log_line, wait_tcp
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport
from tests.util import Inbox, wait_for

pytestmark = pytest.mark.process  # starts OS processes or zenoh sessions


def _scaffold(*args: str, timeout_s: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(scaffold_command(*args), capture_output=True, text=True, timeout=timeout_s,
                          stdin=subprocess.DEVNULL)


def test_router_help_lists_its_options():
    done = _scaffold("router", "--help")
    assert done.returncode == 0, done.stderr
    for flag in ("--listen", "--fleet", "--identity", "--lease-ms"):
        assert flag in done.stdout
    assert "router" in _scaffold("--help").stdout


@pytest.mark.parametrize("flags, says", [
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--lease-ms", "0"], "--lease-ms: must be a positive whole number"),
    (["--lease-ms", "soon"], "--lease-ms: must be a positive whole number"),
    (["--listen", "localhost:7447"], "--listen: 'localhost:7447' is not a zenoh endpoint"),
    ([], "give --listen ENDPOINT or --fleet FLEET.toml"),
    (["--fleet", "no-such-fleet.toml"], "no-such-fleet.toml"),
])
def test_bad_flags_give_one_clear_line(flags, says):
    done = _scaffold("router", *flags)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "scaffold router: error:" in done.stderr and says in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_a_scaffold_router_carries_messages_between_clients(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    group = ProcessGroup(tmp_path / "logs")
    sessions: list[Transport] = []
    try:
        router = group.start("router", scaffold_command("router", "--listen", endpoint))
        assert wait_tcp("127.0.0.1", int(endpoint.rsplit(":", 1)[1]), 15, router), router.tail()
        assert wait_log_line(router, f"ready ({endpoint}, plain TCP)", 15), router.tail()
        client = Zenoh(mode="client")
        sessions += [Transport.open(client, connect=[endpoint]) for _ in range(2)]
        inbox = Inbox()
        sessions[1].subscribe(keys.mocap("lab", "h1"), inbox, expected=wire.Pose)
        pose = wire.Pose(body="h1", t=time.time(), position=(1.0, 2.0, 0.0))
        # The subscription reaches the publisher through the router a moment later: keep putting until it lands.
        assert wait_for(lambda: sessions[0].publish(keys.mocap("lab", "h1"), pose) or len(inbox) > 0, timeout=10,
                        period=0.1), router.tail()
        assert inbox.snapshot()[0].message.position == (1.0, 2.0, 0.0)
    finally:
        for session in sessions:
            session.close()
        group.stop_all(timeout_s=5)
    assert router.returncode() == 0, router.tail()
