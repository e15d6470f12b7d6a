"""Stand-ins for the robot processes' traffic, to load the simulated lab the way a mission does.

``python -m scaffold_agents.sim.loadgen --fleet F`` opens one real cflib link per
simulated robot and, like ``scaffold robot`` does (``robot/crazyflie_link.py``):
a 100 ms health log block (``pm.vbat``, ``supervisor.info``), the Kalman
estimator reset for mocap, the thrust unlock, then every 10 ms per drone one
``send_extpose`` with its latest mocap pose (from Zenoh) and one
``send_setpoint`` (roll, pitch, thrust) from a PD hover controller at
``--height`` above its start. It is a load generator, not a controller to
fly missions with; it prints ``flying`` once every drone is above half the
height, and runs until SIGINT/SIGTERM or ``--duration``.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from typing import cast

import numpy as np

from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import load_fleet
from scaffold_agents.runtime.transport import Received, Transport

GRAVITY = 9.81
KP_XY, KD_XY = 1.5, 1.2  # rad per m, rad per m/s (small-angle PD)
KP_Z, KD_Z = 4.0, 3.0
MAX_TILT_DEG = 10.0


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fleet", required=True)
    parser.add_argument("--height", type=float, default=1.0)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--mode", default=None)
    parser.add_argument("--connect", action="append", default=None)
    return parser.parse_args(argv)


def _open_link(robot):
    """A cflib link set up as ``scaffold robot`` sets one up: health log block, Kalman reset, thrust unlock."""
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    scf = SyncCrazyflie(robot.uri, cf=Crazyflie(rw_cache=None))
    scf.open_link()
    scf.wait_for_params()
    config = LogConfig("health", 100)
    config.add_variable("pm.vbat", "float")
    config.add_variable("supervisor.info", "uint16_t")
    scf.cf.log.add_config(config)
    config.start()
    scf.cf.param.set_value("stabilizer.estimator", "2")
    scf.cf.param.set_value("kalman.resetEstimation", "1")
    scf.cf.param.set_value("kalman.resetEstimation", "0")
    scf.cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    return scf


def _hover_setpoint(robot, rtype, pose: wire.Pose, height: float) -> tuple[float, float, int]:
    """(roll deg, pitch deg, thrust PWM) of the PD hover controller at ``height`` above the robot's start."""
    p, v = np.array(pose.position), np.array(pose.velocity)
    ref = np.array([robot.start[0], robot.start[1], robot.start[2] + height])
    e = ref - p
    pitch = np.clip(math.degrees(KP_XY * e[0] - KD_XY * v[0]), -MAX_TILT_DEG, MAX_TILT_DEG)
    roll = np.clip(-math.degrees(KP_XY * e[1] - KD_XY * v[1]), -MAX_TILT_DEG, MAX_TILT_DEG)
    accel = GRAVITY + KP_Z * e[2] - KD_Z * v[2]
    thrust = int(np.clip(accel * rtype.mass_kg * rtype.pwm_per_newton, 0, rtype.pwm_max))
    return float(roll), float(pitch), thrust


def _fly(fleet, links: list, latest: dict[str, wire.Pose], args: argparse.Namespace, stop: threading.Event) -> None:
    """Every 10 ms per drone: its latest mocap pose as extpose, then a hover setpoint; ``flying`` once all are up."""
    announced = False
    period = 0.01
    next_time = time.monotonic()
    end = None if args.duration is None else next_time + args.duration
    while not stop.is_set() and (end is None or time.monotonic() < end):
        airborne = 0
        for robot, scf in links:
            pose = latest.get(robot.id)
            if pose is None:
                continue
            scf.cf.extpos.send_extpose(*np.array(pose.position), *pose.orientation)
            roll, pitch, thrust = _hover_setpoint(robot, fleet.robot_types[robot.type], pose, args.height)
            scf.cf.commander.send_setpoint(roll, pitch, 0.0, thrust)
            airborne += pose.position[2] > robot.start[2] + 0.5 * args.height
        if not announced and airborne == len(links):
            print("flying", flush=True)
            announced = True
        next_time += period
        delay = next_time - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            next_time = time.monotonic()


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    fleet = load_fleet(args.fleet)
    robots = [r for r in fleet.robots if r.simulated]

    import cflib.crtp

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    cflib.crtp.init_drivers()
    latest: dict[str, wire.Pose] = {}
    transport = Transport.open(fleet.zenoh, mode=args.mode, connect=args.connect)
    def on_pose(received: Received) -> None:
        pose = cast(wire.Pose, received.message)  # subscribed with expected=wire.Pose
        latest[pose.body] = pose

    transport.subscribe(keys.mocap_all(fleet.name), on_pose, expected=wire.Pose)
    links = []
    try:
        for robot in robots:
            links.append((robot, _open_link(robot)))
        _fly(fleet, links, latest, args, stop)
    finally:
        for _, scf in links:
            try:
                scf.cf.commander.send_stop_setpoint()
                scf.close_link()
            except Exception:
                pass
        transport.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
