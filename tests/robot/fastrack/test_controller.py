"""The tracking controller: cflib units and signs, the latency predictor, and the blend's certificate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scaffold_agents.robot.fastrack.controller import (
    DIAG_MODE,
    DIAG_VALUE,
    DIAG_ZETA_R,
    DIAG_ZETA_V,
    MODE_OPTIMAL,
    MODE_OUTSIDE,
    MODE_SMOOTH,
    BatchTrackingController,
    TrackingController,
)
from scaffold_agents.robot.fastrack.params import GRAVITY_MPS2


@pytest.fixture
def controller(paper_solution, paper_actuator):
    return TrackingController(paper_solution, paper_actuator)


def test_hover_on_the_reference(controller, paper_actuator):
    roll, pitch, thrust = controller.control((1.0, 2.0, 1.0), (0.0, 0.0, 0.0), (1.0, 2.0, 1.0), (0.0, 0.0, 0.0))
    assert (roll, pitch) == (0.0, 0.0)
    assert thrust == paper_actuator.hover_pwm == round(0.032 * GRAVITY_MPS2 * 132000)
    assert controller.last_modes == (MODE_SMOOTH,) * 3


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("error", [0.05, 0.15, -0.05, -0.15])
def test_signs_follow_the_project_convention(controller, paper_actuator, axis, error):
    """vx' = g tan(pitch), vy' = -g tan(roll), vz' = thrust / m - g: push back toward the reference."""
    position = [0.0, 0.0, 1.0]
    position[axis] += error
    roll, pitch, thrust = controller.control(position, (0, 0, 0), (0.0, 0.0, 1.0), (0, 0, 0))
    accel = [GRAVITY_MPS2 * math.tan(math.radians(pitch)), -GRAVITY_MPS2 * math.tan(math.radians(roll)),
             thrust / paper_actuator.pwm_per_newton / paper_actuator.mass_kg - GRAVITY_MPS2]
    assert accel[axis] * error < 0
    for other in set(range(3)) - {axis}:
        assert abs(accel[other]) < 1e-9 or (other == 2 and abs(accel[other]) < 1e-3)


def test_outputs_respect_the_limits(controller, paper_robot_type, paper_actuator):
    rng = np.random.default_rng(3)
    tilt_deg = math.degrees(paper_robot_type.max_tilt_rad)
    for _ in range(500):
        ref = rng.uniform(-3, 3, 3)
        roll, pitch, thrust = controller.control(ref + rng.normal(0, 0.3, 3), rng.normal(0, 0.5, 3), ref, rng.uniform(-0.4, 0.4, 3))
        assert isinstance(thrust, int)
        assert abs(roll) <= tilt_deg + 1e-9 and abs(pitch) <= tilt_deg + 1e-9
        accel_z = thrust / paper_actuator.pwm_per_newton / paper_actuator.mass_kg
        assert paper_robot_type.thrust_min_mps2 - 1e-3 <= accel_z <= paper_robot_type.thrust_max_mps2 + 1e-3
        assert 0 <= thrust <= paper_actuator.pwm_max


def test_far_from_the_reference_it_still_pushes_back(controller):
    roll, pitch, thrust = controller.control((5.0, -5.0, 3.0), (0, 0, 0), (0.0, 0.0, 1.0), (0, 0, 0))
    assert controller.last_modes == (MODE_OUTSIDE,) * 3
    assert pitch < 0 and roll < 0 and thrust < 41437


def test_predictor_replays_latency_and_lag_exactly(paper_solution, paper_actuator, paper_params):
    """With no disturbance the predicted state is the true present state: integrate the
    accel-lag plant finely (independently of the controller's closed forms) and compare."""
    tau = paper_params.attitude_time_constant_s
    period = 1.0 / paper_params.control_rate_hz
    latency = 0.013  # not a multiple of the period
    controller = BatchTrackingController(paper_solution, paper_actuator)
    controller.reset(0.0)
    fine = 2000
    dt = period / fine
    p = np.array([0.05, -0.1, 1.1])
    v = np.array([0.2, 0.1, -0.1])
    alpha = np.zeros(3)
    lag = np.array([tau, tau, 0.0])
    ref = np.array([0.0, 0.0, 1.0])
    w = np.array([0.3, -0.2, 0.0])
    history = []  # (time, p, v) at every fine step
    t = 0.0
    command = np.zeros(3)
    for step in range(40):
        history.append((t, p.copy(), v.copy()))
        times = np.array([h[0] for h in history])
        k = int(np.argmin(np.abs(times - (t - latency)))) if t >= latency else None
        if k is not None:
            pose_t, pose_p, pose_v = history[k]
            controller.state_in[0, 0] = pose_p
            controller.state_in[0, 1] = pose_v
            controller.state_in[0, 2] = ref
            controller.state_in[0, 3] = w
            controller.step(now_s=t, pose_age_s=t - pose_t)
            diag = controller.out_diag[0]
            true_zeta_r = p - ref + lag * v
            true_zeta_v = v + lag * alpha
            np.testing.assert_allclose(diag[:, DIAG_ZETA_R], true_zeta_r, atol=2e-6)
            np.testing.assert_allclose(diag[:, DIAG_ZETA_V], true_zeta_v, atol=2e-5)
            roll, pitch, thrust = controller.out_cmd[0]
            command = np.array([GRAVITY_MPS2 * math.tan(math.radians(pitch)), -GRAVITY_MPS2 * math.tan(math.radians(roll)),
                                thrust / paper_actuator.pwm_per_newton / paper_actuator.mass_kg - GRAVITY_MPS2])
        for _ in range(fine):
            alpha_dot = np.where(lag > 0, (command - alpha) / np.where(lag > 0, lag, 1.0), 0.0)
            alpha = np.where(lag > 0, alpha + alpha_dot * dt, command)
            v = v + alpha * dt
            p = p + v * dt
            ref = ref + w * dt
            t += dt
            history.append((t, p.copy(), v.copy()))


def test_chosen_control_keeps_the_state_in_the_level_set(paper_solution, paper_actuator):
    """The certificate behind the blend: from any state inside the level set, whatever the
    controller picks (smooth or optimal) has worst-case value after one hold <= the level."""
    rng = np.random.default_rng(7)
    n = 4000
    batch = BatchTrackingController(paper_solution, paper_actuator, batch=n)
    batch.reset(0.0)
    zeta_r = np.empty((n, 3))
    zeta_v = np.empty((n, 3))
    for axis in range(3):
        ax = paper_solution.axis(axis)
        i, j = np.nonzero(ax.values <= ax.level)
        pick = rng.integers(0, len(i), n)
        # Off the nodes: anywhere within half a cell of a node inside.
        zeta_r[:, axis] = ax.grid.r[i[pick]] + rng.uniform(-0.5, 0.5, n) * ax.grid.dr
        zeta_v[:, axis] = ax.grid.v[j[pick]] + rng.uniform(-0.5, 0.5, n) * ax.grid.dv
    lag = np.array([paper_solution.axis(a).game.lag_s for a in range(3)])
    ref_velocity = rng.uniform(-0.4, 0.4, (n, 3))
    # At rest in attitude (hover history), so zeta_v = v and zeta_r = r + lag v.
    batch.state_in[:, 1] = zeta_v
    batch.state_in[:, 2] = 0.0
    batch.state_in[:, 0] = zeta_r - lag * zeta_v - zeta_v * batch.max_pose_age_s
    batch.state_in[:, 3] = ref_velocity
    batch.step(now_s=0.0)
    np.testing.assert_allclose(batch.out_diag[:, :, DIAG_ZETA_R], zeta_r, atol=1e-9)
    modes = batch.out_diag[:, :, DIAG_MODE]
    assert (modes == MODE_SMOOTH).any() and (modes == MODE_OPTIMAL).any()
    accel = np.stack([
        GRAVITY_MPS2 * np.tan(np.radians(batch.out_cmd[:, 1])),
        -GRAVITY_MPS2 * np.tan(np.radians(batch.out_cmd[:, 0])),
        batch.out_cmd[:, 2] / paper_actuator.pwm_per_newton / paper_actuator.mass_kg - GRAVITY_MPS2,
    ], axis=1)
    for axis in range(3):
        ax = paper_solution.axis(axis)
        inside = batch.out_diag[:, axis, DIAG_VALUE] <= ax.level
        # Worst value after holding the chosen u, interpolated in u between the tabulated
        # controls (an upper bound when W is quasi-convex in u).
        tables = np.array([ax.grid.interpolate(w, zeta_r[:, axis], zeta_v[:, axis]) for w in ax.hold_values])
        u = accel[:, axis]
        upper = np.empty(n)
        for k in range(n):
            # (thrust comes in PWM steps of 1 / (pwm_per_newton mass) = 0.24 mm/s^2)
            exact = np.nonzero(np.abs(ax.controls - u[k]) < 3e-4)[0]
            if exact.size:  # an optimal (tabulated) control
                upper[k] = tables[exact[0], k]
            else:  # a smooth one, between two tabulated controls
                assert ax.controls[0] < u[k] < ax.controls[-1]
                m = int(np.searchsorted(ax.controls, u[k]))
                upper[k] = max(tables[m - 1, k], tables[m, k])
        bad = inside & (upper > ax.level + 1e-9)
        assert not bad.any(), (axis, bad.sum(), inside.sum(), (upper - ax.level)[bad][:5], modes[bad, axis][:5], u[bad][:5])
