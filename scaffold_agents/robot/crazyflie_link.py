"""The robot's radio: one Crazyflie over cflib, real (``radio://``) or simulated (``udp://``).

The robot process talks to its drone only through :class:`CrazyflieLink`, so the
same code flies a real Crazyflie and the simulated lab's. What it adds over raw
cflib: a bounded connect (cflib's own ``open_link`` can block forever over UDP
when no reply comes), link-health tracking from a log block (battery, supervisor
state) so a dead link is noticed within ``lost_after_s``, the one place where
the commander calls are made, and a writable TOC cache (:func:`prepare_toc_cache`):
cflib names its cache files after the TOCs' CRCs, so every connect after the first
skips the TOC download (seconds on a real radio); ``connect_s`` says how long the
last connect took.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scaffold_agents.errors import UserError

log = logging.getLogger("scaffold.link")

# Supervisor bits (cflib.crazyflie.supervisor)
BIT_IS_ARMED = 1
BIT_CAN_FLY = 3
BIT_IS_FLYING = 4
BIT_IS_TUMBLED = 5
BIT_IS_LOCKED = 6

_LOG_PERIOD_MS = 100


class LinkError(RuntimeError):
    """The Crazyflie could not be reached or the link was lost."""


class TocCacheError(UserError):
    """The TOC cache directory cannot be created or written."""


def default_toc_cache_dir() -> Path:
    """Where cflib's TOC cache lives unless told otherwise.

    ``$SCAFFOLD_CACHE_DIR/cflib-toc`` (the root every scaffold cache honours, which
    the tests point at a temporary directory), else
    ``$XDG_CACHE_HOME/scaffold-agents/cflib-toc``, else
    ``~/.cache/scaffold-agents/cflib-toc``.
    """
    root = os.environ.get("SCAFFOLD_CACHE_DIR")
    if root:
        return Path(root) / "cflib-toc"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"  # XDG: relative paths are invalid
    return base / "scaffold-agents" / "cflib-toc"


def prepare_toc_cache(directory: str | os.PathLike) -> str:
    """Create ``directory`` if missing and prove it writable; return it as cflib wants it (a str).

    cflib only warns when it cannot save the cache (and then downloads every TOC at
    every connect), so the check is made here, before any connect: a file is created
    and removed, which also catches what ``os.access`` misses (read-only mounts, root).
    """
    path = Path(directory).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise TocCacheError(f"TOC cache directory {path} is not a writable directory ({reason})") from None
    return str(path)


@dataclass
class LinkHealth:
    connected: bool
    battery_v: float
    link_quality: float  # fraction of expected log packets seen over the last second
    supervisor_bits: int
    last_packet_age_s: float
    connect_s: float = 0.0  # the last connect, open to parameters downloaded (0: never connected)
    estimate_z: float | None = None  # the onboard estimate's height from the last log (None: stale)

    @property
    def locked(self) -> bool:
        return bool(self.supervisor_bits >> BIT_IS_LOCKED & 1)


class CrazyflieLink:
    """One cflib connection. Thread-safe for the calls the robot makes."""

    def __init__(self, uri: str, *, connect_timeout_s: float = 10.0, lost_after_s: float = 2.0,
                 cache_dir: str | None = None) -> None:
        """``cache_dir``: cflib's read-write TOC cache (see :func:`prepare_toc_cache`); None: no cache."""
        self.uri = uri
        self.connect_timeout_s = connect_timeout_s
        self.lost_after_s = lost_after_s
        self._cache_dir = cache_dir
        self._cf: Any = None  # a cflib Crazyflie once connected (cflib is untyped)
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._failed: str | None = None
        self._lost: str | None = None
        self._log_times: deque[float] = deque(maxlen=64)
        self._health_lock = threading.Lock()  # cflib's log thread appends while the loops read
        self._last_packet = 0.0
        self._battery_v = 0.0
        self._supervisor_bits = 0
        self._estimate_z: float | None = None
        self._estimate_at = 0.0
        self._log_config = None
        self.connect_s = 0.0

    # -- connection -------------------------------------------------------------
    def connect(self) -> None:
        """Open the link and wait until parameters are downloaded; raise LinkError on failure."""
        import cflib.crtp
        from cflib.crazyflie import Crazyflie

        cflib.crtp.init_drivers()
        self._connected.clear()
        self._failed = None
        self._lost = None
        cf = Crazyflie(rw_cache=self._cache_dir) if self._cache_dir else Crazyflie()
        cf.fully_connected.add_callback(lambda uri: self._connected.set())
        cf.connection_failed.add_callback(self._on_failed)
        cf.connection_lost.add_callback(self._on_lost)
        cf.packet_received.add_callback(self._on_packet)
        self._cf = cf
        started = time.monotonic()
        opener = threading.Thread(target=cf.open_link, args=(self.uri,), daemon=True, name="cflib-open")
        opener.start()
        deadline = time.monotonic() + self.connect_timeout_s
        while not self._connected.wait(0.05):
            if self._failed is not None or time.monotonic() > deadline:
                reason = self._failed or f"no answer within {self.connect_timeout_s:.1f} s"
                self._close_quietly()
                raise LinkError(f"cannot connect to {self.uri}: {reason}")
        # fully_connected fires once the TOCs and every parameter value are in.
        self.connect_s = time.monotonic() - started
        self._start_logging()
        log.info("connected to %s in %.2f s (TOC cache: %s)", self.uri, self.connect_s, self._cache_dir or "off")

    def _start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig

        config = LogConfig(name="scaffold_health", period_in_ms=_LOG_PERIOD_MS)
        config.add_variable("pm.vbat", "float")
        config.add_variable("supervisor.info", "uint16_t")
        config.add_variable("stateEstimate.z", "float")  # a blind descent's touchdown (robot/blind_descent.py)
        config.data_received_cb.add_callback(self._on_log)
        self._cf.log.add_config(config)
        config.start()
        self._log_config = config

    def _on_failed(self, uri: str, message: str) -> None:
        self._failed = str(message).splitlines()[0] if message else "connection failed"

    def _on_lost(self, uri: str, message: str) -> None:
        self._lost = str(message).splitlines()[0] if message else "connection lost"

    def _on_packet(self, packet) -> None:
        self._last_packet = time.monotonic()

    def _on_log(self, timestamp, data, config) -> None:
        now = time.monotonic()
        with self._health_lock:
            self._log_times.append(now)
        self._battery_v = float(data.get("pm.vbat", self._battery_v))
        self._supervisor_bits = int(data.get("supervisor.info", self._supervisor_bits))
        if "stateEstimate.z" in data:
            self._estimate_z, self._estimate_at = float(data["stateEstimate.z"]), now

    def health(self) -> LinkHealth:
        now = time.monotonic()
        with self._health_lock:
            recent = sum(1 for t in self._log_times if now - t <= 1.0)
        expected = 1000.0 / _LOG_PERIOD_MS
        age = now - self._last_packet if self._last_packet else float("inf")
        connected = self._cf is not None and self._connected.is_set() and self._lost is None and age < self.lost_after_s
        estimate_fresh = now - self._estimate_at <= 3 * _LOG_PERIOD_MS / 1000.0
        return LinkHealth(connected, self._battery_v, min(1.0, recent / expected), self._supervisor_bits, age,
                          self.connect_s, self._estimate_z if estimate_fresh else None)

    @property
    def lost_reason(self) -> str | None:
        if self._lost:
            return self._lost
        health = self.health()
        if self._cf is not None and self._connected.is_set() and health.last_packet_age_s >= self.lost_after_s:
            return f"no packet for {health.last_packet_age_s:.2f} s"
        return None

    def close(self) -> None:
        self._close_quietly()

    def _close_quietly(self) -> None:
        cf, self._cf = self._cf, None
        self._connected.clear()
        if cf is None:
            return
        try:
            if self._log_config is not None:
                self._log_config.stop()
        except Exception:
            pass
        self._log_config = None
        try:
            cf.close_link()
        except Exception as exc:
            log.debug("close_link: %s", exc)

    # -- commands (fire and forget; a dead link drops them) ----------------------
    def _send(self, fn_name: str, *args) -> bool:
        with self._lock:
            cf = self._cf
            if cf is None or not self._connected.is_set():
                return False
            try:
                target, _, method = fn_name.partition(".")
                getattr(getattr(cf, target), method)(*args)
                return True
            except Exception as exc:  # a dying link raises from its driver
                self._lost = self._lost or f"send failed: {exc}"
                return False

    def configure_for_mocap(self) -> None:
        """The settings Bitcraze's mocap examples use: Kalman estimator fed by extpose, reset at start."""
        for name, value in (("stabilizer.estimator", "2"), ("locSrv.extQuatStdDev", "0.06")):
            try:
                self._cf.param.set_value(name, value)
            except Exception as exc:  # the parameter may not exist on every firmware
                log.warning("cannot set %s: %s", name, exc)
        try:
            self._cf.param.set_value("kalman.resetEstimation", "1")
            self._cf.param.set_value("kalman.resetEstimation", "0")
        except Exception as exc:
            log.warning("cannot reset the estimator: %s", exc)

    def arm(self, do_arm: bool = True) -> bool:
        return self._send("supervisor.send_arming_request", do_arm)

    def send_setpoint(self, roll_deg: float, pitch_deg: float, yawrate_dps: float, thrust_pwm: int) -> bool:
        return self._send("commander.send_setpoint", roll_deg, pitch_deg, yawrate_dps, int(thrust_pwm))

    def send_position_setpoint(self, x: float, y: float, z: float, yaw_deg: float) -> bool:
        """The firmware's own position controller, on its onboard estimate (used without mocap)."""
        return self._send("commander.send_position_setpoint", x, y, z, yaw_deg)

    def send_extpose(self, position, quaternion_xyzw) -> bool:
        x, y, z = position
        qx, qy, qz, qw = quaternion_xyzw
        return self._send("extpos.send_extpose", x, y, z, qx, qy, qz, qw)

    def send_stop(self) -> bool:
        """Motors off (a null setpoint); the drone falls if airborne."""
        return self._send("commander.send_stop_setpoint")

    def emergency_stop(self) -> bool:
        """Latching motor cut in the firmware's supervisor."""
        return self._send("supervisor.send_emergency_stop")
