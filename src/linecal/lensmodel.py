"""The line lens model of record (eq. 15 of the paper).

    u = fx * x_d + u0,    x_d = x (1 + k1 x^2 + k2 x^4),    x = Xc / Zc

This is mrcal's LENSMODEL_OPENCV4 with fy = fx and p1 = p2 = 0, restricted to
the sensor row (y = 0). Pixel coordinates are 0-based with pixel centres at
integers (the mrcal convention).

    u = project_x(x, fx, u0, k1, k2)          # x: (...,) normalised coordinate
    x = unproject_u(u, fx, u0, k1, k2)        # inverse, Newton iterations
    d = displacement_px(u, fx, u0, k1, k2)    # (...,) u minus the pinhole's u of the same ray
    J = central_differences(model, p0)        # (N, 4): d model / d (fx, u0, k1, k2)

The lens models a line fit may use (config mrcal_fit.lensmodel), each described
from mrcal's own metadata (`describe`):

    m = describe("LENSMODEL_OPENCV8")
    m.coefficients        # mrcal's intrinsics vector: fx, fy, cx, cy, k1, k2, p1, p2, k3, ...
    m.index("k3"), m.distortion, m.fitted   # 8; (k1, k2, k3, k4, k5, k6); (fx, u0, k1, ...)
    m.hold_priority       # (k6, k5, k4, k3, k2): held in this order where the data cannot
                          # fix them (HOLD_PRIORITY ranks them among the head's globals)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# eq. 15 as an mrcal lens model (fy = fx, cy = 0, p1 = p2 = 0): the paper's method's
EQ15_LENSMODEL = "LENSMODEL_OPENCV4"
# The lens models a line fit may use, the default first: config mrcal_fit.lensmodel (the
# config schema's enum equals this, tests/test_lensmodel.py). A new one is a new entry
# here, when `describe` gives its coefficients (an LENSMODEL_OPENCVn).
SUPPORTED = (EQ15_LENSMODEL, "LENSMODEL_OPENCV8")
DEFAULT = SUPPORTED[0]
# mrcal's intrinsics of LENSMODEL_OPENCVn: fx, fy, cx, cy, then the first n of OpenCV's
# distortion coefficients in OpenCV's order (mrcal-lensmodels "LENSMODEL_OPENCV*")
CORE = ("fx", "fy", "cx", "cy")
OPENCV_DISTORTION = tuple("k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4 tx ty".split())
# eq. 15's distortion (the paper's model and every method's start): OPENCV4's radial terms
EQ15_DISTORTION = ("k1", "k2")
# Where the data cannot fix a direction, the fit holds the first of these that takes part
# in it (linefit.observability): the lens's radial terms, highest order first, ranked
# among the head's globals (c_x, c_z: the projection centre's offset; tt: the turntable's
# periodic errors). Never held: fx, u0 and eq. 15's leading k1.
HOLD_PRIORITY = ("k6", "k5", "k4", "c_x", "tt", "k3", "c_z", "k2")
NEVER_HELD = ("fx", "u0", "k1")


@dataclass(frozen=True)
class LensModel:
    """One mrcal lens model as a line camera uses it.

    coefficients: mrcal's intrinsics vector, in order. A line camera (y = 0 on the
    sensor row) fits fx (= fy), u0 (= cx) and the radial coefficients k1, k2, ...
    (`distortion`); cy and the tangential and thin-prism terms stay 0.
    """

    name: str
    coefficients: tuple[str, ...]

    @property
    def n_intrinsics(self) -> int:
        return len(self.coefficients)

    @property
    def distortion(self) -> tuple[str, ...]:
        """The distortion coefficients a line fit frees, in mrcal's order."""
        return tuple(c for c in self.coefficients[len(CORE) :] if c.startswith("k"))

    @property
    def fitted(self) -> tuple[str, ...]:
        """Every coefficient a line fit frees, in the fit's names: fx, u0, k1, ..."""
        return ("fx", "u0", *self.distortion)

    @property
    def hold_priority(self) -> tuple[str, ...]:
        """This model's coefficients in HOLD_PRIORITY's order (the ones the fit may hold)."""
        return tuple(c for c in HOLD_PRIORITY if c in self.distortion)

    def index(self, coefficient: str) -> int:
        """Position of `coefficient` in mrcal's intrinsics vector (u0 is cx)."""
        return self.coefficients.index("cx" if coefficient == "u0" else coefficient)

    def distortion_index(self) -> dict[str, int]:
        """{distortion coefficient a line fit frees: its index in the intrinsics vector}."""
        return {c: self.index(c) for c in self.distortion}

    def intrinsics(self, values: Mapping) -> tuple:
        """mrcal's intrinsics vector of a line camera's fx_px, u0_px and distortion
        coefficients (`values`, a result block): fy = fx, cy and the rest 0."""
        out = [0.0] * self.n_intrinsics
        out[self.index("fx")] = out[self.index("fy")] = values["fx_px"]
        out[self.index("u0")] = values["u0_px"]
        for c in self.distortion:
            out[self.index(c)] = values[c]
        return tuple(out)


@functools.cache
def describe(name: str) -> LensModel:
    """The LensModel `name` from mrcal's metadata (its core and its number of parameters);
    ValueError for a model linecal cannot describe (no core, or not an LENSMODEL_OPENCVn)."""
    # imported here for start-up speed: importing the readers of result files (tables,
    # certificates, figures, linecal-tables) costs no mrcal until one meets a lens model
    import mrcal

    try:
        meta = mrcal.lensmodel_metadata_and_config(name)
        n = mrcal.lensmodel_num_params(name)
    except Exception as e:  # mrcal raises a bare Exception for an unknown name
        raise ValueError(f"{name!r} is not an mrcal lens model ({e})") from None
    distortion = n - len(CORE)
    if not meta.get("has_core") or not name.startswith("LENSMODEL_OPENCV") or distortion < 0:
        raise ValueError(f"{name}: linecal describes the LENSMODEL_OPENCVn models only")
    return LensModel(name, CORE + OPENCV_DISTORTION[:distortion])


def distortion_of(block: Mapping) -> tuple[str, ...]:
    """The distortion coefficients a result block (mrcal, recommended, paper) holds: those
    its lensmodel frees (eq. 15's without a lensmodel, as in a paper block)."""
    name = block.get("lensmodel")
    return describe(name).distortion if name else EQ15_DISTORTION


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
