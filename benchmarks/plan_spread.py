"""Plan (issue 24.1, "Done when"): the fit's spread over simulated sessions against the plan.

    .venv/bin/python benchmarks/plan_spread.py --lenses 06mm 16mm 35mm --seeds 20 --stripes 10

Per catalog lens, with one board distance (the catalog's) and with two (it and
twice it, one mount): `linecal.tools.plan.predict` at the planned rig, then
--seeds sessions of that rig (`plan.planned_sweep`: each its own draws of board,
distance, pan errors, 0.03 px edge noise) fitted as the workflow fits them
(`linefit.fit_session`, or `linefit.fit_mount` of each seed's pair). Prints the
standard deviation of the fitted fx and u0 over the seeds against the plan's
bound (the simulator's turntable has no systematic error, so the bound, not the
stated sigma, is the spread to expect) and their ratio; the issue asks for
ratios within 1.3 (the ratio's own 1-sigma from --seeds draws is about
1 / sqrt(2 (seeds - 1)), 16 % at 20).
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np

from linecal import config, linefit
from linecal.tools import plan

ROOT = Path(__file__).resolve().parents[1]


def fitted(setup: plan.Setup, seed: int, fs) -> dict:
    """fx, u0 of the fit of seed `seed` of the planned rig (a mount: the joint fit)."""
    pairs = [
        plan.planned_sweep(setup, d, seed, noise_px=setup.edge_noise_px)[:2]
        for d in setup.distances_mm
    ]
    if len(pairs) == 1:
        fit = linefit.fit_session(*pairs[0], fs)
    else:
        fit = linefit.fit_mount(pairs, fs)
    return {q: float(fit.values[q]) for q in ("fx", "u0")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm", "35mm"])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--stripes", type=int, default=None)
    p.add_argument("--distances", choices=["one", "two", "both"], default="both")
    a = p.parse_args(argv)
    simulation = copy.deepcopy(config.load_config(ROOT / "config" / "config.yaml")["simulation"])
    if a.stripes:
        simulation["board"]["stripes"] = a.stripes
    fs = linefit.FitSettings(cross_validation=False)
    t0 = time.perf_counter()
    print(
        "lens | distances mm | seeds | bound fx px | spread fx px | ratio | "
        "bound u0 px | spread u0 px | ratio"
    )
    for lens in a.lenses:
        d0 = float(simulation["catalog"][lens]["distance_mm"])
        plans = {"one": (d0,), "two": (d0, 2 * d0)}
        for kind in ("one", "two") if a.distances == "both" else (a.distances,):
            setup = plan.Setup.from_catalog(simulation, lens, distances_mm=plans[kind])
            pred = plan.predict(setup)
            bound = pred.mount if pred.mount is not None else pred.sessions[0]["bound"]
            rows = [fitted(setup, seed, fs) for seed in range(1, a.seeds + 1)]
            cells = []
            for q in ("fx", "u0"):
                spread = float(np.std([r[q] for r in rows], ddof=1))
                cells += [f"{bound[q]:.4g}", f"{spread:.4g}", f"{spread / bound[q]:.2f}"]
            dist = ", ".join(f"{d:g}" for d in plans[kind])
            print(f"{lens} | {dist} | {a.seeds} | " + " | ".join(cells), flush=True)
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
