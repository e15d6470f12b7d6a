"""The fleet file: one TOML file describes a whole fleet (docs/design.md sections 2-4).

Everything a process needs to know about the fleet comes from here, validated
once, so a bad file fails at start-up with one clear line naming the field:

    fleet file deploy/pair.toml: robots[1].goal: must be inside the arena [0, 0, 0]..[10, 8, 3]

Units are SI and in the field names (``_m``, ``_s``, ``_mps``, ``_hz``).
Positions are world-frame metres, z up. Times on the wire are Unix seconds.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Literal
from urllib.parse import urlparse

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from scaffold_agents.errors import UserError

Identifier = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")]
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class ConfigError(UserError):
    """The fleet file is unreadable or invalid."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Box(_Strict):
    """An axis-aligned box, ``min`` <= ``max`` per axis."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        if any(lo >= hi for lo, hi in zip(self.min, self.max)):
            raise ValueError(f"min {list(self.min)} must be below max {list(self.max)} on every axis")
        return self

    def contains(self, point: tuple[float, ...], margin: float = 0.0) -> bool:
        """True if ``point`` (2D or 3D) is inside the box grown by ``margin``."""
        return all(lo - margin <= p <= hi + margin for p, lo, hi in zip(point, self.min, self.max))


class Obstacle(Box):
    name: Identifier


class RobotType(_Strict):
    """Physical and FaSTrack parameters shared by robots of one type.

    The near-hover quadcopter: vx' = g tan(pitch), vy' = -g tan(roll),
    vz' = T - g, with |pitch|, |roll| <= max_tilt_rad and T in
    [thrust_min_mps2, thrust_max_mps2]; bounded disturbance d_v on velocity and
    d_a on acceleration. The planner is a 3D point with |w_i| <= planner_speed_mps.
    """

    mass_kg: PositiveFloat = 0.032
    planner_speed_mps: PositiveFloat = 0.25
    max_tilt_rad: Annotated[float, Field(gt=0, lt=math.pi / 4)] = 0.2
    thrust_min_mps2: PositiveFloat = 7.81
    thrust_max_mps2: PositiveFloat = 11.81
    disturbance_velocity_mps: NonNegativeFloat = 0.05
    disturbance_accel_mps2: NonNegativeFloat = 0.1
    attitude_time_constant_s: NonNegativeFloat = 0.02
    # Legacy RPYT thrust units per newton of total thrust (Mellinger's map).
    pwm_per_newton: PositiveFloat = 132000.0
    pwm_max: Annotated[int, Field(gt=1000, le=65535)] = 60000
    control_rate_hz: Annotated[float, Field(ge=20, le=1000)] = 100.0
    # Age of the pose the controller acts on (mocap + transport), worst case.
    pose_latency_s: NonNegativeFloat = 0.01
    # Extra margin added to the computed bound, per axis.
    teb_margin_m: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _thrust(self) -> "RobotType":
        g = 9.81
        if not self.thrust_min_mps2 < g < self.thrust_max_mps2:
            raise ValueError(f"thrust range [{self.thrust_min_mps2}, {self.thrust_max_mps2}] m/s^2 "
                             f"must contain g = {g}")
        a_xy = g * math.tan(self.max_tilt_rad)
        a_z = min(self.thrust_max_mps2 - g, g - self.thrust_min_mps2)
        if min(a_xy, a_z) <= self.disturbance_accel_mps2:
            raise ValueError(
                f"control authority ({min(a_xy, a_z):.3f} m/s^2) must exceed the acceleration disturbance "
                f"({self.disturbance_accel_mps2} m/s^2), or no tracking error bound exists"
            )
        max_thrust_n = self.pwm_max / self.pwm_per_newton
        if max_thrust_n / self.mass_kg < self.thrust_max_mps2:
            raise ValueError(
                f"pwm_max / pwm_per_newton / mass_kg = {max_thrust_n / self.mass_kg:.2f} m/s^2 "
                f"cannot reach thrust_max_mps2 = {self.thrust_max_mps2}"
            )
        return self


class Robot(_Strict):
    id: Identifier
    priority: Annotated[int, Field(ge=0)]
    type: Identifier = "crazyflie"
    uri: str
    start: Vec3
    goal: Vec3
    body_radius_m: PositiveFloat = 0.1

    @field_validator("uri")
    @classmethod
    def _uri(cls, uri: str) -> str:
        parsed = urlparse(uri)
        if parsed.scheme == "udp":
            if not parsed.hostname or parsed.port is None:
                raise ValueError(f"{uri!r}: a simulated Crazyflie URI looks like udp://127.0.0.1:19850")
        elif parsed.scheme == "radio":
            if not parsed.netloc:
                raise ValueError(f"{uri!r}: a radio URI looks like radio://0/80/2M/E7E7E7E7E1")
        elif parsed.scheme not in ("usb", "serial"):
            raise ValueError(f"{uri!r}: the URI scheme must be udp, radio, usb or serial")
        return uri

    @property
    def simulated(self) -> bool:
        return self.uri.startswith("udp://")

    @property
    def udp_port(self) -> int | None:
        return urlparse(self.uri).port if self.simulated else None


class Human(_Strict):
    """A simulated human: walks from ``start`` through ``goals`` in order.

    ``wait_s[k]`` is how long the person stands at ``goals[k]`` once there
    (people stop at doors, next to a pad, in a corridor); with
    ``after_last_goal = "stop"`` they stand at the last goal for good.
    ``speed_mps`` goes up to a run. ``companion`` names another human this one
    walks beside (a pair): it follows that person's route at their pace.
    """

    id: Identifier
    start: Vec2
    goals: Annotated[list[Vec2], Field(min_length=1)]
    speed_mps: Annotated[float, Field(gt=0, le=3.5)] = 1.2
    radius_m: PositiveFloat = 0.25
    # After the last goal: stay there ("stop") or walk the goals again ("loop").
    after_last_goal: Literal["stop", "loop"] = "stop"
    # Seconds standing at each goal once reached (one per goal); none: walk straight on.
    wait_s: list[NonNegativeFloat] | None = None
    # Walks beside this human (their route, their pace) instead of its own goals.
    companion: Identifier | None = None

    @model_validator(mode="after")
    def _waits(self) -> "Human":
        if self.wait_s is not None and len(self.wait_s) != len(self.goals):
            raise ValueError(f"wait_s has {len(self.wait_s)} values for {len(self.goals)} goals (one per goal)")
        if self.companion == self.id:
            raise ValueError(f"human {self.id!r} cannot be its own companion")
        return self


class Safety(_Strict):
    # A state is unsafe when the human collision probability in its TEB exceeds this.
    p_th: Annotated[float, Field(gt=0, lt=1)] = 0.1
    # Height of a human, as a vertical column from the floor (m).
    human_height_m: PositiveFloat = 2.0
    # Bound on clock skew between machines; added to every age computed.
    clock_skew_bound_s: NonNegativeFloat = 0.0
    # Bound on one-way message delay the protocol is designed for (D).
    delay_bound_s: NonNegativeFloat = 0.4


class Prediction(_Strict):
    grid_resolution_m: Annotated[float, Field(gt=0.02, le=2.0)] = 0.25
    horizon_s: Annotated[float, Field(gt=0, le=10)] = 2.0
    time_step_s: Annotated[float, Field(gt=0.01, le=1.0)] = 0.1
    # Model confidence values; at least 5, near-random to near-rational.
    betas: Annotated[list[PositiveFloat], Field(min_length=5)] = [0.05, 0.3, 1.0, 3.0, 10.0]
    # Candidate goals (theta) the predictor considers, shared by every human.
    goals: Annotated[list[Vec2], Field(min_length=1)] | None = None
    # Walking speed the model assumes (m/s).
    human_speed_mps: PositiveFloat = 1.4
    # Hidden-Markov mixing per second: how fast beliefs can move to another (beta, theta).
    mixing_per_s: Probability = 0.1

    @model_validator(mode="after")
    def _steps(self) -> "Prediction":
        steps = self.horizon_s / self.time_step_s
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"horizon_s ({self.horizon_s}) must be a whole number of time_step_s ({self.time_step_s})")
        return self


class Planner(_Strict):
    resolution_m: Annotated[float, Field(gt=0.05, le=2.0)] = 0.5
    flight_height_m: PositiveFloat = 1.0
    # Altitude levels the search may use, centred on flight_height_m (1 = planar).
    z_levels: Annotated[int, Field(ge=1, le=9)] = 1
    # How far ahead a plan may reach in time (s).
    max_plan_duration_s: Annotated[float, Field(gt=1, le=600)] = 180.0
    # Distance to goal that counts as arrived (m).
    goal_tolerance_m: PositiveFloat = 0.15
    # No progress toward the goal for this long: wait at a place out of people's way (s).
    stuck_wait_after_s: Annotated[float, Field(gt=0, le=600)] = 10.0
    # A person blocks the pad this long: land on the nearest free spot within landing_radius_m.
    pad_blocked_land_after_s: Annotated[float, Field(gt=0, le=3600)] = 15.0
    landing_radius_m: NonNegativeFloat = 1.5


class Timing(_Strict):
    tracking_rate_hz: Annotated[float, Field(ge=50, le=1000)] = 100.0
    planning_rate_hz: Annotated[float, Field(ge=1, le=100)] = 10.0
    # H_c: every plan is a promise for this long after it was published.
    commit_horizon_s: PositiveFloat = 0.6
    # A peer whose latest plan is older than this is treated as gone.
    peer_timeout_s: PositiveFloat = 1.5
    # Own pose older than this: hold on the onboard estimator; land after mocap_land_after_s.
    mocap_timeout_s: PositiveFloat = 0.15
    mocap_land_after_s: PositiveFloat = 1.0
    takeoff_duration_s: PositiveFloat = 2.5
    land_duration_s: PositiveFloat = 2.5
    # Give up on the mission after this long (s).
    mission_timeout_s: PositiveFloat = 300.0

    @model_validator(mode="after")
    def _commit(self) -> "Timing":
        if self.commit_horizon_s <= 1.0 / self.planning_rate_hz:
            raise ValueError(
                f"commit_horizon_s ({self.commit_horizon_s}) must exceed the replanning period "
                f"({1.0 / self.planning_rate_hz:.3f} s)"
            )
        return self


class Tls(_Strict):
    """Mutual TLS on every link, and the router's access control (docs/deploy.md, "Security").

    Every process shows its own certificate, signed by the fleet's CA, whose
    common name says who it is (``robot-cf1``, ``lab``, ``operator-alice``, ...;
    ``scaffold keys init`` makes them all), and checks everyone else's.
    """

    # Directory with ca.crt and <identity>.crt / <identity>.key; a relative path is
    # taken from the working directory. SCAFFOLD_KEYS_DIR overrides it.
    keys_dir: Annotated[str, Field(min_length=1)]
    # Operator names: certificates operator-<name>, the only ones allowed to publish commands.
    operators: Annotated[list[Identifier], Field(min_length=1)] = ["console"]
    # Clients check that the router's certificate names the host they dial.
    verify_name: bool = True
    # The router enforces the access-control rules derived from this fleet file.
    access_control: bool = True

    @field_validator("operators")
    @classmethod
    def _unique(cls, names: list[str]) -> list[str]:
        if len(set(names)) != len(names):
            raise ValueError("an operator is listed twice")
        return names


_LOOPBACK_HOSTS = ("127.", "localhost", "[::1]", "::1")


def _endpoint_host(endpoint: str) -> str:
    address = endpoint.partition("/")[2].split("#", 1)[0].split("?", 1)[0]
    return address.rpartition(":")[0] or address


def is_loopback_endpoint(endpoint: str) -> bool:
    """True if ``endpoint`` (proto/host:port) only reaches this machine."""
    proto = endpoint.partition("/")[0]
    return proto == "unixsock-stream" or _endpoint_host(endpoint).startswith(_LOOPBACK_HOSTS)


class Zenoh(_Strict):
    mode: Literal["peer", "client", "router"] = "peer"
    # Endpoints every process connects to, e.g. "tcp/127.0.0.1:7447".
    connect: list[str] = []
    # Endpoints a process listens on (processes of one fleet on one host need distinct ones).
    listen: list[str] = []
    multicast_scouting: bool = False
    gossip: bool = False
    lease_ms: Annotated[int, Field(ge=200, le=60000)] = 1000
    shared_memory: bool = False
    # Start a router for the fleet at this endpoint when launching locally.
    router: str | None = None
    # Mutual TLS and access control; without it, links are plain TCP.
    tls: Tls | None = None
    # Plain TCP beyond this machine (or multicast scouting) needs this said out loud;
    # every process then warns that anyone on the network can publish to the fleet.
    insecure: bool = False

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, endpoints: list[str]) -> list[str]:
        for endpoint in endpoints:
            proto, sep, rest = endpoint.partition("/")
            if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream") or not rest:
                raise ValueError(f"{endpoint!r} is not a zenoh endpoint like tcp/127.0.0.1:7447")
        return endpoints

    @property
    def endpoints(self) -> list[str]:
        return [*self.connect, *self.listen, *([self.router] if self.router else [])]

    @model_validator(mode="after")
    def _security(self) -> "Zenoh":
        if self.tls is not None:
            if self.insecure:
                raise ValueError("insecure = true and a [zenoh.tls] table contradict each other: choose one")
            plain = [e for e in self.endpoints if not e.startswith("tls/")]
            if plain:
                raise ValueError(f"with [zenoh.tls] every endpoint must be tls/HOST:PORT, not {', '.join(plain)}")
            if self.mode != "client":
                raise ValueError(f"with [zenoh.tls] every process is a client of the router (mode = \"client\"), "
                                 f"not {self.mode!r}: access control is enforced by the router, and a peer-to-peer "
                                 f"link would go around it")
        elif not self.insecure:
            exposed = [e for e in self.endpoints if not is_loopback_endpoint(e)]
            if exposed or self.multicast_scouting:
                what = ", ".join(exposed) if exposed else "multicast scouting"
                raise ValueError(f"plain TCP beyond this machine ({what}) lets anyone on the network publish "
                                 f"an e-stop or a fake pose: add a [zenoh.tls] table (scaffold keys init) or, "
                                 f"to accept that, insecure = true")
        return self


class Occlusion(_Strict):
    """The simulated mocap loses ``body`` for ``duration_s`` from ``start_s`` after the lab starts."""

    body: Identifier
    start_s: NonNegativeFloat
    duration_s: PositiveFloat


class Mocap(_Strict):
    rate_hz: Annotated[float, Field(gt=1, le=1000)] = 100.0
    noise_m: NonNegativeFloat = 0.001
    latency_s: NonNegativeFloat = 0.004
    dropout_probability: Annotated[float, Field(ge=0, lt=1)] = 0.0
    occlusions: list[Occlusion] = []


class Sim(_Strict):
    seed: int = 0
    # Wind gusts are scaled to this fraction of the robot type's disturbance bounds
    # (> 1 breaks the FaSTrack model on purpose).
    disturbance_scale: NonNegativeFloat = 1.0
    gust_period_s: PositiveFloat = 1.5
    physics_rate_hz: Annotated[float, Field(ge=100, le=2000)] = 500.0
    battery_drain_per_s: NonNegativeFloat = 0.0005
    # Ground truth publication rate on truth/** (Hz).
    truth_rate_hz: Annotated[float, Field(gt=0, le=500)] = 50.0
    # A UDP port on 127.0.0.1 where the lab takes fault-injection orders (hide a body from the
    # mocap, lose CRTP packets; runtime/control.py, sim/control.py). None: no such port.
    control_port: Annotated[int, Field(ge=1, le=65535)] | None = None


class LinkDelay(_Strict):
    """Artificial network impairment on one robot's Zenoh link."""

    robot: Identifier
    delay_ms: NonNegativeFloat = 0.0
    jitter_ms: NonNegativeFloat = 0.0
    loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    # A UDP port on 127.0.0.1 where the delay proxy takes orders to change this link's delay
    # for a while (runtime/control.py); the robot is then put behind the proxy even at 0 ms.
    control_port: Annotated[int, Field(ge=1, le=65535)] | None = None


class Fleet(_Strict):
    name: Identifier = "lab"
    arena: Box
    obstacles: list[Obstacle] = []
    robot_types: dict[Identifier, RobotType] = {"crazyflie": RobotType()}
    robots: Annotated[list[Robot], Field(min_length=1)]
    humans: list[Human] = []
    safety: Safety = Safety()
    prediction: Prediction = Prediction()
    planner: Planner = Planner()
    timing: Timing = Timing()
    zenoh: Zenoh = Zenoh()
    mocap: Mocap = Mocap()
    sim: Sim = Sim()
    links: list[LinkDelay] = []

    @model_validator(mode="after")
    def _consistent(self) -> "Fleet":
        def unique(values: list, what: str) -> None:
            seen: set = set()
            for value in values:
                if value in seen:
                    raise ValueError(f"{what} {value!r} appears twice")
                seen.add(value)

        unique([r.id for r in self.robots] + [h.id for h in self.humans], "id")
        for robot in self.robots:
            if robot.id == "all":
                raise ValueError('"all" is reserved for commands to every robot; it cannot be a robot id')
        unique([r.priority for r in self.robots], "robot priority")
        unique([r.uri for r in self.robots], "robot uri")
        unique([o.name for o in self.obstacles], "obstacle name")
        for i, robot in enumerate(self.robots):
            if robot.type not in self.robot_types:
                raise ValueError(f"robots[{i}].type: {robot.type!r} is not in robot_types "
                                 f"({', '.join(self.robot_types)})")
            for field in ("start", "goal"):
                point = getattr(robot, field)
                self._check_free(point, f"robots[{i}].{field}", robot.body_radius_m)
        for i, human in enumerate(self.humans):
            for j, point in enumerate([human.start, *human.goals]):
                where = f"humans[{i}].start" if j == 0 else f"humans[{i}].goals[{j - 1}]"
                self._check_free(point, where, human.radius_m)
        for j, goal in enumerate(self.prediction.goals or []):
            if not self.arena.contains(goal):
                raise ValueError(f"prediction.goals[{j}]: {list(goal)} must be inside the arena")
        self._check_references()
        return self

    def _check_references(self) -> None:
        """Every id one entry names (a companion, an occluded body, a delayed link) is one of this fleet's."""
        human_ids = {h.id for h in self.humans}
        for i, human in enumerate(self.humans):
            if human.companion is None:
                continue
            if human.companion not in human_ids:
                raise ValueError(f"humans[{i}].companion: {human.companion!r} is not a human of this fleet")
            if next(h for h in self.humans if h.id == human.companion).companion is not None:
                raise ValueError(f"humans[{i}].companion: {human.companion!r} walks beside someone itself (pairs only)")
        robot_ids = {r.id for r in self.robots}
        body_ids = robot_ids | {h.id for h in self.humans}
        for i, occlusion in enumerate(self.mocap.occlusions):
            if occlusion.body not in body_ids:
                raise ValueError(f"mocap.occlusions[{i}].body: {occlusion.body!r} "
                                 "is not a robot or human of this fleet")
        for i, link in enumerate(self.links):
            if link.robot not in robot_ids:
                raise ValueError(f"links[{i}].robot: {link.robot!r} is not a robot of this fleet")

    def _check_free(self, point: tuple[float, ...], where: str, radius: float) -> None:
        lo, hi = self.arena.min, self.arena.max
        if not self.arena.contains(point):
            raise ValueError(f"{where}: {list(point)} must be inside the arena {list(lo)}..{list(hi)}")
        for obstacle in self.obstacles:
            if obstacle.contains(point[:2], margin=radius) and (len(point) == 2 or obstacle.contains(point, radius)):
                raise ValueError(f"{where}: {list(point)} is inside obstacle {obstacle.name!r}")

    # Convenience lookups used across processes.
    def robot(self, robot_id: str) -> Robot:
        for robot in self.robots:
            if robot.id == robot_id:
                return robot
        raise ConfigError(f"no robot {robot_id!r} in this fleet (robots: {', '.join(r.id for r in self.robots)})")

    def robot_type(self, robot_id: str) -> RobotType:
        return self.robot_types[self.robot(robot_id).type]

    def candidate_goals(self) -> list[Vec2]:
        """The predictor's goal set: configured, else every simulated human's goals."""
        if self.prediction.goals:
            return list(self.prediction.goals)
        goals: list[Vec2] = []
        for human in self.humans:
            for goal in human.goals:
                if goal not in goals:
                    goals.append(goal)
        if not goals:
            (x0, y0, _), (x1, y1, _) = self.arena.min, self.arena.max
            goals = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
        return goals


def _format_location(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _format_validation_error(exc: ValidationError) -> str:
    lines = []
    for error in exc.errors(include_url=False):
        loc = _format_location(tuple(p for p in error["loc"] if p not in ("function-after",)))
        message = error["msg"].removeprefix("Value error, ")
        if error["type"] == "extra_forbidden":
            message = "unknown field (check its spelling)"
        elif error["type"] == "missing":
            message = "required field is missing"
        lines.append(f"{loc}: {message}" if loc else message)
    return "; ".join(lines)


def parse_fleet(text: str, source: str = "<string>") -> Fleet:
    """Parse and validate a fleet file's text; raise ConfigError with one clear message."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"fleet file {source}: not valid TOML: {exc}") from None
    try:
        return Fleet.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"fleet file {source}: {_format_validation_error(exc)}") from None


def load_fleet(path: str | Path) -> Fleet:
    """Load and validate a fleet file from disk."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"fleet file {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"fleet file {path}: cannot read it: {exc}") from None
    return parse_fleet(text, str(path))
