"""The motion-capture systems the ``motioncapture`` package can talk to, and how to reach each.

``motioncapture.connect(type, options)`` takes string options; which ones a
backend reads is fixed in libmotioncapture's ``MotionCapture::connect``. The
wheel on PyPI (1.1, the one installed here) is built with vicon, optitrack,
qualisys, vrpn and mock; optitrack_closed_source, nokov, fzmotion and
motionanalysis need a build of libmotioncapture with those SDKs enabled
(``-DLIBMOTIONCAPTURE_ENABLE_<SYSTEM>=ON``), and without one ``connect``
fails with "Unknown motion capture type!", reported here as a clear error.

None of the backends hands the frame's own timestamp to Python (the 1.1
binding exposes only ``waitForNextFrame()`` and ``rigidBodies``), so every
system is stamped the same way: the wall time at which ``waitForNextFrame()``
returned, minus the declared latency (docs/deploy.md, "Motion capture").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from scaffold_agents.errors import UserError
from scaffold_agents.runtime.config import Fleet


class Backend(Protocol):
    """What the bridge needs from a connected system (motioncapture.MotionCapture has it)."""

    def waitForNextFrame(self) -> None: ...  # noqa: N802 - the package's name

    @property
    def rigidBodies(self) -> dict[str, Any]: ...  # noqa: N802


@dataclass(frozen=True)
class System:
    name: str
    description: str
    # Options the backend reads besides "hostname" (name -> what it is, default).
    options: dict[str, str]
    needs_host: bool = True
    # connect() returns one process-wide instance: never open a second one in the same process.
    singleton: bool = False
    # A connection whose library call is still blocked must end before a new one opens.
    exclusive: bool = False
    # connect() retries by itself until the server answers: never abandon it for taking long.
    connect_retries: bool = False
    # Abandoned calls tolerated before exiting for a restart (1: a stuck call spins a core).
    max_stuck_calls: int = 4


SYSTEMS: dict[str, System] = {s.name: s for s in (
    # libmotioncapture's Vicon backend loops on Connect() until the server answers, and its
    # waitForNextFrame() loops on GetFrame() without sleeping: a lost server makes it spin.
    System("vicon", "Vicon DataStream SDK (Tracker, Nexus, Shogun); port 801",
           {"enable_objects": "stream rigid bodies (default true)"}, connect_retries=True, max_stuck_calls=1),
    System("optitrack", "OptiTrack Motive over NatNet, open-source depacketizer; multicast or unicast",
           {"interface_ip": "local address to receive on (default 0.0.0.0)",
            "port_command": "NatNet command port (default 1510)"}),
    System("optitrack_closed_source", "OptiTrack Motive through NaturalPoint's NatNet SDK library",
           {"port_command": "NatNet command port (default 1510)"}),
    System("qualisys", "Qualisys Track Manager real-time protocol",
           {"port": "QTM RT port (default 22222)", "enable_objects": "stream 6DOF bodies (default true)"}),
    System("vrpn", "any VRPN tracker server (host or host:port, default port 3883)", {},
           exclusive=True),
    System("nokov", "NOKOV XINGYING through the SeekerSDK",
           {"enableFrequency": "resample on the client (default false)",
            "updateFrequency": "client rate in Hz when resampling (default 100)"}),
    System("fzmotion", "FZMotion (Fuzhou Zhongke) over UDP",
           {"local_IP": "local address (default 0.0.0.0)", "local_port": "local port (default 9762)",
            "remote_port": "server port (default 9761)"}, singleton=True),
    System("motionanalysis", "Motion Analysis Cortex SDK", {}),
    System("mock", "the package's own mock: static bodies at a fixed rate (no lab needed)",
           {"rigid_bodies": "name(x,y,z,qw,qx,qy,qz);... (default: every robot and human at its start)",
            "frequency": "frames per second, an integer (default: the fleet's [mocap] rate_hz)"},
           needs_host=False),
)}


class BackendUnavailable(UserError):
    """The installed motioncapture package cannot talk to this system at all (retrying is pointless)."""


def parse_options(specs: list[str]) -> dict[str, str]:
    """``--option KEY=VALUE`` (repeatable) into the backend's string options."""
    options: dict[str, str] = {}
    for spec in specs:
        key, sep, value = spec.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--option {spec!r}: expected KEY=VALUE, e.g. --option port_command=1510")
        options[key.strip()] = value.strip()
    return options


def mock_rigid_bodies(fleet: Fleet) -> str:
    """Every robot at its start and every human at its start on the floor (z = 0), level."""
    entries = [f"{r.id}({r.start[0]!r},{r.start[1]!r},{r.start[2]!r},1,0,0,0)" for r in fleet.robots]
    entries += [f"{h.id}({h.start[0]!r},{h.start[1]!r},0.0,1,0,0,0)" for h in fleet.humans]
    return ";".join(entries)


def backend_options(system: str, host: str | None, fleet: Fleet, extra: dict[str, str],
                    rate_hz: float) -> dict[str, str]:
    """The option map for ``motioncapture.connect``; raises UserError for bad combinations."""
    info = SYSTEMS.get(system)
    if info is None:
        raise UserError(f"--system {system!r}: choose one of {', '.join(SYSTEMS)}")
    if info.needs_host and not host:
        raise UserError(f"--system {system} needs --host (the mocap server's address)")
    unknown = sorted(set(extra) - set(info.options) - {"hostname"})
    if unknown:
        known = ", ".join(info.options) or "none besides hostname"
        raise UserError(f"--option {unknown[0]}: {system} does not read it (its options: {known})")
    for key in ("port", "port_command", "local_port", "remote_port", "updateFrequency", "frequency"):
        if key in extra and not (extra[key].isdigit() and 0 < int(extra[key]) < 65536):
            raise UserError(f"--option {key}={extra[key]!r}: must be a whole number in 1..65535")
    options: dict[str, str] = {}
    if host:
        options["hostname"] = host
    if system == "mock":
        options["rigid_bodies"] = mock_rigid_bodies(fleet)
        options["frequency"] = str(max(1, round(rate_hz)))
    options.update(extra)
    return options


def connect(system: str, options: dict[str, str]) -> Backend:
    """Open a connection through the motioncapture package (may block while the server is away)."""
    import motioncapture  # the native module: imported only when a bridge really connects

    try:
        return motioncapture.connect(system, options)
    except RuntimeError as exc:
        if "Unknown motion capture type" in str(exc):
            raise BackendUnavailable(
                f"the installed motioncapture package ({getattr(motioncapture, '__version__', '?')}) was built "
                f"without the {system!r} backend: build libmotioncapture with "
                f"-DLIBMOTIONCAPTURE_ENABLE_{system.upper()}=ON and its SDK (see docs/deploy.md)"
            ) from None
        raise
    except (ValueError, TypeError) as exc:  # std::invalid_argument from a bad option string
        raise BackendUnavailable(f"{system}: invalid option ({exc})") from None
