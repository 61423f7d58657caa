"""Plan (issue 24.1, "Done when"): the fit's spread over simulated sessions against the plan.

    .venv/bin/python benchmarks/plan_spread.py --lenses 06mm 16mm 35mm --seeds 20 --stripes 4

Per catalog lens, with one board distance (the catalog's) and with two (it and
twice it, one mount): `linecal.tools.plan.predict` at the planned rig, then
--seeds sessions of that rig (`plan.planned_sweep`: each its own draws of board
distance, yaw, alignment, pan errors, periodic turntable phase and 0.03 px edge
noise) fitted as the workflow fits them (`linefit.fit_session`, or
`linefit.fit_mount` of each seed's pair). Prints, as markdown table rows, the
standard deviation of the fitted fx and u0 over the seeds against the plan's
predicted spread (`Prediction.spread`) and their ratio, and the sigma the plan
says the fit will state (`stated`: with the systematic turntable allowance, not
a spread); the issue asks for spread ratios within 1.3. The ratio's own 1-sigma
from --seeds draws is about 1 / sqrt(2 (seeds - 1)), 16 % at 20: the "90 % if
right" column is the interval a ratio falls in 90 % of the time when the plan is
exactly right (sqrt of the chi-square 5 % and 95 % quantiles of seeds - 1 dof over
seeds - 1; [0.73, 1.26] at 20 seeds, so 1.3x is about that interval). --first-seed
takes further seeds (the simulated sessions first-seed .. first-seed + seeds - 1).
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from pathlib import Path

import numpy as np

from linecal import config, linefit
from linecal.tools import plan

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("fx", "u0")
HEADER = (
    "| lens | distances mm | seeds | plan spread fx px | fit spread fx px | ratio | "
    "plan spread u0 px | fit spread u0 px | ratio | 90 % if right | plan stated fx, u0 px |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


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
    return {q: float(fit.values[q]) for q in QUANTITIES}


def ratio_interval(seeds: int, probability: float = 0.9) -> tuple[float, float]:
    """Where the sample-sd / sd ratio of `seeds` normal draws falls with `probability`."""
    from scipy.stats import chi2

    n, tail = seeds - 1, (1 - probability) / 2
    return math.sqrt(chi2.ppf(tail, n) / n), math.sqrt(chi2.ppf(1 - tail, n) / n)


def row(setup: plan.Setup, seeds: int, fs, first_seed: int = 1) -> str:
    """One markdown row: the plan's spread against the fits' over `seeds` sessions."""
    pred = plan.predict(setup)
    fits = [fitted(setup, seed, fs) for seed in range(first_seed, first_seed + seeds)]
    cells = []
    for q in QUANTITIES:
        spread = float(np.std([f[q] for f in fits], ddof=1))
        cells += [f"{pred.spread[q]:.4g}", f"{spread:.4g}", f"{spread / pred.spread[q]:.2f}"]
    lo, hi = ratio_interval(seeds)
    cells.append(f"{lo:.2f}-{hi:.2f}")
    stated = pred.answer
    cells.append(f"{stated['fx']:.4g}, {stated['u0']:.4g}")
    dist = ", ".join(f"{d:g}" for d in setup.distances_mm)
    return f"| {setup.lens_key} | {dist} | {seeds} | " + " | ".join(cells) + " |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm", "35mm"])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--stripes", type=int, default=None)
    p.add_argument("--distances", choices=["one", "two", "both"], default="both")
    a = p.parse_args(argv)
    simulation = copy.deepcopy(config.load_config(ROOT / "config" / "config.yaml")["simulation"])
    if a.stripes:
        simulation["board"]["stripes"] = a.stripes
    fs = linefit.FitSettings(cross_validation=False)
    t0 = time.perf_counter()
    print(HEADER, flush=True)
    for lens in a.lenses:
        d0 = float(simulation["catalog"][lens]["distance_mm"])
        plans = {"one": (d0,), "two": (d0, 2 * d0)}
        for kind in ("one", "two") if a.distances == "both" else (a.distances,):
            setup = plan.Setup.from_catalog(simulation, lens, distances_mm=plans[kind])
            print(row(setup, a.seeds, fs, a.first_seed), flush=True)
    print(
        f"({a.seeds} seeds from {a.first_seed}, {a.stripes or 'the config'} stripes: "
        f"{time.perf_counter() - t0:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
