"""Verify a lens: predict a new sweep from a calibration with its intrinsics held.

    linecal-verify results/sessions/lab/s01 data/lab/s07             # a new session folder
    linecal-verify results/mounts/m01 data/lab/s07 --json verify.json
    linecal-verify CAL SESSION --observations results/sessions/lab/s07/observations.vnl.gz

SESSION is a session folder (session.yaml, captures.png, turntable.vnl): its edges
are extracted as the workflow's edge stage does (default edge settings), unless
--observations names its observations.vnl(.gz) already. The sweep is fitted
(its geometry and its own intrinsics), then its geometry again with the
calibration's intrinsics held; PASS where the two sets of intrinsics agree
within their combined stated covariance (any change: d2, chi-square of 4 dof;
a refocus: z2 of fx alone, 1 dof; 1 % false alarms in all). Exit status 0 on
PASS, 3 on FAIL, 1 on an error. The calibration's full covariance comes from
its export (linecal-export) or a refit of its inputs (--no-refit: the stated
sigmas alone). On the same turntable (its smooth error unchanged) only the fits'
own covariances are combined: the stated allowance for a systematic turntable
error then cancels, and a refocus far below it is caught. That is the default
where the calibration's session.yaml and SESSION's name the same turntable
(`extra: {turntable: NAME}`) or, else, the same mount.id; --same-turntable and
--other-turntable decide it instead. The verdict prints the smallest refocus
(fx change) the comparison catches 95 % of the time and the chance it catches one
of --refocus-pct (default 0.05 %); where that is below 95 % a PASS reads "PASS,
power limited" and says by how much, and (on another turntable) what the
calibration's own turntable would resolve.
"""

from __future__ import annotations

import json
from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start

FAIL_STATUS = 3


def sweep_observations(session_dir: Path, observations: Path | None):
    """(obs, meta) of the new sweep: read, or extracted as the edge stage does."""
    from linecal import session
    from linecal.workflow import steps

    s = session.load_session_files(
        session_dir / "session.yaml",
        session_dir / "captures.png",
        session_dir / "turntable.vnl",
    )
    meta = {**s.meta, "sensor": {**s.meta["sensor"], "image_center_px": s.u_m_px}}
    if observations is not None:
        return steps.read_observations(observations), meta
    return steps.session_edges(s)[1], meta


def main(argv=None) -> int:
    p = parser("linecal-verify", __doc__)
    p.add_argument("calibration", type=Path, help="calibration.yaml or its folder")
    p.add_argument("session", type=Path, help="the new sweep's session folder")
    p.add_argument("--observations", type=Path, help="its observations.vnl(.gz), if extracted")
    p.add_argument("--json", type=Path, help="write the verdict and its numbers here")
    p.add_argument("--no-refit", action="store_true", help="the stated sigmas, no refit")
    rig = p.add_mutually_exclusive_group()
    rig.add_argument(
        "--same-turntable",
        dest="same_turntable",
        action="store_const",
        const=True,
        help="the turntable's systematic allowance common to both (it cancels)",
    )
    rig.add_argument(
        "--other-turntable",
        dest="same_turntable",
        action="store_const",
        const=False,
        help="each one's systematic allowance in (default unless both name one turntable)",
    )
    p.add_argument(
        "--refocus-pct",
        type=float,
        default=None,
        help="the fx change (%%) whose detection the verdict states (default 0.05)",
    )
    a = p.parse_args(argv)

    def go():
        from linecal import fileio
        from linecal.tools import handover, verify

        cal = handover.load_with_covariance(a.calibration, refit=not a.no_refit)
        obs, meta = sweep_observations(a.session, a.observations)
        v = verify.verify_sweep(
            cal,
            obs,
            meta,
            same_turntable=a.same_turntable,
            calibration_rig=verify.calibration_rig(cal),
            refocus_pct=verify.REFOCUS_PCT if a.refocus_pct is None else a.refocus_pct,
        )
        print(v.summary())
        if a.json:
            doc = {"session": str(a.session), **v.to_dict()}
            fileio.write_text_atomic(a.json, json.dumps(fileio.to_plain(doc), indent=1) + "\n")
        return 0 if v.passed else FAIL_STATUS

    start(p.prog)
    return guard(go, p.prog)
