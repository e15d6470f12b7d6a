"""One valid example of every wire message, for round trips and mutation fuzzing."""

import time

import numpy as np

from scaffold_agents.runtime import wire


def examples() -> list[wire.Message]:
    now = time.time()
    n = 50
    times = now + np.linspace(0.0, 10.0, n)
    positions = np.column_stack([np.linspace(1, 5, n), np.linspace(1, 3, n), np.full(n, 1.0)])
    return [
        wire.Pose(body="cf1", t=now, position=(1.0, 2.0, 0.5), orientation=(0.0, 0.0, 0.0, 1.0),
                  velocity=(0.1, 0.0, 0.0), seq=7, source="sim"),
        wire.Plan(robot_id="cf2", priority=1, seq=3, made_at=now, committed_until=now + 0.6, times=times,
                  positions=positions, velocities=np.gradient(positions, times, axis=0), teb_m=(0.2, 0.2, 0.15),
                  body_radius_m=0.1, speed_limit_mps=0.4, goal=(5.0, 3.0, 0.0)),
        wire.Status(robot_id="cf1", t=now, mode="flying", position=(1.0, 1.0, 1.0), goal=(5.0, 3.0, 0.0),
                    battery_v=3.9, link_quality=1.0, plan_ms=4.2, connect_s=0.35, message_ages_ms={"cf2": 12.0},
                    rejected={"schema": 2}, human_beta={"h1": 3.0}),
        wire.Command(target="all", action="estop", sender="operator", t=now),
        wire.Command(target="cf1", action="goto", sender="operator", t=now, goal=(2.0, 2.0, 1.0)),
        wire.MocapStatus(bridge="mocap", t=now, system="vicon", host="10.0.0.5", state="streaming",
                         frame_rate_hz=100.0, frames=1000, bodies_tracked=["cf1", "h1"], unknown_bodies={"wand": 3}),
        wire.Truth(t=now, ids=["cf1", "h1"], kinds=["robot", "human"], positions=np.zeros((2, 3)),
                   velocities=np.zeros((2, 3)), radii=np.array([0.1, 0.25]), motors_on=[True, False]),
    ]
