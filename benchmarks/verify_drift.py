"""Verify (issue 24.3, "Done when"): repeats pass, a refocus and another lens fail.

    .venv/bin/python benchmarks/verify_drift.py --cells 06mm:10 16mm:10 16mm:6 --sessions 8 \
        --doc docs/tools.md

Per lens of the workflow's catalog, --sessions observation-level sessions of each
kind (`linecal.tools.sweeps`: the simulator's exact edges plus 0.03 px edge noise;
each session its own board distance, yaw, alignment, pan errors and noise, all on
the simulator's one turntable), each fitted once with its stated and free
covariance (`verify.sweep_calibration`): `repeat` (the lens as catalogued),
`refocus` (fx +0.05 %) and `other` (a different lens of the same label: u0 +10
px, k1 +0.008). Every repeat session is a calibration in turn and
`linecal.tools.verify.compare` judges it against every other repeat (the pairs
i < j), every refocus and every other-lens session: the pass rate over
calibrations and sweeps both drawn, not over one calibration's luck. Once with
the turntable taken as the same (the default where both sessions name it: the
systematic allowance cancels) and once as another (each stated covariance whole).

Per cell (lens and stripes a session; the built-in data's sessions have the
simulation block's board.stripes, 10), kind and turntable it prints (markdown
rows) how many pass verify (both its tests: d2 and the refocus z2, each at half
the 1 % false-alarm rate), how many would pass the 4-dof d2 alone at 99 % (the
test before the refocus test was added), the median d2, the pass rate the
covariances predict for the true change (`detection_probability`, averaged over
the pairs), the smallest refocus verify catches 95 % of the time
(`smallest_detected`, median over the pairs, px and % of fx), the probability of
catching a +0.05 % refocus that verify states (`Verification.refocus_caught`, mean
over the pairs) and how many of the passing pairs verify said had limited power
(`power_limited`: that refocus caught less than 95 % of the time). Writes the table
to --out/summary.md (with the command and commit) and, with --doc, into that
page's generated region `verify` (benchmarks.docpages).
"""

from __future__ import annotations

import argparse
import copy
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks import docpages
from linecal import config, linefit, provenance
from linecal.tools import handover, sweeps, verify

ROOT = Path(__file__).resolve().parents[1]
NOISE_PX = 0.03
KINDS = {  # what a verified session's lens is, from the calibrated lens's truth t
    "repeat": lambda t: None,
    "refocus": lambda t: {"fx_px": t["fx_px"] * (1 + verify.REFOCUS_PCT / 100)},  # +0.05 %
    "other": lambda t: {"u0_px": t["u0_px"] + 10, "k1": t["k1"] + 0.008},  # another lens
}
TRUTH_KEYS = {"fx": "fx_px", "u0": "u0_px", "k1": "k1", "k2": "k2"}
DOC_REGION = "verify"  # its generated region of the --doc page (benchmarks.docpages)
HEADER = (
    "| lens | stripes | kind | turntable | pass | pass, d2 alone | d2 median | predicted pass | "
    "refocus caught 95 %, px (% of fx) | +0.05 % refocus caught, stated | "
    "passes said power limited |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def fitted(simulation, lens_key: str, index: int, lens) -> tuple:
    """(LineCalibration of the session's fit, its true intrinsics as a vector)."""
    obs, meta, sim = sweeps.simulated_sweep(simulation, lens_key, index, NOISE_PX, lens)
    fs = linefit.FitSettings(cross_validation=False)
    fit = linefit.fit_session(obs, meta, fs)
    names = handover.intrinsic_names(fit.lensmodel)
    blank = handover.LineCalibration(
        path=f"{lens_key}/s{index:02d}", kind="session", name=f"{lens_key}/s{index:02d}",
        lens=lens_key, method="mrcal", lensmodel=fit.lensmodel, intrinsics=(),
        pixels=int(meta["sensor"]["pixels"]), names=names, values=(), sigmas=(),
        covariance=np.eye(len(names)),
    )  # fmt: skip
    cal = replace(verify.sweep_calibration(fit, blank, fs.systematic_pan_shapes), path=blank.path)
    truth = sim.truth["intrinsics"]
    return cal, np.array([float(truth[TRUTH_KEYS[n]]) for n in names])


def judged(pairs, same: bool) -> dict:
    """pass count, d2 median, mean predicted pass rate, median smallest refocus over pairs
    ((calibration, truth), (sweep, truth))."""
    out = {"n": 0, "pass": 0, "pass_d2": 0, "d2": [], "predicted": [], "smallest": []}
    out |= {"power": [], "limited": 0}
    d2_alone = verify.chi2_quantile(verify.QUANTILE, len(TRUTH_KEYS))
    for (cal, t_cal), (mine, t_mine) in pairs:
        v = verify.compare(cal, mine, same_turntable=same)
        C = cal.covariance_free + mine.covariance_free if same else cal.covariance + mine.covariance
        out["n"] += 1
        out["pass"] += v.passed
        out["pass_d2"] += v.d2 <= d2_alone
        out["d2"].append(v.d2)
        out["predicted"].append(1 - verify.detection_probability(t_mine - t_cal, C))
        out["smallest"].append(v.smallest_fx_px)
        out["power"].append(v.refocus_caught)
        out["limited"] += v.passed and v.power_limited
    return out


def cell_rows(simulation, lens_key: str, stripes: int, n: int) -> list[str]:
    """The markdown rows of one lens at `stripes` stripes a session, n sessions a kind."""
    simulation = copy.deepcopy(simulation)
    simulation["board"]["stripes"] = stripes
    truth = simulation["catalog"][lens_key]
    fits = {
        kind: [fitted(simulation, lens_key, 1 + k * n + i, change(truth)) for i in range(n)]
        for k, (kind, change) in enumerate(KINDS.items())
    }
    reps = fits["repeat"]
    pairs = {
        "repeat": [(reps[i], reps[j]) for i in range(n) for j in range(i + 1, n)],
        "refocus": [(c, s) for c in reps for s in fits["refocus"]],
        "other": [(c, s) for c in reps for s in fits["other"]],
    }
    fx = float(truth["fx_px"])
    rows = []
    for same in (True, False):
        for kind in KINDS:
            r = judged(pairs[kind], same)
            small = float(np.median(r["smallest"]))
            rows.append(
                f"| {lens_key} | {stripes} | {kind} | {'same' if same else 'other'} | "
                f"{r['pass']} of {r['n']} | {r['pass_d2']} of {r['n']} | "
                f"{np.median(r['d2']):.3g} | {np.mean(r['predicted']):.2f} | "
                f"{small:.3g} ({100 * small / fx:.3g} %) | {np.mean(r['power']):.2f} | "
                f"{r['limited']} of {r['pass']} |"
            )
            print(rows[-1], flush=True)
    return rows


def write_summary(a, rows, cells_done: str, wall_s: float, argv, git: dict) -> None:
    """--out/summary.md (and --doc's region) of the rows so far, with command and the
    commit `git` (`provenance.git_state` when the run began)."""
    args = " ".join(shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    text = (
        f"`python -m benchmarks.verify_drift {args}` ({cells_done}): {a.sessions} sessions "
        f"of each kind a cell, {wall_s:.0f} s on the shared machine, "
        f"{docpages.summary_commit(git)}.\n\n" + HEADER + "\n" + "\n".join(rows) + "\n"
    )
    docpages.write_summary(a.out, text, a.doc, DOC_REGION)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument(
        "--cells", nargs="+", default=None, help="LENS:STRIPES, e.g. 16mm:10 (default: --lenses)"
    )
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm"])
    p.add_argument("--sessions", type=int, default=10, help="sessions of each kind")
    p.add_argument("--stripes", type=int, default=None, help="stripes per session (--lenses)")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "verify")
    p.add_argument("--doc", type=Path, default=None, help="page whose marked region to write")
    a = p.parse_args(argv)
    cfg = config.load_config(ROOT / "config" / "config.yaml")
    simulation = copy.deepcopy(cfg["simulation"])
    default_stripes = int(a.stripes or simulation["board"]["stripes"])
    cells = [c.split(":") for c in a.cells] if a.cells else [[k] for k in a.lenses]
    cells = [(c[0], int(c[1]) if len(c) > 1 else default_stripes) for c in cells]
    t0, git = time.perf_counter(), provenance.git_state(ROOT)
    print(HEADER, flush=True)
    rows = []
    for done, (lens_key, stripes) in enumerate(cells, start=1):
        rows += cell_rows(simulation, lens_key, stripes, a.sessions)
        write_summary(a, rows, f"{done} of {len(cells)} cells", time.perf_counter() - t0, argv, git)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
