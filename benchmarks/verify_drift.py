"""Verify (issue 24.3, "Done when"): repeats pass, a refocus and another lens fail.

    .venv/bin/python benchmarks/verify_drift.py --lenses 06mm 16mm --sessions 10 --stripes 6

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

Per lens, kind and turntable it prints (markdown rows) how many pass, the median
d2 (threshold: chi-square 99 %, 4 dof, 13.28), the pass rate the covariances
predict for the true change (the noncentral chi-square, `detection_probability`,
averaged over the pairs) and the smallest refocus verify catches 95 % of the
time (`smallest_detected`, median over the pairs, px and % of fx).
"""

from __future__ import annotations

import argparse
import copy
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from linecal import config, linefit
from linecal.tools import handover, sweeps, verify

ROOT = Path(__file__).resolve().parents[1]
NOISE_PX = 0.03
KINDS = {  # what a verified session's lens is, from the calibrated lens's truth t
    "repeat": lambda t: None,
    "refocus": lambda t: {"fx_px": t["fx_px"] * 1.0005},  # fx +0.05 %
    "other": lambda t: {"u0_px": t["u0_px"] + 10, "k1": t["k1"] + 0.008},  # another lens
}
TRUTH_KEYS = {"fx": "fx_px", "u0": "u0_px", "k1": "k1", "k2": "k2"}
HEADER = (
    "| lens | kind | turntable | pass | d2 median | predicted pass | "
    "refocus caught 95 %, px (% of fx) |\n| --- | --- | --- | --- | --- | --- | --- |"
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
    out = {"n": 0, "pass": 0, "d2": [], "predicted": [], "smallest": []}
    for (cal, t_cal), (mine, t_mine) in pairs:
        v = verify.compare(cal, mine, same_turntable=same)
        C = cal.covariance_free + mine.covariance_free if same else cal.covariance + mine.covariance
        out["n"] += 1
        out["pass"] += v.passed
        out["d2"].append(v.d2)
        out["predicted"].append(1 - verify.detection_probability(t_mine - t_cal, C, v.threshold))
        out["smallest"].append(v.smallest_fx_px)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm"])
    p.add_argument("--sessions", type=int, default=10, help="sessions of each kind")
    p.add_argument("--stripes", type=int, default=None, help="stripes per session")
    a = p.parse_args(argv)
    cfg = config.load_config(ROOT / "config" / "config.yaml")
    simulation = copy.deepcopy(cfg["simulation"])
    if a.stripes:
        simulation["board"]["stripes"] = a.stripes
    t0 = time.perf_counter()
    print(HEADER, flush=True)
    n = a.sessions
    for lens_key in a.lenses:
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
        for same in (True, False):
            for kind in KINDS:
                r = judged(pairs[kind], same)
                small = float(np.median(r["smallest"]))
                print(
                    f"| {lens_key} | {kind} | {'same' if same else 'other'} | "
                    f"{r['pass']} of {r['n']} | {np.median(r['d2']):.3g} | "
                    f"{np.mean(r['predicted']):.2f} | {small:.3g} ({100 * small / fx:.3g} %) |",
                    flush=True,
                )
    print(f"({n} sessions of each kind, {a.stripes or 'the config'} stripes: "
          f"{time.perf_counter() - t0:.0f} s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
