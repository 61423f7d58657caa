"""The projection difference of two calibrations across the line, with combined sigmas
(mrcal-show-projection-diff for a line camera).

    linecal-diff results/sessions/lab/s01 results/sessions/lab/s07
    linecal-diff A B --out diff.vnl --figure diff.png --points 201

Each pixel u of A is sent through A's ray into B: diff_px = u_B - u, sigma_px its
1-sigma from both covariances (exported covariance.json, else a refit of each;
--no-refit: the stated sigmas), after the one pan turn of A that fits B best (as
mrcal fits a rotation; --no-rotation: none). Prints the largest |diff| and |diff| / sigma;
writes the table (u_px diff_px sigma_px) and the figure where asked.
"""

from __future__ import annotations

from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start


def main(argv=None) -> int:
    p = parser("linecal-diff", __doc__)
    p.add_argument("a", type=Path, help="calibration.yaml or its folder")
    p.add_argument("b", type=Path, help="calibration.yaml or its folder")
    p.add_argument("--points", type=int, default=101, help="pixels across the line")
    p.add_argument("--out", type=Path, help="vnlog table u_px diff_px sigma_px")
    p.add_argument("--figure", type=Path, help="PNG of the difference and its k = 2 band")
    p.add_argument("--no-refit", action="store_true", help="the stated sigmas, no refit")
    p.add_argument("--no-rotation", action="store_true", help="no pan turn fitted (absolute rays)")
    a = p.parse_args(argv)

    def go():
        import numpy as np

        from linecal import fileio, vnlog
        from linecal.tools import handover, verify

        ca, cb = (handover.load_with_covariance(x, refit=not a.no_refit) for x in (a.a, a.b))
        d = verify.projection_diff(ca, cb, a.points, fit_rotation=not a.no_rotation)
        z = np.abs(d["diff_px"]) / d["sigma_px"]
        j, k = int(np.argmax(np.abs(d["diff_px"]))), int(np.argmax(z))
        print(
            f"largest |diff| {abs(d['diff_px'][j]):.4f} px at u = {d['u_px'][j]:.0f}; "
            f"largest |diff| / sigma {z[k]:.2f} at u = {d['u_px'][k]:.0f} "
            f"(A turned by {d['rotation_deg']:.5f} deg; "
            f"covariances: {ca.covariance_source}, {cb.covariance_source})"
        )
        if a.out:
            text = vnlog.format_table(
                {k: d[k] for k in ("u_px", "diff_px", "sigma_px")},
                comments=[f"linecal-diff {ca.path} {cb.path}: u_B - u of A's ray at u"],
            )
            fileio.write_text_atomic(a.out, text)
        if a.figure:
            verify.draw_diff(d, a.figure, f"{ca.name} -> {cb.name}")

    start(p.prog)
    return guard(go, p.prog)
