"""Align the board from one capture row (the paper's Section 3.2, step 3), with what to adjust.

    a = align_row(row, meta)                  # row: (pixels,) samples; meta: session.yaml
    a = align_row(row, meta, cal)             # rays from a calibration (handover.load)
    a.offset_px, a.pan_steps, a.yaw_deg, a.yaw_sigma_deg, a.advice()

Section 3.2 asks the operator to turn the turntable "until the image centre is
on the stripe centre and the left and right segments have equal pixel
lengths". From one row:

- the edges (`linecal.edges.detect_edges`, the edge stage's sub-pixel fit);
- the stripe centre: every stripe is printed symmetric about an edge at its
  centre (docs/session-format.md; the simulator's `board_layout`), so the centre
  is the edge about which the most gaps to the left and right mirror each other
  (their log ratio near 0 and changing slowly outward: `_centre_index`);
- offset_px = u_centre - u_m, and the pan that fixes it: angle(u_centre) -
  angle(u_m) (a positive pan moves the scene toward smaller u), in turntable
  steps;
- the yaw of the board about its vertical axis, from the mirrored edges: a
  board at distance D along the centre's ray, turned by psi, puts its edge at
  X at tan(a) = X cos psi / (D + X sin psi) from that ray, so each mirrored
  pair at angles a_R, a_L gives tan psi = (cot a_R - cot a_L) / 2 whatever D and
  X; positive psi: the +u side farther. The pairs are combined by least
  squares; the 1-sigma from the edges' noise (`edge_sigma_px`) by first-order
  propagation. The rays are a calibration's where one is given, else the
  nominal pinhole (fx = focal length / pitch, centre u_m: distortion then
  biases the yaw);
- exposure: the fraction of samples at full scale and the bright level;
- focus: the median fitted edge width (the blur sigma, px).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from linecal.errors import LinecalError

# an edge's position noise: the extractor's measured error on the default imaging
EDGE_SIGMA_PX = 0.03
MIN_PAIRS = 3  # mirrored gap pairs needed to call a centre
MIRROR_TOL = 0.15  # largest change of log(gap right / gap left) from one pair to the next
SATURATED_MAX = 0.001  # fraction of samples at full scale still acceptable
BRIGHT_MIN = 0.3  # the bright level (95th percentile, full scale) below which: too dark
WIDTH_MAX_PX = 2.0  # median edge width (blur sigma) beyond which: refocus
CENTRED_PX = 0.5  # |offset| within which the centre is on u_m
LEVEL_DEG = 0.05  # |yaw| within which the board faces the centre's ray


@dataclass(frozen=True)
class Alignment:
    """What one row says about the board's pose and the image (`align_row`)."""

    u_m_px: float
    u_centre_px: float | None  # None: no centre found
    offset_px: float | None
    offset_sigma_px: float | None
    pan_deg: float | None  # the pan that brings the centre onto u_m
    pan_steps: int | None
    yaw_deg: float | None
    yaw_sigma_deg: float | None
    asymmetry: float | None  # (R - L) / (R + L) of the mirrored span, px
    pairs: int
    saturated_fraction: float
    bright_level: float
    edge_width_px: float | None
    n_edges: int
    rays: str  # calibration | nominal pinhole
    notes: tuple[str, ...] = field(default=())

    def advice(self) -> list[str]:
        """What to adjust, one line each (empty: aligned, exposed and focused)."""
        out = []
        if self.u_centre_px is None:
            out.append("no stripe centre found: bring the stripe into view (tilt), check focus")
        else:
            if abs(self.offset_px) > max(CENTRED_PX, 2 * (self.offset_sigma_px or 0)):
                out.append(
                    f"pan by {self.pan_steps:+d} steps ({self.pan_deg:+.4f} deg): the stripe "
                    f"centre is at u = {self.u_centre_px:.2f}, {self.offset_px:+.2f} px from "
                    f"u_m = {self.u_m_px:g}"
                )
            if self.yaw_deg is not None and abs(self.yaw_deg) > max(
                LEVEL_DEG, 2 * (self.yaw_sigma_deg or 0)
            ):
                side = "+u (right)" if self.yaw_deg > 0 else "-u (left)"
                out.append(
                    f"turn the board by {-self.yaw_deg:+.3f} deg about its vertical axis: its "
                    f"{side} side is farther (yaw {self.yaw_deg:+.3f} +- "
                    f"{self.yaw_sigma_deg:.3f} deg)"
                )
        if self.saturated_fraction > SATURATED_MAX:
            out.append(
                f"exposure: {100 * self.saturated_fraction:.1f} % of the samples at full "
                "scale: shorten the exposure or dim the light"
            )
        elif self.bright_level < BRIGHT_MIN:
            out.append(
                f"exposure: the white segments reach {self.bright_level:.2f} of full scale: "
                "lengthen the exposure or add light (aim at 0.6-0.9)"
            )
        if self.edge_width_px is not None and self.edge_width_px > WIDTH_MAX_PX:
            out.append(
                f"focus: the edges are {self.edge_width_px:.2f} px wide (blur sigma): "
                "refocus until the width is smallest (about 1 px when sharp)"
            )
        return out

    def summary(self) -> str:
        head = (
            f"centre u = {self.u_centre_px:.3f} px, offset {self.offset_px:+.3f} +- "
            f"{self.offset_sigma_px:.3f} px ({self.pan_steps:+d} steps); yaw "
            f"{self.yaw_deg:+.3f} +- {self.yaw_sigma_deg:.3f} deg ({self.pairs} pairs, "
            f"asymmetry {self.asymmetry:+.4f}); "
            if self.u_centre_px is not None and self.yaw_deg is not None
            else "no centre; "
        )
        tail = (
            f"{self.n_edges} edges, width {self.edge_width_px or math.nan:.2f} px, "
            f"saturated {100 * self.saturated_fraction:.2f} %, bright {self.bright_level:.2f} "
            f"(rays: {self.rays})"
        )
        advice = self.advice()
        return "\n".join(
            [
                head + tail,
                *(f"  adjust: {a}" for a in advice),
                *(f"  note: {n}" for n in self.notes),
            ]
        )

    @property
    def aligned(self) -> bool:
        return not self.advice()


def _centre_index(u: np.ndarray) -> tuple[int | None, int]:
    """(index of the edge the gaps mirror best about, mirrored pairs used): the edge with
    the longest run of mirrored gap pairs outward whose log ratio starts near 0 and
    changes smoothly (by less than MIRROR_TOL a pair: a yaw or perspective changes it
    slowly, another segment length by log 1.5 or more); ties: the smoother run."""
    gaps = np.diff(u)
    best, best_key = None, (0, -math.inf)
    for i in range(1, u.size - 1):
        k = min(i, u.size - 1 - i)
        r = np.log(gaps[i : i + k] / gaps[i - k : i][::-1])
        steps = np.abs(np.diff(np.concatenate([[0.0], r])))
        run = int(np.argmax(steps >= MIRROR_TOL)) if np.any(steps >= MIRROR_TOL) else k
        key = (run, -float(np.sum(steps[:run])))
        if key > best_key:
            best, best_key = i, key
    if best is None or best_key[0] < MIN_PAIRS:
        return None, 0
    return best, best_key[0]


def _tan_yaw(angles: np.ndarray, i: int, k: int) -> float:
    """Least-squares tan psi of the pairs i +- 1..k (angles in rad, of every edge)."""
    a_r = angles[i + 1 : i + k + 1] - angles[i]
    a_l = angles[i] - angles[i - k : i][::-1]
    est = 0.5 * (1.0 / np.tan(a_r) - 1.0 / np.tan(a_l))
    w = (np.tan(a_r) * np.tan(a_l)) ** 2  # the outer pairs (larger angles) weigh more
    return float(np.sum(w * est) / np.sum(w))


def nominal_angle_deg(meta):
    """angle(u) of the nominal pinhole: fx = focal length / pitch, centre u_m."""
    fx = 1000.0 * float(meta["nominal_focal_length_mm"]) / float(meta["sensor"]["pixel_pitch_um"])
    u_m = u_m_of(meta)
    return lambda u: np.degrees(np.arctan((np.asarray(u, dtype=float) - u_m) / fx))


def u_m_of(meta) -> float:
    s = meta["sensor"]
    return float(s.get("image_center_px", (int(s["pixels"]) - 1) / 2))


def align_row(row, meta, cal=None, edge_sigma_px: float = EDGE_SIGMA_PX, settings=None):
    """The Alignment of one capture row (module docstring). row: (pixels,) PNG samples
    (uint8/uint16: full scale their maximum) or floats in units of full scale; meta:
    session.yaml's contents; cal: a handover.LineCalibration or None."""
    from linecal.edges import FIT_OK, EdgeSettings, detect_edges

    st = settings or EdgeSettings()
    row = np.asarray(row)
    pixels = int(meta["sensor"]["pixels"])
    if row.ndim != 1 or row.size != pixels:
        raise LinecalError(
            None,
            f"the row has {row.size} samples, session.yaml says sensor.pixels: {pixels}",
            "pass a row of this camera, or the session.yaml of its session",
        )
    full = float(np.iinfo(row.dtype).max) if np.issubdtype(row.dtype, np.integer) else 1.0
    level = row.astype(float) / full
    det = detect_edges(row[None, :], st)
    ok = det["status"] == FIT_OK
    order = np.argsort(det["u_px"][ok])
    u = det["u_px"][ok][order]
    widths = det["width_px"][ok]
    angle = cal.angle if cal is not None else nominal_angle_deg(meta)
    u_m = u_m_of(meta)
    notes = []
    if cal is None:
        notes.append(
            "rays of the nominal pinhole: the lens's distortion biases the yaw and the pan "
            "(pass a calibration of this lens for both)"
        )
    i, k = _centre_index(u) if u.size >= 2 * MIN_PAIRS + 1 else (None, 0)
    out = dict(
        u_m_px=u_m,
        saturated_fraction=float(np.mean(level >= st.saturation_level)),
        bright_level=float(np.percentile(level, 95)),
        edge_width_px=float(np.median(widths)) if widths.size else None,
        n_edges=int(u.size),
        rays="calibration" if cal is not None else "nominal pinhole",
        u_centre_px=None,
        offset_px=None,
        offset_sigma_px=None,
        pan_deg=None,
        pan_steps=None,
        yaw_deg=None,
        yaw_sigma_deg=None,
        asymmetry=None,
        pairs=int(k),
    )
    if i is not None:
        step = float(meta["turntable"]["step_deg"])
        pan = float(angle(u[i]) - angle(u_m))
        rad = np.radians(angle(u))
        t = _tan_yaw(rad, i, k)
        # first-order propagation of every used edge's noise (central differences)
        used = np.arange(i - k, i + k + 1)
        grad = np.zeros(used.size)
        for j, e in enumerate(used):
            du = np.zeros(u.size)
            du[e] = 1e-3
            tp = _tan_yaw(np.radians(angle(u + du)), i, k)
            tm = _tan_yaw(np.radians(angle(u - du)), i, k)
            grad[j] = (math.degrees(math.atan(tp)) - math.degrees(math.atan(tm))) / 2e-3
        span_r, span_l = u[i + k] - u[i], u[i] - u[i - k]
        out.update(
            u_centre_px=float(u[i]),
            offset_px=float(u[i] - u_m),
            offset_sigma_px=float(edge_sigma_px),
            pan_deg=pan,
            pan_steps=round(pan / step),
            yaw_deg=math.degrees(math.atan(t)),
            yaw_sigma_deg=float(edge_sigma_px * np.sqrt(np.sum(grad**2))),
            asymmetry=float((span_r - span_l) / (span_r + span_l)),
        )
    else:
        notes.append("no symmetric stripe centre among the edges")
    return Alignment(**out, notes=tuple(notes))


def newest_row(path, pixels: int, bits: int = 8) -> np.ndarray | None:
    """The last complete row of a capture file: a PNG (None while it cannot be decoded,
    e.g. being written) or raw samples (.raw: little-endian uint8 / uint16 per `bits`,
    `pixels` per row; a partial last row is ignored)."""
    from pathlib import Path

    p = Path(path)
    if p.suffix.lower() == ".png":
        import cv2

        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None or img.ndim != 2:
            return None
        return img[-1]
    dtype = np.dtype("<u2" if bits > 8 else "u1")
    data = np.fromfile(p, dtype=dtype)
    rows = data.size // pixels
    if rows == 0:
        return None
    return data[(rows - 1) * pixels : rows * pixels]
