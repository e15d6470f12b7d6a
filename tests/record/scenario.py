"""Synthetic runs with known answers, written through the recorder's own LogWriter.

A scenario is a fleet file plus, per robot, a scripted flight (motors on,
take off to 1 m, cruise in a straight line, land), per human a scripted walk,
and the messages a run would carry: Truth at 50 Hz, Plans (replanned every
second), Status at 5 Hz and mocap Poses at 50 Hz. Tests bend the truth away
from the script where they want a contact or a TEB violation, so every
number the report must find is known in advance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scaffold_agents.record.mcap_log import LOG_NAME, LogWriter
from scaffold_agents.runtime import keys, wire

TRUTH_HZ = 50.0
STATUS_HZ = 5.0
T0 = 1_700_000_000.0
CRUISE_Z = 1.0
CLIMB_S = 2.0


def fleet_toml(robots: list[dict], humans: list[dict], obstacles: list[dict] = (), extra: str = "") -> str:
    lines = ['name = "lab"', "[arena]", "min = [0.0, 0.0, 0.0]", "max = [10.0, 8.0, 3.0]"]
    for o in obstacles:
        lines += ["[[obstacles]]", f'name = "{o["name"]}"', f"min = {list(o['min'])}", f"max = {list(o['max'])}"]
    for i, r in enumerate(robots):
        lines += ["[[robots]]", f'id = "{r["id"]}"', f"priority = {i}", f'uri = "udp://127.0.0.1:{19850 + i}"',
                  f"start = {list(r['start'])}", f"goal = {list(r['goal'])}"]
    for h in humans:
        lines += ["[[humans]]", f'id = "{h["id"]}"', f"start = {list(h['start'])}", f"goals = [{list(h['goal'])}]"]
    return "\n".join(lines) + "\n" + extra


@dataclass
class Flight:
    """A robot's scripted flight: motors on at ``t_on``, climb, cruise at ``speed``, land."""

    robot_id: str
    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    t_on: float = 1.0
    speed: float = 1.0
    teb: tuple[float, float, float] = (0.2, 0.2, 0.15)
    radius: float = 0.1

    @property
    def cruise_start(self) -> float:
        return self.t_on + CLIMB_S

    @property
    def cruise_end(self) -> float:
        return self.cruise_start + np.hypot(self.goal[0] - self.start[0], self.goal[1] - self.start[1]) / self.speed

    @property
    def t_off(self) -> float:
        return self.cruise_end + CLIMB_S

    def reference(self, t: np.ndarray) -> np.ndarray:
        """The scripted position at run times ``t`` (s since T0)."""
        t = np.asarray(t, dtype=float)
        s, g = np.array(self.start, float), np.array(self.goal, float)
        out = np.empty((t.size, 3))
        progress = np.clip((t - self.cruise_start) / max(self.cruise_end - self.cruise_start, 1e-9), 0, 1)
        out[:, :2] = s[:2] + progress[:, None] * (g[:2] - s[:2])
        climb = np.clip((t - self.t_on) / CLIMB_S, 0, 1)
        descend = np.clip((t - self.cruise_end) / CLIMB_S, 0, 1)
        out[:, 2] = CRUISE_Z * climb * (1 - descend)
        return out

    def motors_on(self, t: np.ndarray) -> np.ndarray:
        return (t >= self.t_on) & (t < self.t_off)


@dataclass
class Walk:
    human_id: str
    start: tuple[float, float]
    goal: tuple[float, float]
    t_start: float = 0.0
    speed: float = 1.0
    radius: float = 0.25

    def position(self, t: np.ndarray) -> np.ndarray:
        s, g = np.array(self.start), np.array(self.goal)
        length = np.linalg.norm(g - s)
        progress = np.clip((np.asarray(t) - self.t_start) * self.speed / max(length, 1e-9), 0, 1)
        xy = s + progress[:, None] * (g - s)
        return np.column_stack([xy, np.zeros(len(xy))])


@dataclass
class Scenario:
    flights: list[Flight]
    walks: list[Walk]
    duration_s: float
    obstacles: list[dict] = field(default_factory=list)
    # robot id -> function(t, truth_xyz) -> truth_xyz: where the truth leaves the script
    bend: dict = field(default_factory=dict)
    # robot id -> list of (made_at, offset (3,)): extra replans whose reference is shifted
    shifted_plans: dict = field(default_factory=dict)
    plan_ms: float = 20.0
    predict_ms: float = 5.0
    replan_hz: float = 12.0
    age_ms: float = 3.0
    # How late the recorder receives each plan after it was made.
    plan_delay_s: float = 0.002

    def times(self) -> np.ndarray:
        return np.arange(0.0, self.duration_s, 1.0 / TRUTH_HZ)

    def truth_positions(self) -> np.ndarray:
        """(T, R, 3) robot truth positions after bending."""
        t = self.times()
        out = []
        for flight in self.flights:
            xyz = flight.reference(t)
            for before_t, offset in sorted(self.shifted_plans.get(flight.robot_id, [])):
                xyz[t >= before_t] += np.asarray(offset)
            if flight.robot_id in self.bend:
                xyz = self.bend[flight.robot_id](t, xyz)
            out.append(xyz)
        return np.stack(out, axis=1)

    def write(self, run_dir: Path) -> Path:
        run_dir.mkdir(parents=True, exist_ok=True)
        robots = [{"id": f.robot_id, "start": f.start, "goal": f.goal} for f in self.flights]
        humans = [{"id": w.human_id, "start": w.start, "goal": w.goal} for w in self.walks]
        (run_dir / "fleet.toml").write_text(fleet_toml(robots, humans, self.obstacles))
        t = self.times()
        robot_xyz = self.truth_positions()
        human_xyz = np.stack([w.position(t) for w in self.walks], axis=1) if self.walks else np.zeros((t.size, 0, 3))
        events: list[tuple[float, str, wire.Message]] = []
        ids = [f.robot_id for f in self.flights] + [w.human_id for w in self.walks]
        kinds = ["robot"] * len(self.flights) + ["human"] * len(self.walks)
        radii = np.array([f.radius for f in self.flights] + [w.radius for w in self.walks])
        motors = np.stack([f.motors_on(t) for f in self.flights], axis=1)
        for k, tk in enumerate(t.tolist()):
            positions = np.concatenate([robot_xyz[k], human_xyz[k]], axis=0)
            events.append((tk + 0.001, keys.truth("lab"), wire.Truth(
                t=T0 + tk, ids=ids, kinds=kinds, positions=positions, velocities=np.zeros_like(positions),
                radii=radii, motors_on=[bool(v) for v in motors[k]] + [False] * len(self.walks))))
            for h, walk in enumerate(self.walks):
                events.append((tk + 0.004, keys.mocap("lab", walk.human_id), wire.Pose(
                    body=walk.human_id, t=T0 + tk, position=human_xyz[k, h], seq=k)))
        plan_times = np.arange(0.0, self.duration_s + 5.0, 0.1)
        for flight in self.flights:
            reference = flight.reference(plan_times)
            replans = [(float(s), np.zeros(3)) for s in np.arange(0.0, self.duration_s, 1.0)]
            shifts = sorted(self.shifted_plans.get(flight.robot_id, []))
            for made, offset in shifts:
                replans.append((made, np.asarray(offset, float)))
            replans.sort(key=lambda p: p[0])
            for seq, (made, _) in enumerate(replans):
                total = sum((np.asarray(o, float) for m_, o in shifts if m_ <= made), np.zeros(3))
                positions = reference + total[None, :]
                events.append((made + self.plan_delay_s, keys.plan("lab", flight.robot_id), wire.Plan(
                    robot_id=flight.robot_id, priority=0, seq=seq, made_at=T0 + made, committed_until=T0 + made + 0.6,
                    times=T0 + plan_times, positions=positions, velocities=np.zeros_like(positions),
                    teb_m=flight.teb, body_radius_m=flight.radius, speed_limit_mps=flight.speed,
                    goal=flight.goal)))
            for k, ts in enumerate(np.arange(0.0, self.duration_s, 1.0 / STATUS_HZ).tolist()):
                flying = flight.cruise_start <= ts < flight.cruise_end
                mode = "flying" if flying else ("grounded" if ts < flight.t_on else
                                                "taking_off" if ts < flight.cruise_start else
                                                "landing" if ts < flight.t_off else "landed")
                events.append((ts + 0.003, keys.status("lab", flight.robot_id), wire.Status(
                    robot_id=flight.robot_id, t=T0 + ts, mode=mode, position=(0.0, 0.0, 0.0), goal=flight.goal,
                    goal_reached=bool(ts >= flight.cruise_end), plan_ms=self.plan_ms + (k % 5), predict_ms=self.predict_ms,
                    replan_hz=self.replan_hz, message_ages_ms={"mocap": self.age_ms},
                    human_beta={w.human_id: 1.0 + 0.1 * k for w in self.walks})))
        events.sort(key=lambda e: e[0])
        path = run_dir / LOG_NAME
        with LogWriter(path) as writer:
            for received, key, message in events:
                writer.write_message(key, message, T0 + received)
            writer.write_stats(T0 + self.duration_s, received=len(events), written=len(events), dropped=0,
                               rejected={"schema": 2}, cpu_s=0.5)
        return path
