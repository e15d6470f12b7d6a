"""``scaffold check-config FILE``: validate a fleet file and print what it describes."""

from __future__ import annotations

import argparse

from scaffold_agents.runtime.config import Fleet, load_fleet


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="the fleet file (TOML)")


def summary(fleet: Fleet) -> str:
    (x0, y0, z0), (x1, y1, z1) = fleet.arena.min, fleet.arena.max
    lines = [
        f"fleet {fleet.name!r}: arena {x1 - x0:g} x {y1 - y0:g} x {z1 - z0:g} m, "
        f"{len(fleet.obstacles)} static obstacles, {len(fleet.robots)} robots, {len(fleet.humans)} humans",
    ]
    for robot in sorted(fleet.robots, key=lambda r: r.priority):
        rt = fleet.robot_types[robot.type]
        lines.append(
            f"  robot {robot.id:<6} priority {robot.priority:<2} {robot.uri:<28} "
            f"start {list(robot.start)} -> goal {list(robot.goal)}  v_p {rt.planner_speed_mps} m/s"
        )
    for human in fleet.humans:
        lines.append(f"  human {human.id:<6} start {list(human.start)} -> {len(human.goals)} goal(s) "
                     f"at {human.speed_mps} m/s")
    p, pl, t, z = fleet.prediction, fleet.planner, fleet.timing, fleet.zenoh
    lines += [
        f"  safety: P_th {fleet.safety.p_th}, clock skew bound {fleet.safety.clock_skew_bound_s} s, "
        f"delay bound {fleet.safety.delay_bound_s} s",
        f"  prediction: {p.grid_resolution_m} m grid, {p.horizon_s} s horizon at {p.time_step_s} s, "
        f"{len(p.betas)} betas, {len(fleet.candidate_goals())} candidate goals",
        f"  planner: {pl.resolution_m} m, flight height {pl.flight_height_m} m; tracking {t.tracking_rate_hz} Hz, "
        f"planning {t.planning_rate_hz} Hz, commit horizon {t.commit_horizon_s} s",
        f"  zenoh: {z.mode}, connect {z.connect}, listen {z.listen}, router {z.router}, "
        f"multicast {'on' if z.multicast_scouting else 'off'}, lease {z.lease_ms} ms",
        (f"  security: mutual TLS, keys in {z.tls.keys_dir}, operators {z.tls.operators}, access control "
         f"{'on' if z.tls.access_control else 'off'}") if z.tls else
        "  security: plain TCP" + (" (insecure = true: reachable beyond this machine)" if z.insecure
                                   else ", loopback only"),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    fleet = load_fleet(args.file)
    print(summary(fleet))
    print("ok")
    return 0
