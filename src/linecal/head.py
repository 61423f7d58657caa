"""The turntable's head as it is built (data contract revision 3): which axis rides on
which, the tilt per stripe, and the camera's 3-D rays through the sensor row.

    head = Head.from_meta(meta)                     # turntable.head, sensor.row_offset_px
    warning = tilt_warning(meta, turntable)         # logged tilt varies, no head stated: a message
    tilt = observation_tilt_deg(turntable, rows)    # the tilt reading of each observation's capture
    R = camera_rotation(elevation_rad, roll_rad)    # pan stage -> camera
    x, y = edge_on_row(q, w, eta, k1, k2)           # where a vertical edge crosses the sensor row

The paper's Section 2 puts the camera's line of sight in a plane perpendicular to
the pan axis for every stripe (its rotation is the identity): a `tilt_over_pan`
head, whose pan axis tilts with the camera. On a `pan_over_tilt` head the tilt
axis rides on the pan stage and the pan axis stays vertical: a camera raised by
tau sweeps a cone. Its view plane (the sensor row's rays, y_cam = 0) holds the
camera's x axis (horizontal) and its optical axis (elevation tau); a vertical edge
at (X, Z) of the pan stage's horizontal plane crosses it at camera coordinates

    p_cam = (X - c_x, 0, Z / cos(tau) - c_z)           (c in the camera frame, c_y = 0)

so the normalised coordinate is x = cos(tau) X / Z (docs/method.md, "The head"):
a fit that ignores it reads fx cos(tau) per stripe. tau = the tilt reading of the
stripe plus a common offset (the reading's zero plus the camera's pitch on the
platform: both turn about the tilt axis). The camera's roll on the platform and
the row's offset from the principal point (`row_offset_px` = v_row - cy, whose
rays have y = eta / (1 + k1 r^2 + k2 r^4), eta = row_offset_px / fy, r^2 = x^2 +
y^2) enter `edge_on_row`, the simulator's exact geometry.

Frames: the pan stage's x toward +u, y down, z forward (the camera's at zero
tilt and roll); a positive tilt raises the line of sight.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from linecal.errors import LinecalError
from linecal.turntable import read_turntable

HEADS = ("pan_over_tilt", "tilt_over_pan")
# logged tilts of two stripes closer than this (deg) count as one tilt (no warning)
TILT_SAME_DEG = 0.01
DOCS = "docs/session-format.md"


@dataclass(frozen=True)
class Head:
    """session.yaml's head: `kind` (one of HEADS, or None: the paper's assumption) and
    `row_offset_px` (v_row - cy of an area sensor's row, or None: not stated)."""

    kind: str | None = None
    row_offset_px: float | None = None

    @classmethod
    def from_meta(cls, meta: Mapping) -> Head:
        kind = (meta.get("turntable") or {}).get("head")
        if kind is not None and kind not in HEADS:
            raise LinecalError(
                None,
                f"turntable.head is {kind!r}",
                f"write one of {', '.join(HEADS)} in session.yaml, or leave it out ({DOCS})",
            )
        offset = (meta.get("sensor") or {}).get("row_offset_px")
        return cls(kind, None if offset is None else float(offset))

    @property
    def cone(self) -> bool:
        """Does the camera sweep a cone when tilted (the pan axis stays vertical)?"""
        return self.kind == "pan_over_tilt"


def tilt_readings_deg(turntable: Mapping) -> np.ndarray | None:
    """turntable.vnl's `tilt_deg` as finite floats, or None (no such column, or one
    that is not finite numbers: an extra column of a revision-2 log, carried along)."""
    if "tilt_deg" not in turntable:
        return None
    try:
        tilt = np.asarray(turntable["tilt_deg"], dtype=float)
    except ValueError:
        return None
    return tilt if np.all(np.isfinite(tilt)) else None


def stripe_tilts_deg(turntable: Mapping) -> dict[int, float] | None:
    """{stripe id: median tilt reading (deg)} of turntable.vnl's `tilt_deg`, or None
    without finite readings."""
    tilt = tilt_readings_deg(turntable)
    if tilt is None:
        return None
    stripe = np.asarray(turntable["stripe"], dtype=np.int64)
    return {int(s): float(np.median(tilt[stripe == s])) for s in np.unique(stripe)}


def check_turntable(meta: Mapping, turntable: Mapping, path=None) -> None:
    """A pan_over_tilt head needs the tilt of every capture: raise LinecalError (naming
    turntable.vnl `path`) without a finite `tilt_deg` column."""
    if Head.from_meta(meta).cone and tilt_readings_deg(turntable) is None:
        raise LinecalError(
            path,
            "session.yaml states turntable.head: pan_over_tilt but turntable.vnl has no "
            "finite tilt_deg column (the fit needs each stripe's tilt)",
            f"log the tilt axis's reading of every capture as column tilt_deg, degrees, "
            f"positive when the line of sight rises ({DOCS})",
        )


def tilt_warning(meta: Mapping, turntable: Mapping) -> str | None:
    """A warning where the logged tilt differs between stripes and session.yaml states
    no `turntable.head`, with the fx bias a pan-over-tilt head would cause (fx reads
    fx cos(tau) per stripe: the mean of 1 - cos(tau) over the stripes); else None."""
    if Head.from_meta(meta).kind is not None:
        return None
    tilts = stripe_tilts_deg(turntable)
    if not tilts or max(tilts.values()) - min(tilts.values()) <= TILT_SAME_DEG:
        return None
    tau = np.radians(np.array(list(tilts.values())))
    bias_pct = 100 * float(np.mean(1 - np.cos(tau)))
    return (
        f"turntable.vnl logs tilts from {min(tilts.values()):.3g} to "
        f"{max(tilts.values()):.3g} deg but session.yaml states no turntable.head: the fit "
        "takes the paper's assumption (the pan axis tilts with the camera); on a "
        f"pan_over_tilt head its fx reads fx cos(tilt), {bias_pct:.2g} % low on average "
        f"over these stripes. State turntable.head ({DOCS})"
    )


def observation_tilt_deg(turntable: Mapping, rows) -> np.ndarray:
    """The tilt reading (deg) of the capture of each observation row `rows`."""
    order = np.argsort(np.asarray(turntable["row"], dtype=np.int64))
    tilt = np.asarray(turntable["tilt_deg"], dtype=float)[order]
    return tilt[np.asarray(rows, dtype=np.int64)]


def reads_turntable(meta: Mapping, widen: bool = False) -> bool:
    """Whether `with_tilt` reads turntable.vnl: for a pan_over_tilt head, or with `widen`
    for a session that states no head (its provenance then lists the file)."""
    kind = Head.from_meta(meta).kind
    return kind == "pan_over_tilt" or (kind is None and widen)


def with_tilt(obs: Mapping, meta: Mapping, turntable_vnl, widen: bool = False) -> Mapping:
    """obs with column `tilt_deg` (each observation's capture, from turntable.vnl) where
    session.yaml states a pan_over_tilt head, or, with `widen` (mrcal_fit unstated_head:
    widen), states no head while the logged tilt differs between stripes (`tilt_warning`;
    the fit then reports the bias a cone would leave, `linefit.fit.unstated_head_bias`);
    else obs itself (no new column, turntable.vnl not read)."""
    kind = Head.from_meta(meta).kind
    if not reads_turntable(meta, widen):
        return obs
    turntable = read_turntable(turntable_vnl)
    check_turntable(meta, turntable, turntable_vnl)
    if kind is None and tilt_warning(meta, turntable) is None:
        return obs
    return {**obs, "tilt_deg": observation_tilt_deg(turntable, obs["row"])}


def as_pan_over_tilt(meta: Mapping) -> dict:
    """session.yaml's meta as if it stated `turntable.head: pan_over_tilt`: the other
    hypothesis of a session that logs differing tilts and states no head (the fit and
    the mount fit measure an unstated head's bias on the same edges with it)."""
    return {**meta, "turntable": {**(meta.get("turntable") or {}), "head": "pan_over_tilt"}}


def camera_rotation(elevation_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """R (3, 3), pan stage -> camera: the camera raised by `elevation_rad` about the
    stage's x axis, then rolled by `roll_rad` about its optical axis (toward +y)."""
    ce, se = math.cos(elevation_rad), math.sin(elevation_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, ce, se], [0.0, -se, ce]])  # rows: camera axes
    roll = np.array([[cr, sr, 0.0], [-sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return roll @ tilt


def edge_on_row(q, w, eta: float, k1: float, k2: float, iterations: int = 6):
    """Normalised (x, y) where the line q + t w (camera frame; (..., 3) each) crosses
    the sensor row's rays, y = eta / (1 + k1 r^2 + k2 r^4) (fixed point over r^2 =
    x^2 + y^2; with eta = 0 the plane y = 0 exactly, one pass)."""
    q = np.asarray(q, dtype=float)
    w = np.asarray(w, dtype=float)
    e = np.full(np.broadcast_shapes(q.shape[:-1], w.shape[:-1]), float(eta))
    for _ in range(iterations if eta else 1):
        t = (e * q[..., 2] - q[..., 1]) / (w[..., 1] - e * w[..., 2])
        p = q + t[..., None] * w
        x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
        r2 = x * x + y * y
        e = eta / (1 + k1 * r2 + k2 * r2 * r2)
    return x, y, p[..., 2]


def project_xy(x, y, fx: float, u0: float, k1: float, k2: float):
    """u (px) of normalised (x, y): mrcal's LENSMODEL_OPENCV4 with fy = fx, p1 = p2 = 0,
    whose radial distortion depends on r^2 = x^2 + y^2."""
    r2 = np.asarray(x) ** 2 + np.asarray(y) ** 2
    return fx * np.asarray(x) * (1 + k1 * r2 + k2 * r2 * r2) + u0
