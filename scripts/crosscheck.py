"""Cross-check the paper's method against the generalised mrcal fit, per session.

    python scripts/crosscheck.py --calibration results/sessions/*/*/*/calibration.yaml \
        --out results/tables

Writes crosscheck.{csv,md}: per session, paper minus mrcal for fx, u0 and the
distortion displacement at the sensor end farther from u0, each also in units
of the combined 1-sigma (both methods' sigmas in quadrature), and a verdict. A
session whose estimates differ by more than 3 sigma is flagged, with the likely
cause named where the fit can tell: a projection-centre offset from the pan
axis (which the paper assumes away), outliers, or a lens model too poor for the
lens (residuals above the noise).
"""

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np

from linecal import LinecalError, paper, provenance, session
from linecal.tables import Table, write_tables
from linecal.workflow import stage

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


def _paper_displacement_sigma(block: dict, u_edge: float) -> float:
    """1-sigma of the paper's distortion displacement at u_edge, from its covariance."""
    cov = block.get("covariance_fx_u0_k1_k2")
    if cov is None:
        return math.nan
    p0 = np.array([block["fx_px"], block["u0_px"], block["k1"], block["k2"]])
    steps = np.array([1e-3, 1e-3, 1e-6, 1e-6])
    grad = np.array(
        [
            (
                paper.displacement_px(u_edge, *(p0 + h * e))
                - paper.displacement_px(u_edge, *(p0 - h * e))
            )
            / (2 * h)
            for h, e in zip(steps, np.eye(4), strict=True)
        ]
    )
    return float(np.sqrt(grad @ np.asarray(cov) @ grad))


def likely_cause(m: dict) -> str:
    """What the fit can tell about a disagreement."""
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


def crosscheck_row(cal: dict, path) -> dict:
    p, m = cal.get("paper"), cal.get("mrcal")
    if not p or not m:
        raise LinecalError(path, "no paper or no mrcal block", "rerun the workflow for it")
    band = m["distortion_band"]
    u_band = np.asarray(band["u_px"])
    # the sensor end farther from the principal point: where distortion is largest
    k = 0 if abs(u_band[0] - m["u0_px"]) > abs(u_band[-1] - m["u0_px"]) else -1
    u_edge = float(u_band[k])
    d_paper = float(paper.displacement_px(u_edge, p["fx_px"], p["u0_px"], p["k1"], p["k2"]))
    d_mrcal = float(band["displacement_px"][k])
    row = {
        "lens": cal["lens"],
        "session": cal["session"],
        "path": cal["session_path"],
        "edge_u_px": u_edge,
        "distortion_paper_px": d_paper,
        "distortion_mrcal_px": d_mrcal,
    }
    sig = {
        "fx": math.hypot(p.get("fx_sigma_px", 0.0), m["fx_sigma_px"]),
        "u0": math.hypot(p.get("u0_sigma_px", 0.0), m["u0_sigma_px"]),
        "distortion": math.hypot(_paper_displacement_sigma(p, u_edge), band["sigma_px"][k]),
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
    worst = max(abs(row[f"{q}_diff_sigma"]) for q in ("fx", "u0", "distortion"))
    if not p.get("converged", True):
        row["verdict"] = "paper did not converge (outside Section 3.3's range): mrcal only"
    elif not worst > LIMIT_SIGMA:  # NaN sigmas count as agreement only if nothing else differs
        row["verdict"] = "agree"
    else:
        row["verdict"] = f"DIFFER ({worst:.1f} sigma): {likely_cause(m)}"
    return row


def run(calibrations, out_dir, log_path=None):
    log = stage.start("crosscheck", log_path)
    rows = []
    for c in calibrations:
        cal = session.read_yaml_mapping(c, "calibration.yaml")
        rows.append(crosscheck_row(cal, c))
    rows.sort(key=lambda r: r["path"])
    flagged = [r for r in rows if r["verdict"] != "agree"]
    for r in flagged:
        log.warning("%s: %s", r["path"], r["verdict"])
    log.info("%d sessions, %d flagged", len(rows), len(flagged))
    table = Table(
        "crosscheck",
        f"Paper minus mrcal, in px and in combined sigmas (|diff| > {LIMIT_SIGMA:g} sigma flagged)",
        COLUMNS,
        rows,
        FORMATS,
        [[r["path"]] for r in rows],
    )
    prov = provenance.record("crosscheck", {"calibrations": list(calibrations)}, {})
    for path in write_tables(out_dir, [table]):
        provenance.write_sidecar(
            path,
            prov,
            extra={"rows": [{"row": i, "sessions": s} for i, s in enumerate(table.sources)]},
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calibration", nargs="+", required=True, help="calibration.yaml files")
    p.add_argument("--out", required=True, help="output folder")
    a = p.parse_args(argv)
    return stage.main_guard(lambda: run(a.calibration, a.out), "crosscheck")


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            list(sm.input.calibrations), Path(sm.output.csv).parent, stage.snakemake_log(sm)
        ),
        "crosscheck",
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
