"""Cross-check the paper's method against the generalised mrcal fit, per session.

    row = crosscheck_row(read_calibration("calibration.yaml"))   # one row of crosscheck.csv
    write_crosscheck(calibration_yamls, "results/tables")       # crosscheck.{csv,md}

Per session: paper minus mrcal for fx, u0 and the distortion displacement at
the sensor end farther from u0, each also in units of the combined 1-sigma
(both methods' sigmas in quadrature), and a verdict. A session whose
estimates differ by more than LIMIT_SIGMA is flagged, with the likely cause
named where the fit can tell: a projection-centre offset from the pan axis
(which the paper assumes away), outliers, or a lens model too poor for the
lens (residuals above the noise).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from linecal import lensmodel, provenance, tables
from linecal.calibration import Calibration, read_calibration
from linecal.errors import LinecalError

LOG = logging.getLogger(__name__)

COLUMNS = [
    "lens", "session", "path",
    "fx_paper_px", "fx_mrcal_px", "fx_diff_px", "fx_diff_sigma",
    "u0_paper_px", "u0_mrcal_px", "u0_diff_px", "u0_diff_sigma",
    "edge_u_px", "distortion_paper_px", "distortion_mrcal_px", "distortion_diff_px",
    "distortion_diff_sigma",
    "axis_offset_z_mm", "axis_offset_z_sigma_mm",
    "verdict",
]  # fmt: skip
FORMATS = {c: "%.3f" for c in COLUMNS if c.endswith(("_px", "_sigma", "_mm"))}
FORMATS.update({"fx_paper_px": "%.2f", "fx_mrcal_px": "%.2f", "edge_u_px": "%.1f"})
LIMIT_SIGMA = 3.0


def paper_displacement_sigma(block: dict, u_edge: float) -> float:
    """1-sigma of the paper's distortion displacement at u_edge, from its covariance."""
    cov = block.get("covariance_fx_u0_k1_k2")
    if cov is None:
        return math.nan
    p0 = np.array([block["fx_px"], block["u0_px"], block["k1"], block["k2"]])
    grad = lensmodel.central_differences(lambda p: lensmodel.displacement_px(u_edge, *p), p0)[0]
    return float(np.sqrt(grad @ np.asarray(cov) @ grad))


def likely_cause(m: dict) -> str:
    """What the fit can tell about a disagreement (m: the mrcal block)."""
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
            f"{m['noise_px']:.3f} px (try mrcal_fit.lensmodel: LENSMODEL_OPENCV8)"
        )
    return "cause not identified by the fit"


def crosscheck_row(cal: Calibration) -> dict:
    """One row of crosscheck.csv: paper minus mrcal, in px and in combined sigmas."""
    p, m = cal.paper, cal.mrcal
    if not p or not m:
        raise LinecalError(cal.path, "no paper or no mrcal block", "rerun the workflow for it")
    band = m["distortion_band"]
    u_band = np.asarray(band["u_px"])
    # the sensor end farther from the principal point: where distortion is largest
    k = 0 if abs(u_band[0] - m["u0_px"]) > abs(u_band[-1] - m["u0_px"]) else -1
    u_edge = float(u_band[k])
    d_paper = float(lensmodel.displacement_px(u_edge, p["fx_px"], p["u0_px"], p["k1"], p["k2"]))
    d_mrcal = float(band["displacement_px"][k])
    row = {
        "lens": cal.lens,
        "session": cal.session,
        "path": cal.session_path,
        "edge_u_px": u_edge,
        "distortion_paper_px": d_paper,
        "distortion_mrcal_px": d_mrcal,
    }
    sig = {
        "fx": math.hypot(p.get("fx_sigma_px", 0.0), m["fx_sigma_px"]),
        "u0": math.hypot(p.get("u0_sigma_px", 0.0), m["u0_sigma_px"]),
        "distortion": math.hypot(paper_displacement_sigma(p, u_edge), band["sigma_px"][k]),
    }
    for q in ("fx", "u0"):
        row[f"{q}_paper_px"], row[f"{q}_mrcal_px"] = p[f"{q}_px"], m[f"{q}_px"]
        row[f"{q}_diff_px"] = p[f"{q}_px"] - m[f"{q}_px"]
    row["distortion_diff_px"] = d_paper - d_mrcal
    for q in ("fx", "u0", "distortion"):
        row[f"{q}_diff_sigma"] = row[f"{q}_diff_px"] / sig[q] if sig[q] > 0 else math.nan
    off = m.get("axis_offset_mm", {})
    row["axis_offset_z_mm"] = off.get("z", math.nan)
    row["axis_offset_z_sigma_mm"] = off.get("z_sigma", math.nan)
    row["verdict"] = _verdict(cal, max(abs(row[f"{q}_diff_sigma"]) for q in sig))
    return row


def _verdict(cal: Calibration, worst_sigma: float) -> str:
    if not cal.converged:
        return "paper did not converge (outside Section 3.3's range): mrcal only"
    if not worst_sigma > LIMIT_SIGMA:  # NaN sigmas count as agreement only if nothing else differs
        return "agree"
    return f"DIFFER ({worst_sigma:.1f} sigma): {likely_cause(cal.mrcal)}"


def write_crosscheck(calibrations: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """crosscheck.{csv,md} in `out_dir` from calibration.yaml files; the paths written."""
    rows = sorted(
        (crosscheck_row(read_calibration(c)) for c in calibrations), key=lambda r: r["path"]
    )
    flagged = [r for r in rows if r["verdict"] != "agree"]
    for r in flagged:
        LOG.warning("%s: %s", r["path"], r["verdict"])
    LOG.info("%d sessions, %d flagged", len(rows), len(flagged))
    table = tables.Table(
        "crosscheck",
        f"Paper minus mrcal, in px and in combined sigmas (|diff| > {LIMIT_SIGMA:g} sigma flagged)",
        COLUMNS,
        rows,
        FORMATS,
        [[r["path"]] for r in rows],
    )
    prov = provenance.record("crosscheck", {"calibrations": list(calibrations)}, {})
    return tables.write_with_provenance(out_dir, [table], prov)
