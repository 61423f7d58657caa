"""The line lens model of record (eq. 15 of the paper).

    u = fx * x_d + u0,    x_d = x (1 + k1 x^2 + k2 x^4),    x = Xc / Zc

This is mrcal's LENSMODEL_OPENCV4 with fy = fx and p1 = p2 = 0, restricted to
the sensor row (y = 0). Pixel coordinates are 0-based with pixel centres at
integers (the mrcal convention).

    u = project_x(x, fx, u0, k1, k2)          # x: (...,) normalised coordinate
    x = unproject_u(u, fx, u0, k1, k2)        # inverse, Newton iterations
    d = displacement_px(u, fx, u0, k1, k2)    # (...,) u minus the pinhole's u of the same ray
    J = central_differences(model, p0)        # (N, 4): d model / d (fx, u0, k1, k2)
"""

from __future__ import annotations

import math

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


def displacement_px(u_px, fx: float, u0: float, k1: float, k2: float):
    """Distortion displacement at pixel u: u - (u0 + fx x), x the ray seen at u (eq. 15).

    Raises ValueError where the model cannot be inverted (not monotonic).
    """
    u = np.asarray(u_px, dtype=float)
    return u - (u0 + fx * unproject_u(u, fx, u0, k1, k2))


def displacement_error_px(pixels: int, estimate, truth, points: int = 201) -> float:
    """Largest |displacement(estimate) - displacement(truth)| over the sensor, px.

    estimate, truth: (fx, u0, k1, k2); `points` pixels from 0 to pixels - 1.
    Infinite when the estimate folds the field over (not monotonic).
    """
    u = np.linspace(0, pixels - 1, points)
    d_true = displacement_px(u, *truth)
    try:
        return float(np.max(np.abs(displacement_px(u, *estimate) - d_true)))
    except ValueError:
        return math.inf


# Central-difference steps in (fx_px, u0_px, k1, k2) for derivatives of anything
# computed from the intrinsics (the paper solution's covariance, the cross-check's
# displacement sigma).
INTRINSICS_FD_STEPS = (1e-3, 1e-3, 1e-6, 1e-6)


def central_differences(model, p0, steps=INTRINSICS_FD_STEPS) -> np.ndarray:
    """(N, 4): d model(p) / d p at p0 = (fx, u0, k1, k2), by central differences.

    model: (4,) -> (N,) or a scalar (then N = 1).
    """
    p0 = np.asarray(p0, dtype=float)
    return np.column_stack(
        [
            (np.asarray(model(p0 + h * e)) - np.asarray(model(p0 - h * e))) / (2 * h)
            for h, e in zip(steps, np.eye(p0.size), strict=True)
        ]
    )
