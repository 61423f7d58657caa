"""Verify (issue 24.3, "Done when"): repeats pass, a refocus and another lens fail.

    .venv/bin/python benchmarks/verify_drift.py --lenses 06mm 16mm --repeats 20 --stripes 10

Per lens of the workflow's catalog: a calibration from observation-level session 1
(`linecal.tools.sweeps`: the simulator's exact edges plus 0.03 px edge noise, the
fit's stated covariance), then `linecal.tools.verify.verify_sweep` on sessions
2 .. repeats + 1 of the same lens (each its own board, distance, pan errors and
noise), on as many sessions with fx refocused by +0.05 % (`refocus`), and on as
many of a different lens with the same label (`other`: u0 +10 px, k1 +0.008).
Prints per lens and kind how many pass, and the d2 of each (its threshold:
chi-square 99 %, 4 dof); --same-turntable as verify_sweep's option.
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


def calibration(simulation, lens_key):
    obs, meta, sim = sweeps.simulated_sweep(simulation, lens_key, 1, NOISE_PX)
    fs = linefit.FitSettings(cross_validation=False)
    fit = linefit.fit_session(obs, meta, fs)
    blank = handover.LineCalibration(
        path=f"{lens_key}/s01", kind="session", name=f"{lens_key}/s01", lens=lens_key,
        method="mrcal", lensmodel=fit.lensmodel, intrinsics=(),
        pixels=int(meta["sensor"]["pixels"]),
        names=handover.intrinsic_names(fit.lensmodel), values=(), sigmas=(), covariance=np.eye(4),
    )  # fmt: skip
    cal = verify.sweep_calibration(fit, blank, fs.systematic_pan_shapes)
    return replace(cal, path=blank.path), sim.truth["intrinsics"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm"])
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--stripes", type=int, default=None, help="stripes per session")
    p.add_argument("--kinds", nargs="+", choices=list(KINDS), default=list(KINDS))
    p.add_argument("--same-turntable", action="store_true", help="verify_sweep's option")
    a = p.parse_args(argv)
    cfg = config.load_config(ROOT / "config" / "config.yaml")
    simulation = copy.deepcopy(cfg["simulation"])
    if a.stripes:
        simulation["board"]["stripes"] = a.stripes
    t0 = time.perf_counter()
    for lens_key in a.lenses:
        cal, truth = calibration(simulation, lens_key)
        print(
            f"## {lens_key}: calibration fx {cal.fx_px:.3f} +- {cal.sigmas[0]:.3f} px "
            f"(truth {truth['fx_px']}), u0 {cal.u0_px:.3f} +- {cal.sigmas[1]:.3f} px",
            flush=True,
        )
        for kind in a.kinds:
            change = KINDS[kind]
            d2, passed = [], 0
            for i in range(2, a.repeats + 2):
                obs, meta, _ = sweeps.simulated_sweep(
                    simulation, lens_key, i, NOISE_PX, change(truth)
                )
                v = verify.verify_sweep(cal, obs, meta, same_turntable=a.same_turntable)
                d2.append(v.d2)
                passed += v.passed
            print(
                f"{lens_key} {kind}: {passed} of {a.repeats} pass; d2 median "
                f"{np.median(d2):.2f}, max {np.max(d2):.2f} (threshold {v.threshold:.2f})",
                flush=True,
            )
            print("  d2: " + " ".join(f"{x:.2f}" for x in d2), flush=True)
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
