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

To tell the plan's error from the draw of those seeds, each row also gives the
spread of the fit's first-order error (`plan.linear_error`: one Gauss-Newton step
from the truth, the plan's model) over the same seeds and over --linear-seeds
seeds (from first-seed; a step costs a fraction of a fit): where the same seeds'
linear ratio matches the fits' and the many seeds' ratio is near 1, the plan is
right and the fits' ratio is its seeds' draw; "linear vs fit" is the rms of the
fit's minus the linear error over the same seeds, in the plan's spread.
Writes --out/summary.md (and with --doc, that page's `plan` region) after each row.
"""

from __future__ import annotations

import argparse
import copy
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import docpages
from linecal import config, linefit, provenance
from linecal.tools import plan, sweeps

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("fx", "u0")
DOC_REGION = "plan"  # its generated region of the --doc page (benchmarks.docpages)
HEADER = (
    "| lens | distances mm | seeds | plan spread fx px | fit spread fx px | ratio | "
    "plan spread u0 px | fit spread u0 px | ratio | 90 % if right | "
    "linear ratio fx, u0 (same seeds) | linear vs fit fx, u0 | linear seeds | "
    "linear ratio fx, u0 | 90 % if right | plan stated fx, u0 px |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | "
    "--- | --- |"
)


def fitted(setup: plan.Setup, seed: int, fs) -> dict:
    """fx, u0 error (fit minus truth, px) of the fit of seed `seed` of the planned rig (a
    mount: the joint fit)."""
    sweeps_ = [
        plan.planned_sweep(setup, d, seed, noise_px=setup.edge_noise_px) for d in setup.distances_mm
    ]
    pairs = [s[:2] for s in sweeps_]
    if len(pairs) == 1:
        fit = linefit.fit_session(*pairs[0], fs)
    else:
        fit = linefit.fit_mount(pairs, fs)
    truth = sweeps.truth_geometry(sweeps_[0][2])
    return {q: float(fit.values[q]) - float(truth[q]) for q in QUANTITIES}


def ratio_interval(seeds: int, probability: float = 0.9) -> tuple[float, float]:
    """Where the sample-sd / sd ratio of `seeds` normal draws falls with `probability`."""
    from scipy.stats import chi2

    n, tail = seeds - 1, (1 - probability) / 2
    return math.sqrt(chi2.ppf(tail, n) / n), math.sqrt(chi2.ppf(1 - tail, n) / n)


def _sd(errors: list[dict], q: str) -> float:
    return float(np.std([e[q] for e in errors], ddof=1))


def row(setup: plan.Setup, seeds: int, fs, first_seed: int = 1, linear_seeds: int = 0) -> str:
    """One markdown row: the plan's spread against the fits' over `seeds` sessions, and
    against the first-order errors' over those and over `linear_seeds` sessions."""
    pred = plan.predict(setup)
    fits = [fitted(setup, seed, fs) for seed in range(first_seed, first_seed + seeds)]
    n_lin = max(seeds, linear_seeds)
    lin = [plan.linear_error(setup, seed) for seed in range(first_seed, first_seed + n_lin)]
    cells = []
    for q in QUANTITIES:
        spread = _sd(fits, q)
        cells += [f"{pred.spread[q]:.4g}", f"{spread:.4g}", f"{spread / pred.spread[q]:.2f}"]
    lo, hi = ratio_interval(seeds)
    cells.append(f"{lo:.2f}-{hi:.2f}")
    cells.append(", ".join(f"{_sd(lin[:seeds], q) / pred.spread[q]:.2f}" for q in QUANTITIES))
    gap = {
        q: math.sqrt(np.mean([(f[q] - e[q]) ** 2 for f, e in zip(fits, lin, strict=False)]))
        for q in QUANTITIES
    }
    cells.append(", ".join(f"{gap[q] / pred.spread[q]:.2f}" for q in QUANTITIES))
    cells.append(str(n_lin))
    cells.append(", ".join(f"{_sd(lin, q) / pred.spread[q]:.2f}" for q in QUANTITIES))
    lo, hi = ratio_interval(n_lin)
    cells.append(f"{lo:.2f}-{hi:.2f}")
    stated = pred.answer
    cells.append(f"{stated['fx']:.4g}, {stated['u0']:.4g}")
    dist = ", ".join(f"{d:g}" for d in setup.distances_mm)
    return f"| {setup.lens_key} | {dist} | {seeds} | " + " | ".join(cells) + " |"


def write_summary(a, rows, wall_s: float, argv, git: dict) -> None:
    """--out/summary.md (and --doc's region) of the rows so far, with the command and the
    commit `git` (`provenance.git_state` when the run began)."""
    args = " ".join(shlex.quote(x) for x in (sys.argv[1:] if argv is None else argv))
    text = (
        f"`python -m benchmarks.plan_spread {args}`: {a.seeds} seeds from {a.first_seed} "
        f"fitted, the first-order errors of {max(a.seeds, a.linear_seeds)}, "
        f"{a.stripes or 'the config'} stripes, {wall_s:.0f} s on the shared machine, "
        f"{docpages.summary_commit(git)}.\n\n" + HEADER + "\n" + "\n".join(rows) + "\n"
    )
    docpages.write_summary(a.out, text, a.doc, DOC_REGION)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.partition("\n\n")[0])
    p.add_argument("--lenses", nargs="+", default=["06mm", "16mm", "35mm"])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=1)
    p.add_argument("--linear-seeds", type=int, default=100)
    p.add_argument("--stripes", type=int, default=None)
    p.add_argument("--distances", choices=["one", "two", "both"], default="both")
    p.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "plan")
    p.add_argument("--doc", type=Path, default=None, help="page whose marked region to write")
    a = p.parse_args(argv)
    simulation = copy.deepcopy(config.load_config(ROOT / "config" / "config.yaml")["simulation"])
    if a.stripes:
        simulation["board"]["stripes"] = a.stripes
    fs = linefit.FitSettings(cross_validation=False)
    t0, git = time.perf_counter(), provenance.git_state(ROOT)
    print(HEADER, flush=True)
    rows = []
    for lens in a.lenses:
        d0 = float(simulation["catalog"][lens]["distance_mm"])
        plans = {"one": (d0,), "two": (d0, 2 * d0)}
        for kind in ("one", "two") if a.distances == "both" else (a.distances,):
            setup = plan.Setup.from_catalog(simulation, lens, distances_mm=plans[kind])
            rows.append(row(setup, a.seeds, fs, a.first_seed, a.linear_seeds))
            print(rows[-1], flush=True)
            write_summary(a, rows, time.perf_counter() - t0, argv, git)
    print(
        f"({a.seeds} seeds from {a.first_seed}, {a.stripes or 'the config'} stripes: "
        f"{time.perf_counter() - t0:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
