"""Hand a calibration over: pixel-to-angle table, resampling look-up table, OpenCV YAML,
covariance JSON (linecal.tools.handover).

    linecal-export results/sessions/synthetic/16mm/s01          # or .../calibration.yaml
    linecal-export results/mounts/16mm-mount-m01 --out /tmp/m01
    linecal-export results/sessions/lab/s03 --no-refit          # fast: diagonal covariance

Writes OUT (default: the calibration's folder/handover) / pixel_to_angle.vnl,
resample_lut.vnl, opencv.yaml and covariance.json and prints their paths. The
full covariance comes from the fit's intrinsics_covariance.json (written by the
workflow's fit), else from a refit of the fit's own inputs (run it from the
folder the workflow ran in; tens of seconds per session); with --no-refit and
no such file, or for a result of the paper's method, the stated sigmas as a
diagonal.
Afterwards `linecal.load(FOLDER)` reads the covariance from there.
"""

from __future__ import annotations

from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start


def main(argv=None) -> int:
    p = parser("linecal-export", __doc__)
    p.add_argument("calibration", type=Path, help="calibration.yaml or its folder")
    p.add_argument("--out", type=Path, help="output folder (default: <its folder>/handover)")
    p.add_argument("--no-refit", action="store_true", help="diagonal covariance, no refit")
    a = p.parse_args(argv)

    def go():
        from linecal.tools import handover

        cal = handover.load(a.calibration)  # the fit's covariance file where present
        if not a.no_refit and cal.covariance_source == "diagonal":
            cal = handover.with_refit_covariance(cal)
        out = a.out or Path(cal.path).parent / handover.EXPORT_DIR
        for path in handover.write_exports(cal, out).values():
            print(path)
        print(f"covariance: {cal.covariance_source}")

    start(p.prog)
    return guard(go, p.prog)
