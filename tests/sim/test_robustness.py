"""Garbage, vanishing clients and reconnections leave the lab running and the other drones alone."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from scaffold_agents.sim.supervisor import State
from tests.sim.conftest import ExtposeFeeder, make_fleet, wait_until

pytestmark = pytest.mark.timeout(90)

# Payload lengths (command byte included) that the CRTP protocol (Bitcraze's documentation of
# firmware 2024+ and cflib 0.1.34) allows, per (port, channel, first byte). Written from the
# protocol, not from the firmware code,
# so that "every fuzzed datagram was rejected" is checked against the spec.
_HL_LENGTHS = {0: 2, 1: 10, 2: 10, 3: 2, 4: 23, 5: 9, 6: 9, 7: 15, 8: 15, 9: 16, 10: 16, 11: 24, 12: 24, 13: 10}
_GENERIC_LENGTHS = {0: {1}, 1: {17}, 2: {17}, 5: {17}, 6: {29}, 7: {17}, 8: {17}, 9: {17}, 10: {17}, 11: {16}}


def could_be_valid(port: int, channel: int, payload: bytes) -> bool:
    """True if the spec admits this packet as a command (so a fuzzer must not count it as garbage)."""
    n = len(payload)
    first = payload[0] if payload else None
    if port == 0xF:  # link control: echo, source and sink take anything; null packets too
        return True
    if port == 0xD:  # platform
        if channel == 2:
            return True
        if channel == 1:
            return n == 1
        if channel == 0:
            return n in (1, 2)
        return False
    if port == 0x2:  # param
        if channel == 0:
            return payload == b"\x03" or (n == 3 and first == 2)
        if channel == 1:
            return n == 2
        if channel == 2:
            return 3 <= n <= 10
        if channel == 3:
            return n >= 1 and first <= 8
        return False
    if port == 0x3:
        return channel == 0 and n == 14
    if port == 0x4:  # mem
        if channel == 0:
            return payload in (b"\x00", b"\x01") or (n == 2 and first == 2)
        if channel == 1:
            return n == 6
        if channel == 2:
            return 5 <= n <= 29
        return False
    if port == 0x5:  # log
        if channel == 0:
            return payload == b"\x03" or (n == 3 and first == 2)
        if channel == 1 and n >= 1:
            if first == 5:
                return n == 1
            if first in (6, 7):
                return n >= 2 and (n - 2) % 3 == 0
            if first == 3:
                return n == 3
            if first == 8:
                return n == 4
            if first in (2, 4):
                return n == 2
            if first in (0, 1):
                return True
        return False
    if port == 0x6:  # localization
        if channel == 0:
            return n == 12
        if channel == 1 and n >= 1:
            return (first == 8 and n == 29) or (first in (3, 4) and n == 1) or first not in (3, 4, 8)
        if channel == 2:
            return True
        return False
    if port == 0x7:  # commander generic
        if channel == 0 and n >= 1:
            return first in (3, 4) or n in _GENERIC_LENGTHS.get(first, set())
        if channel == 1:
            return n == 5 and first == 0
        return False
    if port == 0x8:
        return channel == 0 and n >= 1 and _HL_LENGTHS.get(first) == n
    if port == 0x9:  # supervisor
        if channel == 0:
            return n == 1
        if channel == 1:
            return (first == 1 and n == 2) or (first in (2, 3, 4) and n == 1)
        return False
    return False  # console (client to drone) and unassigned ports


def fuzz_datagrams(count: int, rng: np.random.Generator) -> list[bytes]:
    """``count`` datagrams that are garbage by the spec: empty, oversize, or an invalid packet."""
    out: list[bytes] = []
    while len(out) < count:
        kind = rng.random()
        if kind < 0.02:
            out.append(b"")
            continue
        if kind < 0.07:
            out.append(rng.bytes(int(rng.integers(32, 200))))
            continue
        port = int(rng.integers(0, 16))
        channel = int(rng.integers(0, 4))
        length = int(rng.integers(0, 31))
        payload = bytearray(rng.bytes(length))
        if payload and rng.random() < 0.7:
            payload[0] = int(rng.integers(0, 16))  # plausible command bytes, where the bugs hide
        header = (port << 4) | (0x0C if rng.random() < 0.8 else 0) | channel
        if could_be_valid(port, channel, bytes(payload)):
            continue
        out.append(bytes((header,)) + bytes(payload))
    return out


def firmware_state(fw) -> tuple:
    """Everything a packet could change in one emulated Crazyflie (not the time-driven parts)."""
    sup = fw.supervisor
    return (
        tuple(sorted(fw.param_values.items())),
        tuple((b.ident, tuple(v.ident for v, _ in b.variables), b.period_s, b.running) for b in fw.log_blocks.values()),
        fw.commander.setpoint, fw.commander.priority, fw.thrust_locked,
        sup.state, sup.armed, sup.emergency_stop_requested, sup.emergency_stop_parameter, sup.keepalive_time,
        fw.planner.state, bytes(fw.trajectory_memory), tuple(sorted(fw.trajectory_definitions.items())),
        fw.hl_group_mask, fw.powered, fw.boots, fw.ext_pose_count,
    )


def send_paced(sock: socket.socket, target: tuple[str, int], datagrams: list[bytes], link) -> None:
    """Send in bursts small enough that the lab's receive buffer never overflows."""
    start = link.stats.received
    for k in range(0, len(datagrams), 100):
        for datagram in datagrams[k : k + 100]:
            sock.sendto(datagram, target)
        assert wait_until(lambda: link.stats.received >= start + min(k + 100, len(datagrams)), 5.0, 0.002)


def test_ten_thousand_fuzzed_datagrams_change_nothing(lab_factory, links):
    from cflib.crazyflie.log import LogConfig

    fleet = make_fleet(2)
    lab = lab_factory(fleet)
    target, bystander = lab.server.links
    victim_fw = lab.core.firmwares[0]

    # The bystander flies a hover with mocap and streams a log block at 20 ms.
    cf_b = links(fleet.robots[1].uri).cf
    arrivals: list[float] = []
    config = LogConfig("bystander", 20)
    config.add_variable("stateEstimate.z")
    config.data_received_cb.add_callback(lambda ts, data, conf: arrivals.append(time.monotonic()))
    cf_b.log.add_config(config)
    config.start()
    with ExtposeFeeder(lab, {1: cf_b}):
        cf_b.high_level_commander.takeoff(0.7, 1.0)
        time.sleep(1.5)
        before = lab.call(lambda core: firmware_state(victim_fw))
        malformed_before = target.stats.malformed
        datagrams = fuzz_datagrams(10_000, np.random.default_rng(7))
        heights = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            t_fuzz = time.monotonic()
            for k in range(0, 10_000, 1000):
                send_paced(sock, target.address, datagrams[k : k + 1000], target)
                heights.append(lab.snapshot().robot_positions[1, 2])
            t_done = time.monotonic()
        after = lab.call(lambda core: firmware_state(victim_fw))
        rejected = target.stats.malformed - malformed_before

    assert target.stats.received >= 10_000
    assert rejected == 10_000, f"{10_000 - rejected} fuzzed datagrams were accepted"
    assert after == before
    assert target.peer is None  # garbage does not take the link over
    # The bystander kept flying and streaming, undisturbed.
    assert np.all(np.abs(np.array(heights) - 0.7) < 0.05)
    during = np.array([a for a in arrivals if t_fuzz <= a <= t_done])
    assert len(during) >= 0.9 * (t_done - t_fuzz) / 0.020
    assert np.max(np.diff(during)) < 0.1

    # And the fuzzed drone still connects and answers normally.
    cf_a = links(fleet.robots[0].uri).cf
    assert cf_a.param.get_value("stabilizer.stop") == "0"
    assert cf_a.supervisor.can_fly


def test_random_datagrams_of_any_kind_never_break_the_lab(lab_factory, links):
    fleet = make_fleet(2)
    lab = lab_factory(fleet)
    target, bystander = lab.server.links
    cf_b = links(fleet.robots[1].uri).cf
    cf_b.high_level_commander.takeoff(0.6, 1.0)
    rng = np.random.default_rng(11)
    datagrams = [rng.bytes(int(rng.integers(0, 40))) for _ in range(5000)]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        send_paced(sock, target.address, datagrams, target)
    time.sleep(1.0)
    assert lab._thread is not None and lab._thread.is_alive()
    assert lab.snapshot().robot_positions[1, 2] == pytest.approx(0.6, abs=0.05)
    # Whatever the random bytes did to the target, a reboot through PowerSwitch restores it.
    from cflib.utils.power_switch import PowerSwitch

    switch = PowerSwitch(fleet.robots[0].uri)
    try:
        switch.reboot_to_fw()
    finally:
        switch.close()
    cf_a = links(fleet.robots[0].uri).cf
    assert cf_a.supervisor.can_fly


_CLIENT = textwrap.dedent(
    """
    import sys, time
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie
    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(sys.argv[1], cf=Crazyflie(rw_cache=None))
    scf.open_link()
    scf.wait_for_params()
    config = LogConfig("doomed", 10)
    config.add_variable("stateEstimate.z")
    scf.cf.log.add_config(config)
    config.start()
    scf.cf.commander.send_setpoint(0, 0, 0, 0)
    print("streaming", flush=True)
    while True:
        scf.cf.commander.send_setpoint(0, 0, 0, int(sys.argv[2]))
        time.sleep(0.01)
    """
)


@pytest.mark.process
def test_client_killed_mid_stream_then_a_new_client_reconnects(lab_factory, links, spawn, tmp_path):
    from cflib.crazyflie.log import LogConfig

    fleet = make_fleet(2, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    rtype = fleet.robot_types["crazyflie"]
    climb = int(1.05 * 9.81 * rtype.mass_kg * rtype.pwm_per_newton)
    script = tmp_path / "client.py"
    script.write_text(_CLIENT)
    child = spawn([sys.executable, str(script), fleet.robots[0].uri, str(climb)], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "streaming"
    fw = lab.core.firmwares[0]
    victim = lab.server.links[0]

    cf_b = links(fleet.robots[1].uri).cf
    cf_b.high_level_commander.takeoff(0.5, 1.0)
    time.sleep(1.0)
    assert fw.supervisor.state == State.FLYING
    assert victim.stats.sent > 50  # the log block streams to the client

    os.killpg(child.pid, signal.SIGKILL)  # no close_link, no goodbye
    child.wait(timeout=5)
    killed = time.monotonic()
    sent_at_kill = victim.stats.sent
    # The watchdog takes over: level out, then motors off and locked.
    assert wait_until(lambda: fw.supervisor.state == State.LOCKED, 3.0)
    assert 1.9 < time.monotonic() - killed < 2.5
    time.sleep(1.2)
    # Streaming to the dead address stopped once the peer had been silent for 1 s.
    sent_after = victim.stats.sent
    time.sleep(0.5)
    assert victim.stats.sent == sent_after
    assert sent_after - sent_at_kill < 150
    # The other drone never noticed.
    assert lab.snapshot().robot_positions[1, 2] == pytest.approx(0.5, abs=0.03)

    # A new client connects to the same drone: full TOC, logs stream again, it sees the lock.
    scf = links(fleet.robots[0].uri)
    cf = scf.cf
    got: list[float] = []
    config = LogConfig("again", 10)
    config.add_variable("supervisor.info")
    config.data_received_cb.add_callback(lambda ts, data, conf: got.append(data["supervisor.info"]))
    cf.log.add_config(config)
    config.start()
    assert wait_until(lambda: len(got) >= 20, 2.0)
    assert got[-1] & 0x40  # locked
    assert fw.boots == 1
