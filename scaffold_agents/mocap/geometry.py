"""From the motion-capture system's frame to the fleet's world frame.

The fleet's world frame is metres, z up, with the arena box of the fleet file
in it. A mocap system has its own origin and axes (set when the lab calibrates
and sets the ground plane), so the bridge applies one rigid transform

    p_world = R p_mocap + o,        q_world = q_R * q_mocap (* q_up^-1 for a y-up system)

with R = R_z(yaw) R_up. ``R_up`` is the identity for z-up systems (Vicon,
Qualisys, NOKOV and OptiTrack Motive set to stream "Up Axis: Z") and
R_x(+90 deg) for a y-up stream (Motive's default): (x, y, z)_yup ->
(x, -z, y)_zup. A y-up system also defines each rigid body's own axes y-up,
so for it the body axes are converted too (the conjugation by q_up);
``yaw`` and ``origin`` only move the world frame, never a body's axes.

Quaternions here are (w, x, y, z) in, (x, y, z, w) out (the wire's order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def quat_multiply(a: tuple[float, float, float, float],
                  b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """The rotation matrix of a unit (w, x, y, z) quaternion."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class FrameTransform:
    """The rigid transform from the mocap frame to the fleet's world frame."""

    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    up: str = "z"  # "z" or "y": the mocap system's vertical axis

    def __post_init__(self) -> None:
        if self.up not in ("z", "y"):
            raise ValueError("up must be 'z' or 'y'")
        if not all(math.isfinite(v) for v in (*self.origin, self.yaw_rad)):
            raise ValueError("origin and yaw must be finite")
        half = self.yaw_rad / 2
        q_yaw = (math.cos(half), 0.0, 0.0, math.sin(half))
        q_up = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0) if self.up == "y" else (1.0, 0.0, 0.0, 0.0)
        q_rot = quat_multiply(q_yaw, q_up)
        object.__setattr__(self, "_q_rot", q_rot)
        object.__setattr__(self, "_q_up_inv", (q_up[0], -q_up[1], -q_up[2], -q_up[3]))
        object.__setattr__(self, "_matrix", quat_to_matrix(q_rot))
        object.__setattr__(self, "_rows", tuple(tuple(row) for row in self._matrix.tolist()))  # type: ignore[attr-defined]

    @property
    def identity(self) -> bool:
        return self.up == "z" and self.yaw_rad == 0.0 and self.origin == (0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return self._matrix  # type: ignore[attr-defined]

    def position(self, p: tuple[float, float, float]) -> tuple[float, float, float]:
        if self.identity:
            return p
        (a, b, c), (d, e, f), (g, h, i) = self._rows  # type: ignore[attr-defined]
        x, y, z = p
        ox, oy, oz = self.origin
        return (a * x + b * y + c * z + ox, d * x + e * y + f * z + oy, g * x + h * y + i * z + oz)

    def orientation(self, q_wxyz: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """Unit (x, y, z, w) in the world frame from a (w, x, y, z) mocap quaternion of any norm > 0."""
        w, x, y, z = q_wxyz
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        q = (w / norm, x / norm, y / norm, z / norm)
        if not self.identity:
            q = quat_multiply(self._q_rot, q)  # type: ignore[attr-defined]
            if self.up == "y":
                q = quat_multiply(q, self._q_up_inv)  # type: ignore[attr-defined]
        return (q[1], q[2], q[3], q[0])
