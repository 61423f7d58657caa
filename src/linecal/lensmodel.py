"""The line lens model of record (eq. 15 of the paper).

    u = fx * x_d + u0,    x_d = x (1 + k1 x^2 + k2 x^4),    x = Xc / Zc

This is mrcal's LENSMODEL_OPENCV4 with fy = fx and p1 = p2 = 0, restricted to
the sensor row (y = 0). Pixel coordinates are 0-based with pixel centres at
integers (the mrcal convention).

    u = project_x(x, fx, u0, k1, k2)          # x: (...,) normalised coordinate
    x = unproject_u(u, fx, u0, k1, k2)        # inverse, Newton iterations
"""

from __future__ import annotations

import numpy as np


def distort(x, k1: float, k2: float):
    """x_d = x (1 + k1 x^2 + k2 x^4) (eq. 15 without fx and u0)."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    return x * (1.0 + k1 * x2 + k2 * x2 * x2)


def undistort(x_d, k1: float, k2: float, iterations: int = 30):
    """Invert `distort` by Newton's method, starting at x = x_d.

    Converges to machine precision in a few steps over any field where the
    model is monotonic (d x_d / dx > 0), which holds for every real lens it
    describes; raises ValueError where it is not.
    """
    x_d = np.asarray(x_d, dtype=float)
    x = x_d.copy()
    for _ in range(iterations):
        x2 = x * x
        f = x * (1.0 + k1 * x2 + k2 * x2 * x2) - x_d
        df = 1.0 + 3.0 * k1 * x2 + 5.0 * k2 * x2 * x2
        if np.any(df <= 0):
            raise ValueError("distortion model is not monotonic over the requested field")
        step = f / df
        x = x - step
        if np.all(np.abs(step) < 1e-15):
            break
    return x


def project_x(x, fx: float, u0: float, k1: float = 0.0, k2: float = 0.0):
    """Pixel u of normalised coordinate x = Xc/Zc (eq. 15)."""
    return fx * distort(x, k1, k2) + u0


def unproject_u(u, fx: float, u0: float, k1: float = 0.0, k2: float = 0.0):
    """Normalised coordinate x = Xc/Zc seen at pixel u (inverse of eq. 15)."""
    return undistort((np.asarray(u, dtype=float) - u0) / fx, k1, k2)


def sensor_field_x(pixels: int, fx: float, u0: float, k1: float = 0.0, k2: float = 0.0):
    """Normalised coordinates of the two outer edges of the sensor (u = -0.5, pixels - 0.5)."""
    return unproject_u(np.array([-0.5, pixels - 0.5]), fx, u0, k1, k2)
