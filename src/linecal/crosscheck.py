"""Cross-check the paper's method against the generalised mrcal fit, per session.

    row = crosscheck_row(read_calibration("calibration.yaml"))   # one row of crosscheck.csv

The table of every session's row, crosscheck.{csv,md}, is
`linecal.tables.write_crosscheck`.

Per session: paper minus mrcal for fx, u0 and the distortion displacement at
the sensor end farther from u0, each also in units of the combined 1-sigma
(both methods' sigmas in quadrature), the fit's split-half cross-validation
(odd against even stripes, when the fit ran one: its worst |diff| / sigma over
the sensor and whether it is within 3 sigma), the recommended method and a
verdict. A session whose estimates differ by more than LIMIT_SIGMA is flagged,
with the likely cause named where the fit can tell: a pan-over-tilt head (the
cone the paper's plane does not see), a projection-centre
offset from the pan axis (which the paper assumes away), outliers, or a lens
model too poor for the lens (residuals above the noise); one whose halves
disagree says "halves disagree"; one where a method gave no result says which
(the other's numbers alone, NaN for the differences).
"""

from __future__ import annotations

import math

import numpy as np

from linecal import lensmodel
from linecal.record import Calibration

COLUMNS = [
    "lens", "session", "path",
    "fx_paper_px", "fx_mrcal_px", "fx_diff_px", "fx_diff_sigma",
    "u0_paper_px", "u0_mrcal_px", "u0_diff_px", "u0_diff_sigma",
    "edge_u_px", "distortion_paper_px", "distortion_mrcal_px", "distortion_diff_px",
    "distortion_diff_sigma",
    "axis_offset_z_mm", "axis_offset_z_sigma_mm",
    "cv_worst_sigma", "cv_ok", "recommended", "verdict",
]  # fmt: skip
LIMIT_SIGMA = 3.0


def paper_displacement_sigma(block: dict, u_edge: float) -> float:
    """1-sigma of the paper's distortion displacement at u_edge, from its covariance."""
    cov = block.get("covariance_fx_u0_k1_k2")
    if cov is None:
        return math.nan
    p0 = np.array([block["fx_px"], block["u0_px"], block["k1"], block["k2"]])
    try:
        grad = lensmodel.central_differences(lambda p: lensmodel.displacement_px(u_edge, *p), p0)[0]
    except ValueError:  # the model folds the line over at u_edge: no displacement there
        return math.nan
    return float(np.sqrt(grad @ np.asarray(cov) @ grad))


def likely_cause(m: dict) -> str:
    """What the fit can tell about a disagreement (m: the mrcal block)."""
    head = m.get("head") or {}
    if head.get("kind") == "pan_over_tilt":  # revision 3: the paper assumes the pan plane
        return (
            "the pan_over_tilt head (turntable.head): the tilted camera sweeps a cone, which "
            "the paper's method reads as fx cos(tilt) per stripe; the fit models it (tilt "
            f"offset {head.get('tilt_offset_deg', math.nan):+.3f} deg)"
        )
    off = m.get("axis_offset_mm", {})
    z, zs = off.get("z"), off.get("z_sigma")
    if not off.get("z_held") and z is not None and zs and abs(z) > 3 * zs and abs(z) > 0.2:
        bias = off.get("fx_per_mm")
        est = f"; it biases the paper's fx by about {-bias * z:+.1f} px" if bias else ""
        return (
            f"projection centre {z:+.2f} +- {zs:.2f} mm from the pan axis along the optical "
            f"axis (the paper assumes 0){est}"
        )
    n, rej = m.get("n_observations", 0), m.get("n_rejected", 0)
    if n and rej > 0.01 * n:
        return f"outliers: {rej} of {n} observations rejected by the fit"
    if m.get("rms_px") and m.get("noise_px") and m["rms_px"] > 1.5 * m["noise_px"]:
        return (
            f"lens model too poor: residuals {m['rms_px']:.3f} px against noise "
            f"{m['noise_px']:.3f} px (try mrcal_fit.lensmodel: {lensmodel.SUPPORTED[-1]})"
        )
    return "cause not identified by the fit"


def cross_validation(m: dict | None) -> dict | None:
    """The fit's split-half cross-validation block ({ok, worst_sigma, ...}), when it ran."""
    cv = (m or {}).get("cross_validation")
    return cv if isinstance(cv, dict) and "ok" in cv else None


def crosscheck_row(cal: Calibration) -> dict:
    """One row of crosscheck.csv: paper minus mrcal, in px and in combined sigmas (NaN
    where a method gave no result), the fit's split-half cross-validation, a verdict."""
    p, m = (cal.paper if cal.converged else None), cal.mrcal
    row = {"lens": cal.lens, "session": cal.session, "path": cal.session_path}
    row |= dict.fromkeys(COLUMNS[3:-4], math.nan)
    if m is not None:
        row |= _mrcal_side(m)
    if p is not None:
        if m is None:
            row["edge_u_px"] = _far_end(cal, p)
        row |= _paper_side(p, row["edge_u_px"])
    if p is not None and m is not None:
        row |= _differences(p, m, row)
    row.pop("_distortion_mrcal_sigma_px", None)
    cv = cross_validation(m)
    row["cv_worst_sigma"] = cv.get("worst_sigma", math.nan) if cv else math.nan
    row["cv_ok"] = bool(cv["ok"]) if cv else None
    row["recommended"] = cal.recommended.get("method", "")
    row["verdict"] = verdict(cal, row)
    return row


def _far_end(cal: Calibration, block: dict) -> float:
    """The sensor end farther from the principal point: where distortion is largest."""
    ends = (0.0, cal.pixels - 1.0)
    return max(ends, key=lambda u: abs(u - block["u0_px"]))


def _mrcal_side(m: dict) -> dict:
    band = m["distortion_band"]
    u_band = np.asarray(band["u_px"])
    k = 0 if abs(u_band[0] - m["u0_px"]) > abs(u_band[-1] - m["u0_px"]) else -1
    off = m.get("axis_offset_mm", {})
    return {
        "fx_mrcal_px": m["fx_px"],
        "u0_mrcal_px": m["u0_px"],
        "edge_u_px": float(u_band[k]),
        "distortion_mrcal_px": float(band["displacement_px"][k]),
        "_distortion_mrcal_sigma_px": float(band["sigma_px"][k]),
        "axis_offset_z_mm": off.get("z", math.nan),
        "axis_offset_z_sigma_mm": off.get("z_sigma", math.nan),
    }


def _paper_side(p: dict, u_edge: float) -> dict:
    try:
        d = float(lensmodel.displacement_px(u_edge, p["fx_px"], p["u0_px"], p["k1"], p["k2"]))
    except ValueError:  # the paper's k1, k2 fold the line over at u_edge
        d = math.nan
    return {"fx_paper_px": p["fx_px"], "u0_paper_px": p["u0_px"], "distortion_paper_px": d}


def _differences(p: dict, m: dict, row: dict) -> dict:
    u_edge = row["edge_u_px"]
    combined_sigma_px = {
        "fx": math.hypot(p.get("fx_sigma_px", 0.0), m["fx_sigma_px"]),
        "u0": math.hypot(p.get("u0_sigma_px", 0.0), m["u0_sigma_px"]),
        "distortion": math.hypot(
            paper_displacement_sigma(p, u_edge), row["_distortion_mrcal_sigma_px"]
        ),
    }
    out = {
        "fx_diff_px": p["fx_px"] - m["fx_px"],
        "u0_diff_px": p["u0_px"] - m["u0_px"],
        "distortion_diff_px": row["distortion_paper_px"] - row["distortion_mrcal_px"],
    }
    for q in ("fx", "u0", "distortion"):
        out[f"{q}_diff_sigma"] = (
            out[f"{q}_diff_px"] / combined_sigma_px[q] if combined_sigma_px[q] > 0 else math.nan
        )
    return out


def worst_sigma(row: dict) -> float:
    """The largest |paper - mrcal| / sigma of a row (NaN when not both methods gave one)."""
    values = [abs(row[f"{q}_diff_sigma"]) for q in ("fx", "u0", "distortion")]
    finite_values = [v for v in values if math.isfinite(v)]
    return max(finite_values) if finite_values else math.nan


def differs(row: dict) -> bool:
    """Whether the two methods disagree by more than LIMIT_SIGMA."""
    return worst_sigma(row) > LIMIT_SIGMA


def verdict(cal: Calibration, row: dict) -> str:
    """One phrase per finding, worst first: halves disagree, a method without a result,
    the methods' agreement."""
    parts = []
    if row["cv_ok"] is False:
        parts.append(f"halves disagree ({row['cv_worst_sigma']:.1f} sigma)")
    if not cal.converged:
        parts.append(f"paper gave no result ({cal.paper.get('message', '')}): mrcal only")
    if cal.mrcal is None:
        parts.append(f"generalised fit gave no result ({cal.mrcal_message}): paper only")
    if cal.converged and cal.mrcal is not None:
        w = worst_sigma(row)
        # NaN sigmas count as agreement
        parts.append(
            f"DIFFER ({w:.1f} sigma): {likely_cause(cal.mrcal)}" if w > LIMIT_SIGMA else "agree"
        )
    return "; ".join(parts)
