"""The delay proxy between real zenoh clients and a real router (a Python session in router mode)."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import zenoh

from scaffold_agents.launch.delay_proxy import DelayProxy, Link, LinkSpecError, parse_endpoint, parse_link
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport, zenoh_config

CLIENT = Zenoh(mode="client")


@pytest.fixture
def router():
    port = free_port()
    session = zenoh.open(zenoh_config(Zenoh(mode="router"), listen=[f"tcp/127.0.0.1:{port}"]))
    yield port
    session.close()


def one_way_delays(sender: Transport, receiver: Transport, body: str, count: int = 60, period_s: float = 0.02):
    """Publish ``count`` Poses stamped with their send time; return the receiver's one-way delays (s)."""
    delays: list[float] = []
    lock = threading.Lock()

    def on_pose(received):
        with lock:
            delays.append(received.received_at - received.message.t)

    receiver.subscribe(keys.mocap("proxytest", body), on_pose)
    key = keys.mocap("proxytest", body)
    deadline = time.monotonic() + 10
    while not delays and time.monotonic() < deadline:  # until the route exists end to end
        sender.publish(key, wire.Pose(body=body, t=time.time(), position=(0.0, 0.0, 0.0), seq=0))
        time.sleep(0.05)
    time.sleep(0.5)
    with lock:
        delays.clear()
    for seq in range(count):
        sender.publish(key, wire.Pose(body=body, t=time.time(), position=(0.0, 0.0, 0.0), seq=seq + 1))
        time.sleep(period_s)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        with lock:
            if len(delays) >= count:
                break
        time.sleep(0.02)
    with lock:
        return np.array(delays)


def test_link_specs_parse():
    assert parse_link("127.0.0.1:17447=127.0.0.1:7447,200,50") == Link("127.0.0.1", 17447, "127.0.0.1", 7447, 0.2, 0.05)
    assert parse_link("17448=tcp/10.0.0.1:7447,100") == Link("127.0.0.1", 17448, "10.0.0.1", 7447, 0.1, 0.0)
    assert parse_endpoint("tcp/[::1]:7447") == ("::1", 7447)
    for bad in ("17447", "17447=7447", "17447=7447,x", "17447=udp/1.2.3.4:5,1", "17447=7447,-1", "99999=7447,1"):
        with pytest.raises(LinkSpecError):
            parse_link(bad)


@pytest.mark.process
def test_delay_and_jitter_on_real_zenoh(router):
    proxy_port = free_port()
    link = Link("127.0.0.1", proxy_port, "127.0.0.1", router, delay_s=0.05, jitter_s=0.01, seed=1)
    with DelayProxy([link]) as proxy:
        direct = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{router}"])
        delayed = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{proxy_port}"])
        try:
            down = one_way_delays(direct, delayed, "down")  # router -> proxy -> client
            up = one_way_delays(delayed, direct, "up")  # client -> proxy -> router
        finally:
            delayed.close()
            direct.close()
        stats = proxy.stats()[link.listen_endpoint]
    for delays in (down, up):
        assert len(delays) >= 55
        # Each message is held 50 +/- 10 ms; zenoh and the scheduler add a little on top.
        assert 0.040 - 1e-3 <= delays.min() and np.percentile(delays, 95) <= 0.075, delays
        assert 0.045 <= np.median(delays) <= 0.060, np.median(delays)
        assert delays.std() > 0.002  # the jitter is real, not a constant delay
    assert stats.connections >= 1 and stats.bytes_up > 0 and stats.bytes_down > 0


@pytest.mark.process
def test_zero_delay_adds_almost_nothing(router):
    proxy_port = free_port()
    with DelayProxy([Link("127.0.0.1", proxy_port, "127.0.0.1", router)]):
        sender = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{router}"])
        direct = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{router}"])
        proxied = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{proxy_port}"])
        try:
            through_proxy = one_way_delays(sender, proxied, "viaproxy", count=100, period_s=0.005)
            straight = one_way_delays(sender, direct, "direct", count=100, period_s=0.005)
        finally:
            for t in (proxied, direct, sender):
                t.close()
    added = np.median(through_proxy) - np.median(straight)
    assert len(through_proxy) >= 95 and len(straight) >= 95
    assert added < 0.002, f"the 0 ms proxy adds {added * 1e3:.3f} ms"


@pytest.mark.process
def test_cli_serves_links_and_stops_on_sigterm(router, spawn):
    port_a, port_b = free_port(), free_port()
    proc = spawn([sys.executable, "-m", "scaffold_agents.launch.delay_proxy",
                  "--link", f"127.0.0.1:{port_a}=127.0.0.1:{router},30,5", "--link", f"{port_b}={router},0"],
                 stderr=subprocess.PIPE, text=True)
    lines = [proc.stderr.readline() for _ in range(2)]
    assert all("listening" in line for line in lines), lines
    a = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{port_a}"])
    b = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{port_b}"])
    try:
        delays = one_way_delays(b, a, "cli", count=20, period_s=0.02)
    finally:
        a.close()
        b.close()
    assert len(delays) >= 18 and 0.024 <= np.median(delays) <= 0.045
    proc.terminate()
    assert proc.wait(timeout=10) == 0


@pytest.mark.process
def test_upstream_down_refuses_then_recovers():
    upstream = free_port()
    proxy_port = free_port()
    with DelayProxy([Link("127.0.0.1", proxy_port, "127.0.0.1", upstream, delay_s=0.01)]) as proxy:
        import socket

        with socket.create_connection(("127.0.0.1", proxy_port), timeout=2) as sock:
            sock.settimeout(3)
            assert sock.recv(1) == b""  # closed: nothing listens upstream
        assert proxy.stats()[f"tcp/127.0.0.1:{proxy_port}"].upstream_failures == 1
        session = zenoh.open(zenoh_config(Zenoh(mode="router"), listen=[f"tcp/127.0.0.1:{upstream}"]))
        try:
            a = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{proxy_port}"])
            b = Transport.open(CLIENT, connect=[f"tcp/127.0.0.1:{upstream}"])
            try:
                assert len(one_way_delays(b, a, "late", count=10)) >= 9
            finally:
                a.close()
                b.close()
        finally:
            session.close()
