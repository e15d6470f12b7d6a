"""How much CPU the recorder needs under the paper scenario's message load.

Starts a zenoh router (in this process), ``scaffold record`` as its own OS
process, and publishes the traffic of the paper's fleet from this process:
15 mocap bodies (5 robots + 10 humans) at ``--pose-hz``, ground truth at
50 Hz, and 5 robots' statuses and plans (``--plan-points`` points each) at
10 Hz: about 2,000 messages/s at the defaults. Reports the recorder's CPU time
per second of wall clock (1.0 = one core) as the recorder itself measures it,
and whether it kept up (written vs published, dropped).

``python -m scaffold_agents.record.load [--seconds S]``; it follows the
benchmark interface (``add_arguments``, ``run(args) -> dict``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zenoh

from scaffold_agents.robot.mission import MissionMode
from scaffold_agents.runtime import keys, wire
from scaffold_agents.runtime.config import Zenoh
from scaffold_agents.runtime.net import free_port
from scaffold_agents.runtime.transport import Transport, zenoh_config

ROBOTS = [f"cf{i}" for i in range(1, 6)]
HUMANS = [f"h{i}" for i in range(1, 11)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=20.0, help="how long to publish (default 20)")
    parser.add_argument("--pose-hz", type=float, default=120.0, help="mocap rate per body (default 120)")
    parser.add_argument("--plan-points", type=int, default=600, help="points per plan (default 600)")


def _fleet_file(folder: Path, endpoint: str) -> Path:
    lines = ['name = "lab"', "[arena]", "min = [0.0, 0.0, 0.0]", "max = [25.0, 20.0, 3.0]"]
    for i, rid in enumerate(ROBOTS):
        lines += ["[[robots]]", f'id = "{rid}"', f"priority = {i}", f'uri = "udp://127.0.0.1:{19850 + i}"',
                  f"start = [{1 + i}.0, 1.0, 0.0]", f"goal = [{1 + i}.0, 18.0, 0.0]"]
    lines += ["[zenoh]", 'mode = "client"', f'connect = ["{endpoint}"]']
    path = folder / "fleet.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(args: argparse.Namespace) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="scaffold-record-load-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(zenoh_config(Zenoh(mode="router"), listen=[endpoint]))
    fleet = _fleet_file(folder, endpoint)
    recorder = subprocess.Popen(
        [sys.executable, "-m", "scaffold_agents.cli", "record", "--fleet", str(fleet), "--out", str(folder / "run"),
         "--json", "--progress", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    published = 0
    try:
        assert recorder.stderr is not None  # started with stderr=PIPE
        recorder.stderr.readline()  # "recording ..."
        publisher = Transport.open(Zenoh(mode="client"), connect=[endpoint])
        time.sleep(1.0)
        n = args.plan_points
        rng = np.random.default_rng(0)
        bodies = ROBOTS + HUMANS
        base = rng.uniform(1, 19, size=(len(bodies), 3))
        pose_period, truth_period, robot_period = 1.0 / args.pose_hz, 1.0 / 50.0, 0.1
        start = time.monotonic()
        next_pose = next_truth = next_robot = start
        seq = 0
        print(f"record load: {args.seconds:g} s of ~{len(bodies) * args.pose_hz + 50 + 100:.0f} msg/s",
              file=sys.stderr)
        while (now := time.monotonic()) < start + args.seconds:
            t = time.time()
            if now >= next_pose:
                for body, p in zip(bodies, base):
                    publisher.publish(keys.mocap("lab", body), wire.Pose(body=body, t=t, position=p, seq=seq))
                published += len(bodies)
                seq += 1
                next_pose += pose_period
            if now >= next_truth:
                kinds: list[wire.BodyKind] = ["robot" if k < 5 else "human" for k in range(15)]
                publisher.publish(keys.truth("lab"), wire.Truth(
                    t=t, ids=bodies, kinds=kinds, positions=base, velocities=base * 0,
                    radii=np.full(len(bodies), 0.1), motors_on=[True] * 5 + [False] * 10))
                published += 1
                next_truth += truth_period
            if now >= next_robot:
                times = t + 0.1 * np.arange(n)
                path = np.column_stack([np.linspace(1, 20, n), np.linspace(1, 18, n), np.ones(n)])
                for i, rid in enumerate(ROBOTS):
                    publisher.publish(keys.plan("lab", rid), wire.Plan(
                        robot_id=rid, priority=i, seq=seq, made_at=t, committed_until=t + 0.6, times=times,
                        positions=path, velocities=path * 0, teb_m=(0.2, 0.2, 0.15), body_radius_m=0.1,
                        speed_limit_mps=0.4, goal=(20.0, 18.0, 0.0)))
                    publisher.publish(keys.status("lab", rid), wire.Status(
                        robot_id=rid, t=t, mode=MissionMode.FLYING, position=tuple(base[i]), goal=(20.0, 18.0, 0.0),
                        plan_ms=30.0, predict_ms=10.0, replan_hz=10.0, message_ages_ms={r: 2.0 for r in ROBOTS},
                        human_beta={h: 1.0 for h in HUMANS}))
                published += 2 * len(ROBOTS)
                next_robot += robot_period
            wake = min(next_pose, next_truth, next_robot) - time.monotonic()
            if wake > 0:
                time.sleep(wake)
        time.sleep(1.0)
        publisher.close()
        recorder.terminate()
        out, err = recorder.communicate(timeout=60)
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait()
        router.close()
    summary = json.loads(out.strip().splitlines()[-1])
    log_size = (folder / "run" / "log.mcap").stat().st_size
    return {
        "seconds": args.seconds,
        "published": published,
        "published_per_s": round(published / args.seconds, 1),
        "recorded": summary["messages"],
        "dropped": summary["dropped"],
        "recorder_cpu_fraction": summary["cpu_fraction"],
        "recorder_cpu_percent_of_one_core": round(100 * summary["cpu_fraction"], 1),
        "log_mb": round(log_size / 1e6, 2),
        "log_mb_per_min": round(log_size / 1e6 / summary["duration_s"] * 60, 2),
        "note": "recorder CPU includes its start-up and idle second; publisher runs in the same 2 cores",
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m scaffold_agents.record.load", description=__doc__.splitlines()[0])
    add_arguments(parser)
    print(json.dumps(run(parser.parse_args(argv))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
