"""The simulated lab against the real, unmodified cflib over UDP on localhost.

Each test starts its own lab on free UDP ports (never cflib's scan range) and
closes every link it opens.
"""

from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np
import pytest

from scaffold_agents.sim.physics import GRAVITY
from scaffold_agents.sim.supervisor import State
from tests.sim.conftest import ExtposeFeeder, make_fleet, wait_until

# Real time: every test talks to simulated Crazyflies over UDP through cflib (2 to 7 s each).
pytestmark = [pytest.mark.timeout(60), pytest.mark.slow]


def test_swarm_of_five_is_fully_connected_in_under_two_seconds(lab_factory):
    from cflib.crazyflie.swarm import Swarm

    import cflib.crtp

    cflib.crtp.init_drivers()
    fleet = make_fleet(5)
    lab_factory(fleet)
    uris = [r.uri for r in fleet.robots]
    swarm = Swarm(uris)
    t0 = time.monotonic()
    try:
        swarm.open_links()
        swarm.parallel_safe(lambda scf: scf.wait_for_params())
        elapsed = time.monotonic() - t0
        assert all(scf.is_params_updated() for scf in swarm._cfs.values())
        # Every parameter value arrived: cflib's cache has the whole TOC.
        values = [scf.cf.param.get_value("posCtlPid.thrustBase") for scf in swarm._cfs.values()]
        assert len(set(values)) == 1 and int(values[0]) > 20000
    finally:
        swarm.parallel(lambda scf: scf.close_link())  # close_links() is sequential, ~1 s each
    assert elapsed < 2.0, f"fully connected after {elapsed:.2f} s"


def test_parameters_set_and_read_back(lab_factory, links):
    fleet = make_fleet(1)
    lab = lab_factory(fleet)
    scf = links(fleet.robots[0].uri)
    cf = scf.cf
    fw = lab.core.firmwares[0]

    cf.param.set_value("posCtlPid.xKp", 2.75)
    cf.param.set_value("hlCommander.groupmask", 5)
    cf.param.set_value("locSrv.extPosStdDev", 0.02)
    assert wait_until(lambda: cf.param.get_value("hlCommander.groupmask") == "5", 2.0)
    # The echo updated cflib's cache; the firmware holds (and uses) the value.
    assert float(cf.param.get_value("posCtlPid.xKp")) == pytest.approx(2.75)
    assert fw.param("posCtlPid.xKp") == pytest.approx(2.75)
    assert lab.call(lambda core: core.drones.controller.gains[0, 0]) == pytest.approx(2.75)
    assert fw.hl_group_mask == 5

    # A fresh read request (not the cache) returns the new value.
    got = threading.Event()
    seen = {}

    def on_update(name, value):
        seen[name] = value
        got.set()

    cf.param.add_update_callback(group="locSrv", name="extPosStdDev", cb=on_update)
    cf.param.request_param_update("locSrv.extPosStdDev")
    assert got.wait(2.0)
    assert float(seen["locSrv.extPosStdDev"]) == pytest.approx(0.02)

    # Set by name (what Crazyswarm2's cflib backend uses), then read back.
    cf.param.set_value_raw("posCtlPid.zKp", 0x06, 3.5)
    assert wait_until(lambda: fw.param("posCtlPid.zKp") == pytest.approx(3.5), 2.0)

    # Read-only parameters are refused by cflib itself, and unknown names raise.
    with pytest.raises(AttributeError):
        cf.param.set_value("firmware.revision0", 1)
    with pytest.raises(KeyError):
        cf.param.set_value("nothere.param", 1)


def test_log_block_streams_at_the_requested_period(lab_factory, links):
    from cflib.crazyflie.log import LogConfig

    fleet = make_fleet(1)
    lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    arrivals: list[float] = []
    stamps: list[int] = []
    values: list[dict] = []
    config = LogConfig("test", period_in_ms=20)
    for name in ("stateEstimate.x", "stateEstimate.z", "pm.vbat", "supervisor.info"):
        config.add_variable(name)
    config.add_variable("kalman.varPX", "FP16")  # a fetch type other than the stored one

    def on_data(timestamp, data, logconf):
        arrivals.append(time.monotonic())
        stamps.append(timestamp)
        values.append(data)

    config.data_received_cb.add_callback(on_data)
    cf.log.add_config(config)
    config.start()
    time.sleep(2.0)
    config.stop()
    config.delete()
    assert len(arrivals) >= 90
    stamp_periods = np.diff(stamps[5:])
    assert np.all(stamp_periods == 20), f"firmware timestamps step {set(stamp_periods.tolist())} ms"
    arrival = np.diff(arrivals[5:])
    assert np.mean(arrival) == pytest.approx(0.020, rel=0.05)
    last = values[-1]
    assert last["stateEstimate.x"] == pytest.approx(1.0, abs=0.05)
    assert 3.0 < last["pm.vbat"] <= 4.2
    assert last["supervisor.info"] & 0x08  # can fly
    assert math.isfinite(last["kalman.varPX"])


def test_high_level_takeoff_reaches_the_height_and_holds_it(lab_factory, links):
    fleet = make_fleet(1)  # default robot type: gusts within its disturbance bounds
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    start = lab.snapshot().robot_positions[0].copy()
    with ExtposeFeeder(lab, {0: cf}):
        cf.param.set_value("kalman.resetEstimation", 1)
        cf.param.set_value("kalman.resetEstimation", 0)
        time.sleep(0.3)
        cf.high_level_commander.takeoff(1.0, 2.0)
        time.sleep(2.5)
        heights, drift = [], []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            snap = lab.snapshot()
            heights.append(snap.robot_positions[0, 2])
            drift.append(np.linalg.norm(snap.robot_positions[0, :2] - start[:2]))
            time.sleep(0.02)
        estimate = lab.snapshot().robot_estimates[0]
        truth = lab.snapshot().robot_positions[0]
        cf.high_level_commander.land(0.0, 1.5)
        assert wait_until(lambda: lab.snapshot().robot_positions[0, 2] < 0.02, 3.0)
    heights = np.array(heights)
    assert np.all(np.abs(heights - 1.0) < 0.05), f"height {heights.min():.3f}..{heights.max():.3f}"
    assert max(drift) < 0.10
    assert np.linalg.norm(estimate - truth) < 0.02  # the estimator fuses extpose
    fw = lab.core.firmwares[0]
    assert wait_until(lambda: lab.snapshot().robot_thrust_n[0] == 0.0, 1.0)  # landing ends with motors off
    assert fw.supervisor.state != State.LOCKED


def test_rpyt_setpoints_give_the_expected_acceleration(lab_factory, links):
    # No wind here: the acceleration must be the model's exactly.
    fleet = make_fleet(1, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    rtype = fleet.robot_types["crazyflie"]
    roll_deg, pitch_deg = -3.0, 5.0
    climb = 1.0  # m/s^2 upward
    thrust = int(round((GRAVITY + climb) * rtype.mass_kg * rtype.pwm_per_newton))

    stop = threading.Event()

    def stream():
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)  # unlock the thrust lock
        while not stop.wait(0.01):
            cf.commander.send_setpoint(roll_deg, pitch_deg, 0.0, thrust)

    sender = threading.Thread(target=stream, daemon=True)
    sender.start()
    try:
        assert wait_until(lambda: lab.snapshot().robot_positions[0, 2] > 0.05, 2.0)
        time.sleep(0.2)  # attitude lag (tau = 20 ms) long settled
        a = lab.snapshot()
        time.sleep(0.3)
        b = lab.snapshot()
    finally:
        stop.set()
        sender.join()
        cf.commander.send_stop_setpoint()
    measured = (b.robot_velocities[0] - a.robot_velocities[0]) / (b.time - a.time)
    expected = np.array([
        GRAVITY * math.tan(math.radians(pitch_deg)),  # +pitch -> +x (cflib's negation undone)
        -GRAVITY * math.tan(math.radians(roll_deg)),
        climb,
    ])
    np.testing.assert_allclose(measured, expected, rtol=0.01, atol=0.01)
    np.testing.assert_allclose(b.robot_attitudes[0], np.radians([roll_deg, pitch_deg]), atol=1e-6)


def test_watchdog_levels_out_then_stops_the_motors(lab_factory, links):
    fleet = make_fleet(1, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    rtype = fleet.robot_types["crazyflie"]
    hover = int(round(GRAVITY * 1.1 * rtype.mass_kg * rtype.pwm_per_newton))
    fw = lab.core.firmwares[0]
    cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        cf.commander.send_setpoint(4.0, 6.0, 0.0, hover)
        time.sleep(0.01)
    last_setpoint = time.monotonic()
    assert fw.supervisor.state == State.FLYING
    tilted = lab.snapshot().robot_attitudes[0]
    assert np.all(np.abs(tilted) > np.radians(3.0))

    # Silence. Within 0.5 s + one supervisor period: level out, motors still on.
    assert wait_until(lambda: fw.supervisor.state == State.WARNING_LEVEL_OUT, 1.0)
    levelled_at = time.monotonic() - last_setpoint
    time.sleep(0.15)
    snap = lab.snapshot()
    assert 0.45 < levelled_at < 0.65
    np.testing.assert_allclose(snap.robot_attitudes[0], 0.0, atol=1e-3)
    assert snap.robot_thrust_n[0] > 0.0  # z is kept: the thrust of the last setpoint

    # After 2 s of silence: motors off and locked until reboot.
    assert wait_until(lambda: fw.supervisor.state == State.LOCKED, 2.0)
    stopped_at = time.monotonic() - last_setpoint
    assert 1.95 < stopped_at < 2.2
    assert lab.snapshot().robot_thrust_n[0] == 0.0
    assert cf.supervisor.is_locked
    # Setpoints no longer spin the motors.
    for _ in range(20):
        cf.commander.send_setpoint(0.0, 0.0, 0.0, hover)
        time.sleep(0.01)
    assert lab.snapshot().robot_thrust_n[0] == 0.0


def test_emergency_stop_latches(lab_factory, links):
    fleet = make_fleet(1, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    fw = lab.core.firmwares[0]
    cf.high_level_commander.takeoff(0.8, 1.0)
    assert wait_until(lambda: lab.snapshot().robot_positions[0, 2] > 0.5, 3.0)
    cf.supervisor.send_emergency_stop()
    assert wait_until(lambda: lab.snapshot().robot_thrust_n[0] == 0.0, 0.2)
    assert wait_until(lambda: fw.supervisor.state == State.LOCKED, 0.5)
    assert wait_until(lambda: lab.snapshot().robot_positions[0, 2] == 0.0, 1.5)  # it fell
    # Latched: neither the high-level commander nor streaming setpoints start the motors.
    cf.high_level_commander.takeoff(0.8, 1.0)
    cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    for _ in range(30):
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 45000)
        time.sleep(0.01)
    assert lab.snapshot().robot_thrust_n[0] == 0.0
    assert cf.supervisor.is_locked and not cf.supervisor.can_fly
    assert lab.snapshot().robot_supervisor[0] & 0x40

    # A reboot through cflib's PowerSwitch (as for a real Crazyflie) clears it.
    from cflib.utils.power_switch import PowerSwitch

    switch = PowerSwitch(fleet.robots[0].uri)
    try:
        switch.reboot_to_fw()
    finally:
        switch.close()
    assert wait_until(lambda: fw.supervisor.state == State.READY_TO_FLY, 1.0)
    assert fw.boots == 2


def test_emergency_stop_watchdog_triggers_when_keepalives_stop(lab_factory, links):
    fleet = make_fleet(1)
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    fw = lab.core.firmwares[0]
    for _ in range(5):
        time.sleep(0.2)
        cf.supervisor.send_emergency_stop_watchdog()
    stopped = time.monotonic()
    time.sleep(0.5)
    assert fw.supervisor.state == State.READY_TO_FLY
    assert wait_until(lambda: fw.supervisor.state == State.LOCKED, 1.5)
    assert 0.95 < time.monotonic() - stopped < 1.3


def test_trajectory_upload_and_start(lab_factory, links):
    from cflib.crazyflie.mem import MemoryElement, Poly4D

    fleet = make_fleet(1, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    x0 = fleet.robots[0].start[0]
    # One piece, 2 s: z from 0.5 to 0.9 linearly, x fixed.
    line = Poly4D.Poly(values=[0.5, 0.2, 0, 0, 0, 0, 0, 0])
    still = Poly4D.Poly(values=[0.0] * 8)
    piece = Poly4D(2.0, Poly4D.Poly(values=[x0] + [0.0] * 7), Poly4D.Poly(values=[1.0] + [0.0] * 7), line, still)
    memory = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)[0]
    memory.trajectory = [piece]
    assert memory.write_data_sync()
    hl = cf.high_level_commander
    hl.define_trajectory(3, 0, 1)
    hl.takeoff(0.5, 1.5)
    time.sleep(2.0)
    hl.start_trajectory(3)
    # The piece ends at 0.2 m/s; the PID's velocity integral, wound up on the
    # ramp, overshoots by about 4 cm and bleeds off over a second or two (as a
    # Crazyflie's posCtlPid does), so the end point is judged once settled.
    samples = []
    t_start = time.monotonic()
    while time.monotonic() - t_start < 4.5:
        samples.append((time.monotonic() - t_start, float(lab.snapshot().robot_positions[0, 2])))
        time.sleep(0.05)
    times, heights = np.array(samples).T
    assert lab.core.firmwares[0].supervisor_info() & 0x200  # trajectory finished
    assert np.interp(1.0, times, heights) == pytest.approx(0.7, abs=0.05)  # on the ramp
    assert heights.max() < 0.9 + 0.06
    assert heights[-1] == pytest.approx(0.9, abs=0.03)


def test_streaming_setpoint_preempts_the_high_level_commander(lab_factory, links):
    fleet = make_fleet(1, extra="[sim]\ndisturbance_scale = 0.0\n")
    lab = lab_factory(fleet)
    cf = links(fleet.robots[0].uri).cf
    fw = lab.core.firmwares[0]
    x, y, _ = fleet.robots[0].start
    cf.high_level_commander.takeoff(0.6, 1.0)
    time.sleep(1.2)
    for _ in range(100):
        cf.commander.send_position_setpoint(x + 0.3, y, 0.6, 0.0)
        time.sleep(0.01)
    assert fw.supervisor_info() & 0x400  # high-level commander disabled by the streaming setpoint
    assert lab.snapshot().robot_positions[0, 0] > x + 0.15
    cf.commander.send_notify_setpoint_stop()
    cf.high_level_commander.go_to(x, y, 0.6, 0.0, 1.0)
    time.sleep(1.6)
    snap = lab.snapshot()
    assert snap.robot_positions[0, 0] == pytest.approx(x, abs=0.03)
    assert fw.supervisor.state == State.FLYING
