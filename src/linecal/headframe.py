"""The turntable head frame of the data contract against the fit's camera frame.

    a = u_m_angle_rad(lensmodel, intrinsics, u_m_px)   # the ray of u_m off the optical axis
    x_h, z_h = camera_to_head(c_x, c_z, a)             # the offset as the contract states it
    c_x, c_z = head_to_camera(x_h, z_h, a)             # a stated prior, for the fit

The fit's frame has z along the optical axis (a camera yaw on the head is no
parameter of it: turning every bearing and board normal is the same). The
contract's head frame (docs/session-format.md) has z along the line of sight of
the image centre u_m in the reference pose, the direction Section 3.2's alignment
points at the stripe centre: it is the fit's frame turned by a = atan(x(u_m)), x
the normalised coordinate of u_m. An offset of 8 mm along the head's z is
(8 sin a, 8 cos a) in the camera frame: -0.5 mm sideways at a = -3.6 deg.
"""

from __future__ import annotations

import math

import numpy as np


def u_m_angle_rad(lensmodel: str, intrinsics, u_m_px: float) -> float:
    """The angle (rad, toward +u) of the ray of pixel u_m from the optical axis."""
    import mrcal

    v = mrcal.unproject(np.array([[float(u_m_px), 0.0]]), lensmodel, np.asarray(intrinsics))[0]
    return math.atan2(float(v[0]), float(v[2]))


def camera_to_head(c_x: float, c_z: float, a: float) -> tuple[float, float]:
    """(x, z) in the head frame of a camera-frame vector (c_x, c_z), a = u_m's ray angle."""
    return c_x * math.cos(a) - c_z * math.sin(a), c_x * math.sin(a) + c_z * math.cos(a)


def head_to_camera(x_h: float, z_h: float, a: float) -> tuple[float, float]:
    """(c_x, c_z) in the camera frame of a head-frame vector (x_h, z_h)."""
    return x_h * math.cos(a) + z_h * math.sin(a), -x_h * math.sin(a) + z_h * math.cos(a)


def head_sigmas(cov_xz: np.ndarray, a: float) -> tuple[float, float]:
    """1-sigma of (x, z) in the head frame from the camera frame's 2 x 2 covariance."""
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    c = r @ np.asarray(cov_xz, dtype=float) @ r.T
    return float(math.sqrt(max(c[0, 0], 0.0))), float(math.sqrt(max(c[1, 1], 0.0)))
