"""The numeric core of the lab, without sockets: physics, wind, planner, estimator, supervisor."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from scaffold_agents.runtime.config import parse_fleet
from scaffold_agents.sim import crtp
from scaffold_agents.sim.battery import Battery
from scaffold_agents.sim.core import SimCore
from scaffold_agents.sim.drones import Drones
from scaffold_agents.sim.estimator import PositionEstimator
from scaffold_agents.sim.hl_planner import Piece, Trajectory, evaluate_piece, seventh_order_no_jerk
from scaffold_agents.sim.physics import GRAVITY, Gusts, QuadParams
from scaffold_agents.sim.setpoint import Mode, Setpoint
from scaffold_agents.sim.supervisor import State, Supervisor
from tests.sim.conftest import fleet_toml

PORTS = [40001, 40002, 40003]  # never bound: these tests drive the core directly


def fleet(extra: str = "", robot_type: str = "", n: int = 1):
    return parse_fleet(fleet_toml(PORTS[:n], extra=extra, robot_type=robot_type))


def rpyt(roll_deg: float, pitch_deg: float, thrust: int) -> crtp.Packet:
    # What cflib's send_setpoint puts on the wire: pitch negated.
    return crtp.Packet(3, 0, struct.pack("<fffH", roll_deg, -pitch_deg, 0.0, thrust))


def test_gusts_stay_within_the_bounds_and_use_them():
    rng = np.random.default_rng(3)
    bound_v, bound_a = np.array([0.2, 0.05]), np.array([0.1, 0.3])
    gusts = Gusts(bound_v, bound_a, period_s=1.5, rng=rng, t0=0.0)
    samples = [gusts.sample(t) for t in np.arange(0.0, 300.0, 0.01)]
    d_v = np.array([s[0] for s in samples])
    d_a = np.array([s[1] for s in samples])
    assert np.all(np.abs(d_v) <= bound_v[None, :, None] + 1e-12)
    assert np.all(np.abs(d_a) <= bound_a[None, :, None] + 1e-12)
    assert np.all(np.abs(d_v).max(axis=0) > 0.9 * bound_v[:, None])
    assert np.all(np.abs(d_a).max(axis=0) > 0.9 * bound_a[:, None])
    assert np.abs(d_v.mean(axis=0)).max() < 0.2 * bound_v.max()
    # Smooth: no jumps between 10 ms samples.
    assert np.abs(np.diff(d_v, axis=0)).max() < 0.02


def test_disturbance_scale_above_one_exceeds_the_model():
    base = fleet()
    doubled = fleet(extra="[sim]\ndisturbance_scale = 2.5\n")
    rtype = base.robot_types["crazyflie"]
    p1, p2 = QuadParams.from_fleet(base), QuadParams.from_fleet(doubled)
    assert p1.disturbance_velocity_mps[0] == rtype.disturbance_velocity_mps
    assert p2.disturbance_accel_mps2[0] == pytest.approx(2.5 * rtype.disturbance_accel_mps2)
    gusts = Gusts(p2.disturbance_velocity_mps, p2.disturbance_accel_mps2, 1.5, np.random.default_rng(0), 0.0)
    peak = max(np.abs(gusts.sample(t)[1]).max() for t in np.arange(0, 60, 0.01))
    assert peak > 1.5 * rtype.disturbance_accel_mps2


def test_attitude_follows_its_command_with_the_configured_lag():
    f = fleet(robot_type="attitude_time_constant_s = 0.05", extra="[sim]\ndisturbance_scale = 0.0\n")
    core = SimCore(f, 100.0)
    fw = core.firmwares[0]
    fw.handle(rpyt(0.0, 0.0, 0), core.t)  # unlock
    hover = int(GRAVITY * 0.032 * 132000 * 1.2)
    fw.handle(rpyt(10.0, -8.0, hover), core.t)
    t0 = core.t
    core.advance(t0 + 0.05)
    attitude = core.drones.truth.attitude[0]
    expected = (1 - math.exp(-1)) * np.radians([10.0, -8.0])
    np.testing.assert_allclose(attitude, expected, rtol=0.01)


def test_ground_contact_thrust_cap_and_free_fall():
    f = fleet(extra="[sim]\ndisturbance_scale = 1.0\n")
    core = SimCore(f, 0.0)
    fw = core.firmwares[0]
    start = core.drones.truth.position[0].copy()
    fw.handle(rpyt(0.0, 0.0, 0), core.t)
    below_weight = int(0.9 * GRAVITY * 0.032 * 132000)
    for k in range(100):  # 1 s tilted at 90 % of the weight, in the wind: it sits still
        fw.handle(rpyt(5.0, 5.0, below_weight), core.t)
        core.advance(core.t + 0.01)
    np.testing.assert_array_equal(core.drones.truth.position[0], start)
    assert core.drones.truth.on_ground[0]
    for k in range(50):  # way over pwm_max: the thrust is the motors' maximum
        fw.handle(rpyt(0.0, 0.0, 65535), core.t)
        core.advance(core.t + 0.01)
    rtype = f.robot_types["crazyflie"]
    assert core.drones.truth.thrust_n[0] == pytest.approx(rtype.pwm_max / rtype.pwm_per_newton)
    assert core.drones.truth.position[0, 2] > 0.1
    fw.handle(crtp.Packet(7, 0, b"\x00"), core.t)  # stop: motors off, it falls
    core.advance(core.t + 2.0)
    assert core.drones.truth.position[0, 2] == 0.0
    assert core.drones.truth.thrust_n[0] == 0.0


def test_rpyt_acceleration_is_the_fastrack_model_in_every_axis():
    f = fleet(extra="[sim]\ndisturbance_scale = 0.0\n")
    core = SimCore(f, 0.0)
    fw = core.firmwares[0]
    rtype = f.robot_types["crazyflie"]
    fw.handle(rpyt(0.0, 0.0, 0), core.t)
    thrust = 50000
    for _ in range(60):
        fw.handle(rpyt(-7.0, 11.0, thrust), core.t)
        core.advance(core.t + 0.01)
    v0, t0 = core.drones.truth.velocity[0].copy(), core.t
    for _ in range(30):
        fw.handle(rpyt(-7.0, 11.0, thrust), core.t)
        core.advance(core.t + 0.01)
    a = (core.drones.truth.velocity[0] - v0) / (core.t - t0)
    expected = [GRAVITY * math.tan(math.radians(11.0)), -GRAVITY * math.tan(math.radians(-7.0)),
                thrust / rtype.pwm_per_newton / rtype.mass_kg - GRAVITY]
    np.testing.assert_allclose(a, expected, rtol=1e-6)


def test_seventh_order_plan_meets_its_boundary_conditions():
    p0, v0, a0, p1 = np.array([0.0, 1.0, 2.0]), np.array([0.3, -0.2, 0.0]), np.array([0.1, 0.0, -0.4]), np.array([1.0, 1.5, 2.5])
    T = 1.7
    c = seventh_order_no_jerk(p0, v0, a0, p1, T)
    piece = Piece(T, np.vstack([c, np.zeros(8)]))
    pos, vel, acc = evaluate_piece(piece, 0.0)
    np.testing.assert_allclose(pos[:3], p0)
    np.testing.assert_allclose(vel[:3], v0)
    np.testing.assert_allclose(acc[:3], a0)
    jerk0 = 6 * c[:, 3]
    np.testing.assert_allclose(jerk0, 0.0, atol=1e-12)
    pos, vel, acc = evaluate_piece(piece, T)
    np.testing.assert_allclose(pos[:3], p1)
    np.testing.assert_allclose(vel[:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(acc[:3], 0.0, atol=1e-11)
    k = np.arange(8)
    jerk_end = (c * (k * (k - 1) * (k - 2))[None, :] * T ** np.maximum(k - 3, 0)).sum(axis=1)
    np.testing.assert_allclose(jerk_end, 0.0, atol=1e-10)


def test_trajectory_timescale_reverse_and_end_hold():
    piece = Piece(2.0, np.zeros((4, 8)))
    piece.coefficients[0, 1] = 0.5  # x = 0.5 t
    forward = Trajectory([piece], t_begin=10.0, timescale=2.0)
    pos, vel, _ = forward.evaluate(12.0)
    assert pos[0] == pytest.approx(0.5) and vel[0] == pytest.approx(0.25)
    pos, vel, _ = forward.evaluate(20.0)
    assert pos[0] == pytest.approx(1.0) and vel[0] == 0.0
    backward = Trajectory([piece], t_begin=0.0, reversed=True)
    pos, vel, _ = backward.evaluate(0.5)
    assert pos[0] == pytest.approx(0.75) and vel[0] == pytest.approx(-0.5)


def test_estimator_fuses_positions_and_its_variance_settles_only_with_them():
    est = PositionEstimator(np.zeros((1, 3)))
    truth = np.array([1.0, -2.0, 0.5])
    for _ in range(100):
        est.predict(np.zeros((1, 3)), 0.01)
        est.update_position(0, truth, 0.01)
    np.testing.assert_allclose(est.position[0], truth, atol=1e-3)
    settled = est.p00[0].copy()
    assert np.all(settled < 1e-3)
    for _ in range(100):
        est.predict(np.zeros((1, 3)), 0.01)
    assert np.all(est.p00[0] > 10 * settled)


def test_supervisor_sequence():
    s = Supervisor()
    for k in range(3):
        s.update(k * 0.04, 0.0, False)
    assert s.state == State.READY_TO_FLY and s.armed
    s.update(0.2, 0.0, True)
    assert s.state == State.FLYING
    s.update(0.3, 0.6, True)
    assert s.state == State.WARNING_LEVEL_OUT
    sp = Setpoint(mode_xy=Mode.ABS, mode_z=Mode.ABS, position=(1.0, 2.0, 1.0))
    levelled = s.override(sp)
    assert levelled.mode_xy == Mode.DISABLE and levelled.mode_z == Mode.ABS and levelled.roll == 0.0
    s.update(0.34, 0.01, True)
    assert s.state == State.FLYING
    # Motors off for 2 s: landed, then back to ready (auto-arming).
    s.update(1.0, 0.0, False)
    for k in range(10):
        s.update(3.0 + 0.04 * k, 0.0, False)
    assert s.state == State.READY_TO_FLY
    s.request_emergency_stop()
    s.update(4.0, 0.0, False)
    s.update(4.04, 0.0, False)
    assert s.state == State.LOCKED and s.override(sp).is_null
    s.update(10.0, 0.0, False)
    assert s.state == State.LOCKED


def test_battery_drains_faster_under_load():
    idle, flying = Battery(0.001), Battery(0.001)
    for _ in range(1000):
        idle.step(0.1, 0.0)
        flying.step(0.1, 1.0)
    assert 1.0 > idle.charge > flying.charge
    assert flying.voltage < idle.voltage < 4.2


def test_same_seed_same_flight():
    def fly():
        core = SimCore(fleet(n=2), 50.0)
        for fw in core.firmwares:
            fw.handle(crtp.Packet(8, 0, struct.pack("<BBff?f", 7, 0, 1.0, 0.0, False, 1.5)), core.t)
        while core.t < 54.0:  # mocap into the estimators, as the robot process does
            core.advance(core.t + 0.01)
            for fw in core.firmwares:
                extpos = struct.pack("<fff", *core.drones.truth.position[fw.index])
                fw.handle(crtp.Packet(6, 0, extpos), core.t)
        return core.drones.truth.position.copy()

    a, b = fly(), fly()
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a[:, 2] - 1.0) < 0.05)


def test_drones_array_shapes_and_hover_thrust():
    f = fleet(n=3)
    params = QuadParams.from_fleet(f)
    drones = Drones(params, np.array([r.start for r in f.robots]), Gusts(params.disturbance_velocity_mps,
                    params.disturbance_accel_mps2, 1.5, np.random.default_rng(0), 0.0), np.random.default_rng(1))
    assert drones.truth.position.shape == (3, 3)
    rtype = f.robot_types["crazyflie"]
    assert params.hover_pwm[0] == pytest.approx(rtype.mass_kg * GRAVITY * rtype.pwm_per_newton)


def _log_block_z(fw, core, seconds: float) -> list[float]:
    """stateEstimate.z as a cflib log block receives it: created and started over CRTP,
    sampled by the firmware every 100 ms and decoded from the data packets it sends."""
    ident = fw.log_toc.by_name["stateEstimate.z"].ident
    fw.streaming = True
    fw.handle(crtp.Packet(5, 1, struct.pack("<BBBH", 6, 1, 7, ident)), core.t)  # create: one float
    fw.handle(crtp.Packet(5, 1, bytes((3, 1, 10))), core.t)  # start, 10 x 10 ms
    fw.outbox.clear()
    end = core.t + seconds
    while core.t < end:
        core.advance(core.t + 0.01)
    values = []
    for datagram in fw.outbox:
        if datagram[0] == crtp.header(5, 2) and datagram[1] == 1:
            values.append(struct.unpack_from("<f", datagram, 5)[0])
    return values


def test_estimate_of_a_drone_lying_on_the_floor_stays_at_the_floor():
    # Issue 18: after an emergency stop the onboard estimate fell through the floor
    # (-13 m within seconds) because the floor's impulse at impact never reached the IMU.
    # No wind: its velocity disturbance is kinematic and no IMU can feel it.
    f = fleet(extra="[sim]\ndisturbance_scale = 0.0\n")
    core = SimCore(f, 0.0)
    fw = core.firmwares[0]
    fw.handle(crtp.Packet(8, 0, struct.pack("<BBff?f", 7, 0, 1.0, 0.0, False, 1.5)), core.t)  # takeoff 1 m
    while core.t < 2.5:  # mocap into the estimator while flying, as the robot process does
        core.advance(core.t + 0.01)
        fw.handle(crtp.Packet(6, 0, struct.pack("<fff", *core.drones.truth.position[0])), core.t)
    assert core.drones.truth.position[0, 2] > 0.9
    fw.handle(crtp.Packet(9, 1, b"\x03"), core.t)  # supervisor emergency stop; no more mocap
    core.advance(core.t + 1.0)  # it falls 1 m in 0.45 s
    assert fw.supervisor.state == State.LOCKED and core.drones.truth.on_ground[0]
    floor = core.drones.truth.position[0, 2]
    heights = _log_block_z(fw, core, 4.0)
    assert len(heights) >= 35
    assert max(abs(z - floor) for z in heights) < 0.04, f"estimate {min(heights):.3f}..{max(heights):.3f} m"
    # At rest the accelerometer reads the floor's support: +1 g up.
    assert fw.log_toc.by_name["acc.z"].read() == pytest.approx(1.0)
