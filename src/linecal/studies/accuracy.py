"""The accuracy benchmark: three methods on the same synthetic data, against the truth
and against the Cramer-Rao bound.

    for sc in scenarios(bench):                       # the config's benchmarks.accuracy
        rows += run_scenario(simulation, bench, sc, settings)
    summary = summarise(rows)                          # one row per scenario and method

A scenario is a lens of the simulator's catalog, an edge-noise level, the
projection centre's offset in front of the pan axis (c_z, mm) and the sweep
stride (turntable steps between captures). Each seed is one session made
by `linecal.simulate` (the default rig: ten stripes, the paper's 0.0129 deg
turntable with 0.0003 deg random error) and observed by `linecal.obsim`
(`data: observations`); the baseline scenario of each lens is also rendered
and run through the edge stage (`data: rendered`) to check that the
observation-level model predicts the real pipeline. Methods, on the same data:

- `paper_published`: the paper's solver (eqs. 5-11, 16) on pixel-level edges,
  each crossing at the nearest capture (the paper as published);
- `paper_subpixel`: the same solver on linecal's sub-pixel edges and
  crossings interpolated between captures;
- `mrcal`: the generalised fit (`linecal.linefit`) of every observation,
  started, as in the workflow, from `paper_subpixel`.

Bounds (`linefit.cramer_rao_bound`, at the truth, with the simulator's noise):
`crb_*` for the fit's model (its free parameters: the offset included where
it fits it) and `crb_axis_*` with the projection centre held on the axis (the
paper's model: the bound of an estimator that knows c = 0).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from linecal import config, lensmodel, linefit, paper, provenance, simulate, tables
from linecal import edges as edges_mod
from linecal.errors import LinecalError
from linecal.studies import obsim
from linecal.studies.design import Scenario, is_baseline, scenarios

LOG = logging.getLogger(__name__)
METHODS = ("paper_published", "paper_subpixel", "mrcal")
# the edge variant (linecal.edges.EDGE_VARIANTS) of each paper method, in run order
PAPER_VARIANTS = {"paper_published": "pixel", "paper_subpixel": "subpixel"}
SCENARIO_COLUMNS = (
    "scenario",
    "data",
    "lens",
    "focal_mm",
    "noise",
    "edge_noise_px",
    "offset_mm",
    "stride",
)
ROW_COLUMNS = (
    *SCENARIO_COLUMNS,
    "seed",
    "method",
    "converged",
    "failure",
    "fx_err_px",
    "u0_err_px",
    "k1_err",
    "k2_err",
    "distortion_err_px",
    "fx_sigma_px",
    "u0_sigma_px",
    "crb_fx_px",
    "crb_u0_px",
    "crb_axis_fx_px",
    "crb_axis_u0_px",
    "c_z_mm",
    "held",
    "n_obs",
    "n_edges",
)
SUMMARY_COLUMNS = (
    *SCENARIO_COLUMNS,
    "method",
    "runs",
    "converged",
    "used",
    "held",
    "fx_err_mean_px",
    "fx_err_sd_px",
    "fx_err_rms_px",
    "fx_err_rms_pct",
    "fx_err_sd_um",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "u0_err_rms_px",
    "u0_err_sd_um",
    "distortion_err_mean_px",
    "distortion_err_max_px",
    "fx_sigma_mean_px",
    "u0_sigma_mean_px",
    "fx_sd_over_sigma",
    "u0_sd_over_sigma",
    "crb_fx_px",
    "crb_u0_px",
    "crb_axis_fx_px",
    "crb_axis_u0_px",
    "fx_sd_over_crb",
    "fx_sd_over_crb_lo95",
    "fx_sd_over_crb_hi95",
    "u0_sd_over_crb",
    "fx_sd_over_crb_axis",
)


def session_for(simulation: Mapping, bench: Mapping, sc: Scenario, seed: int):
    """(spec, seed sequence) of seed `seed` of scenario `sc`: the catalog lens with the
    scenario's stride and offset; seeds are shared by scenarios of the same lens
    (common random numbers: factor effects are not masked by seed-to-seed spread)."""
    sim_cfg = {**simulation, "seed": int(bench["seed"])}
    spec, seeds = simulate.session_spec(sim_cfg, sc.lens, seed)
    spec["turntable"] = {**spec["turntable"], "sweep_stride_steps": sc.stride}
    spec["geometry"] = {**spec["geometry"], "axis_offset_mm": [0.0, sc.offset_mm]}
    return spec, seeds


def _meta(sim) -> dict:
    meta = {**sim.meta, "sensor": dict(sim.meta["sensor"])}
    meta["sensor"]["image_center_px"] = (int(meta["sensor"]["pixels"]) - 1) / 2
    return meta


def _estimate_row(truth, pixels, fx, u0, k1, k2, fx_sigma, u0_sigma) -> dict:
    return {
        "fx_err_px": fx - truth["fx"],
        "u0_err_px": u0 - truth["u0"],
        "k1_err": k1 - truth["k1"],
        "k2_err": k2 - truth["k2"],
        "distortion_err_px": lensmodel.displacement_error_px(
            pixels, (fx, u0, k1, k2), (truth["fx"], truth["u0"], truth["k1"], truth["k2"])
        ),
        "fx_sigma_px": fx_sigma,
        "u0_sigma_px": u0_sigma,
    }


def _problem(e: Exception) -> str:
    """The problem of a failure, without the fix (a LinecalError carries both)."""
    return e.problem if isinstance(e, LinecalError) else str(e)


def run_paper(edge_table, method, u_m, truth, pixels, solver: paper.PaperSettings) -> dict:
    """One paper variant on an edge table; failures become converged False + a reason."""
    u_col, theta_col = edges_mod.EDGE_VARIANTS[PAPER_VARIANTS[method]]
    use = edges_mod.solver_edges(edge_table, PAPER_VARIANTS[method])
    u_px, theta = edge_table[u_col][use], np.radians(edge_table[theta_col][use])
    row = {"method": method, "n_edges": int(use.sum())}
    try:
        sol = paper.solve_paper(u_px, theta, u_m, solver)
    except (LinecalError, ValueError, np.linalg.LinAlgError) as e:
        return {**row, "converged": False, "failure": _problem(e)}
    row["converged"] = bool(sol.converged)
    row["failure"] = "" if sol.converged else f"did not converge: {sol.message}"
    try:
        with np.errstate(invalid="ignore"):  # a non-positive variance: sigma NaN
            unc = paper.paper_uncertainty(u_px, theta, u_m, sol)
    except np.linalg.LinAlgError:  # too few edges for the four unknowns
        unc = {"fx_sigma_px": math.nan, "u0_sigma_px": math.nan}
    row.update(
        _estimate_row(
            truth,
            pixels,
            sol.fx_px,
            sol.u0_px,
            sol.k1,
            sol.k2,
            unc["fx_sigma_px"],
            unc["u0_sigma_px"],
        )
    )
    row["solution"] = sol.to_dict()
    return row


def run_fit(obs, meta, initial, truth, pixels, settings: linefit.FitSettings) -> dict:
    """The generalised fit; failures become converged False + a reason."""
    row = {"method": "mrcal", "n_obs": int(np.asarray(obs["u_px"]).size)}
    try:
        fit = linefit.fit_session(obs, meta, settings, initial=initial)
    except (LinecalError, ValueError, np.linalg.LinAlgError) as e:
        return {**row, "converged": False, "failure": _problem(e)}
    v, s = fit.values, fit.sigmas
    row.update(_estimate_row(truth, pixels, v["fx"], v["u0"], v["k1"], v["k2"], s["fx"], s["u0"]))
    row.update(
        converged=bool(fit.converged),
        failure="" if fit.converged else f"did not converge: {fit.message}",
        c_z_mm=v["c_z"],
        held=" ".join(sorted(fit.held)),
        free_names=fit.free_names,
        psi_free=fit.psi_free,
        noise_fit_px=fit.noise_px,
    )
    return row


def _bound(obs, meta, truth, noise_px, free, settings, psi_free=None) -> dict:
    """linefit.cramer_rao_bound (the fit's layout when given), NaN where singular."""
    try:
        return linefit.cramer_rao_bound(obs, meta, truth, noise_px, free, settings, psi_free)
    except (np.linalg.LinAlgError, LinecalError, ValueError):
        return {"fx": math.nan, "u0": math.nan}


def run_seed(
    simulation: Mapping,
    bench: Mapping,
    sc: Scenario,
    seed: int,
    rendered: bool = False,
    edge_settings: edges_mod.EdgeSettings | None = None,
    solver: paper.PaperSettings | None = None,
    fit_settings: linefit.FitSettings | None = None,
) -> list[dict]:
    """The three methods on seed `seed` of `sc` (rendered: through the image and the
    edge stage); one row per method, with the bounds of this seed's geometry."""
    solver = solver or paper.PaperSettings()
    fit_settings = fit_settings or linefit.FitSettings()
    noise_px = float(bench["noise_px"][sc.noise])
    spec, seeds = session_for(simulation, bench, sc, seed)
    common = {
        "scenario": sc.name,
        "data": "rendered" if rendered else "observations",
        "lens": sc.lens,
        "focal_mm": float(spec["lens"]["nominal_focal_length_mm"]),
        "noise": sc.noise,
        "edge_noise_px": noise_px,
        "offset_mm": sc.offset_mm,
        "stride": sc.stride,
        "seed": seed,
    }
    if rendered:
        # the rendered image has its own noise: the scenario's level is the imaging default
        sim = simulate.simulate_session(spec, seeds, make_image=True)
        try:
            edge_table, obs = _rendered_edges(sim, edge_settings)
        except LinecalError as e:  # the workflow's edge stage would refuse the session too
            why = f"edge stage: {e.problem}"
            return [
                _row({**common, "method": m, "converged": False, "failure": why}) for m in METHODS
            ]
    else:
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        rng = np.random.default_rng(seeds.spawn(1)[0])
        edge_table, obs = obsim.observe(sim, noise_px, rng, edge_settings)
    meta = _meta(sim)
    pixels = int(meta["sensor"]["pixels"])
    u_m = float(meta["sensor"]["image_center_px"])
    truth = obsim.truth_geometry(sim, edge_settings)
    rows = [run_paper(edge_table, m, u_m, truth, pixels, solver) for m in PAPER_VARIANTS]
    sub = rows[1].get("solution")
    rows.append(run_fit(obs, meta, sub, truth, pixels, fit_settings))

    # bounds: the fit's free set (all but what it held), and the centre held on the axis
    free = rows[2].get("free_names") or [
        n for n in ("fx", "u0", "k1", "k2", "c_z", "c_x") if n != "c_x" or sc.offset_mm
    ]
    if rendered:  # the image sets the noise: the bound uses what the fit measured
        noise_px = float(rows[2].get("noise_fit_px", noise_px))
    crb = _bound(obs, meta, truth, noise_px, free, fit_settings, rows[2].get("psi_free"))
    axis_free = [n for n in free if not n.startswith("c_")]
    crb_axis = _bound(obs, meta, truth, noise_px, axis_free, fit_settings)  # psi: no effect
    common.update(
        {
            "edge_noise_px": noise_px,
            "crb_fx_px": crb["fx"],
            "crb_u0_px": crb["u0"],
            "crb_axis_fx_px": crb_axis["fx"],
            "crb_axis_u0_px": crb_axis["u0"],
            "n_obs": int(np.asarray(obs["u_px"]).size),
        }
    )
    internal = ("solution", "free_names", "psi_free", "noise_fit_px")
    return [_row({**common, **{k: v for k, v in r.items() if k not in internal}}) for r in rows]


def _row(values: Mapping) -> dict:
    """One output row: every ROW_COLUMNS key (NaN where unknown, "" for text)."""
    row = {c: values.get(c, math.nan) for c in ROW_COLUMNS}
    for c in ("failure", "held"):
        if not isinstance(row[c], str):
            row[c] = ""
    return row


def _rendered_edges(sim, edge_settings):
    """(edges, observations) of a rendered session through the edge stage's function."""
    t = sim.turntable
    ref = {
        int(s): int(np.flatnonzero((t["stripe"] == s) & (t["reference"] == 1))[0])
        for s in np.unique(t["stripe"])
    }
    sensor = sim.meta["sensor"]
    fx_guess = sim.meta["nominal_focal_length_mm"] / (sensor["pixel_pitch_um"] / 1000)
    return edges_mod.extract_session(
        sim.image,
        t["stripe"],
        t["pan_deg"],
        ref,
        (int(sensor["pixels"]) - 1) / 2,
        fx_guess,
        edge_settings,
    )


def run_scenario(simulation, bench, sc: Scenario, progress=None, **settings) -> list[dict]:
    """Every seed of `sc` (and the rendered seeds of a baseline scenario)."""
    rows = []
    plan = [(s, False) for s in range(1, int(bench["seeds"]) + 1)]
    if is_baseline(sc, bench):
        plan += [(s, True) for s in range(1, int(bench["rendered_seeds"]) + 1)]
    for seed, rendered in plan:
        t0 = time.perf_counter()
        rows += run_seed(simulation, bench, sc, seed, rendered, **settings)
        if progress is not None:
            kind = "rendered" if rendered else "observations"
            progress(f"{sc.name} seed {seed} ({kind}): {time.perf_counter() - t0:.1f} s")
    return rows


def _sd_ci95(sd: float, n: int) -> tuple[float, float]:
    """95 % interval of a standard deviation from n normal samples (chi-square)."""
    from scipy.stats import chi2

    if n < 2 or not math.isfinite(sd):
        return math.nan, math.nan
    return (
        sd * math.sqrt((n - 1) / chi2.ppf(0.975, n - 1)),
        sd * math.sqrt((n - 1) / chi2.ppf(0.025, n - 1)),
    )


def _values(rows, key) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=float)


def _mean(a) -> float:
    return float(np.mean(a)) if a.size else math.nan


def _median(a) -> float:
    return float(np.median(a)) if a.size else math.nan


def _rms(a) -> float:
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _sd(a) -> float:
    return float(np.std(a, ddof=1)) if a.size > 1 else math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else math.nan


def _held_summary(rows) -> str:
    """The fit's held parameters over the runs, e.g. "c_x k2: 15, k2: 5"."""
    counts: dict[str, int] = {}
    for r in rows:
        key = r["held"] or "none"
        counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"{k}: {n}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1]))


def summarise(rows: Sequence[Mapping], pixel_pitch_um: float) -> list[dict]:
    """One row per (scenario, data, method): error statistics over the converged runs.

    The statistics use the runs whose estimate the method stands by (`used`): the
    paper's converged solves (its rule, Section 2.2: a solve that does not
    converge means recapture) and every finished fit (the workflow reports a fit
    that ran out of iterations too, flagged converged: false).
    sd over sigma: the actual spread over the mean stated sigma (1 = honest);
    sd over crb: the actual spread over the median bound of the runs (>= 1 for an
    unbiased estimator; lo95/hi95 its 95 % interval from the number of runs)."""
    groups: dict[tuple, list[Mapping]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["data"], r["method"]), []).append(r)
    out = []
    for (_, _, method), rs in groups.items():
        converged = [r for r in rs if r["converged"] is True]
        if method == "mrcal":
            ok = [r for r in rs if math.isfinite(float(r["fx_err_px"]))]
        else:
            ok = converged
        fx, u0 = _values(ok, "fx_err_px"), _values(ok, "u0_err_px")
        dist = _values(ok, "distortion_err_px")
        fx_sd, u0_sd = _sd(fx), _sd(u0)
        # the bound of the median seed: a seed where the fit held a different set
        # (e.g. c_x free: u0's bound 45 px instead of 0.4) must not dominate it
        crb = {k: _median(_values(ok, k)) for k in ROW_COLUMNS if k.startswith("crb_")}
        lo, hi = _sd_ci95(fx_sd, len(ok))
        first = rs[0]
        fx_true = float(first["focal_mm"]) * 1000 / pixel_pitch_um
        out.append(
            {
                **{k: first[k] for k in SCENARIO_COLUMNS},
                "method": method,
                "runs": len(rs),
                "converged": len(converged),
                "used": len(ok),
                "held": _held_summary(rs) if method == "mrcal" else "",
                "fx_err_mean_px": _mean(fx),
                "fx_err_sd_px": fx_sd,
                "fx_err_rms_px": _rms(fx),
                "fx_err_rms_pct": 100 * _rms(fx) / fx_true,
                "fx_err_sd_um": fx_sd * pixel_pitch_um,
                "u0_err_mean_px": _mean(u0),
                "u0_err_sd_px": u0_sd,
                "u0_err_rms_px": _rms(u0),
                "u0_err_sd_um": u0_sd * pixel_pitch_um,
                "distortion_err_mean_px": _mean(dist),
                "distortion_err_max_px": float(np.max(dist)) if dist.size else math.nan,
                "fx_sigma_mean_px": _mean(_values(ok, "fx_sigma_px")),
                "u0_sigma_mean_px": _mean(_values(ok, "u0_sigma_px")),
                "fx_sd_over_sigma": _ratio(fx_sd, _mean(_values(ok, "fx_sigma_px"))),
                "u0_sd_over_sigma": _ratio(u0_sd, _mean(_values(ok, "u0_sigma_px"))),
                **crb,
                "fx_sd_over_crb": _ratio(fx_sd, crb["crb_fx_px"]),
                "fx_sd_over_crb_lo95": _ratio(lo, crb["crb_fx_px"]),
                "fx_sd_over_crb_hi95": _ratio(hi, crb["crb_fx_px"]),
                "u0_sd_over_crb": _ratio(u0_sd, crb["crb_u0_px"]),
                "fx_sd_over_crb_axis": _ratio(fx_sd, crb["crb_axis_fx_px"]),
            }
        )
    return out


METHOD_LABELS = {
    "paper_published": "paper as published (pixel edges, nearest capture)",
    "paper_subpixel": "paper's equations, linecal sub-pixel edges",
    "mrcal": "generalised mrcal fit",
}


def targets(summary: Sequence[Mapping], bench: Mapping) -> list[dict]:
    """linecal's accuracy targets, evaluated on the summary (observation-level rows)."""
    obs = [r for r in summary if r["data"] == "observations"]
    base = bench["baseline"]
    out = []

    paper_like = [r for r in obs if r["method"] == "mrcal" and r["noise"] == base["noise"]]
    ratios = [r["fx_sd_over_crb"] for r in paper_like if math.isfinite(r["fx_sd_over_crb"])]
    within = sum(v <= 1.5 for v in ratios)
    worst = max(paper_like, key=lambda r: _finite_or(r["fx_sd_over_crb"], math.inf), default=None)
    least = min(paper_like, key=lambda r: _finite_or(r["fx_sd_over_crb"], math.inf), default=None)
    out.append(
        {
            "target": "mrcal fit fx spread within 1.5 x Cramer-Rao bound (paper-like noise)",
            "measured": f"{within} of {len(paper_like)} scenarios; median "
            f"{_fmt(np.median(ratios) if ratios else math.nan)}, worst "
            f"{_fmt(worst['fx_sd_over_crb']) if worst else 'n/a'}"
            f" ({worst['scenario'] if worst else ''}), lowest "
            f"{_fmt(least['fx_sd_over_crb']) if least else 'n/a'}"
            f" ({least['scenario'] if least else ''})",
            "met": bool(ratios) and within == len(paper_like),
        }
    )

    def pick(lens, method, **kw):
        want = {"noise": base["noise"], "offset_mm": float(base["offset_mm"])}
        want.update(kw)
        for r in obs:
            if (
                r["lens"] == lens
                and r["method"] == method
                and all(r[k] == v for k, v in want.items())
            ):
                return r
        return None

    # judged where the paper sweeps (every turntable step, the smallest stride run);
    # the other strides are listed, a variant that never converges as such
    strides = sorted({int(r["stride"]) for r in obs if r["lens"] == "16mm"})
    parts, met16 = [], False
    for stride in strides:
        pub = pick("16mm", "paper_published", stride=stride)
        sub = pick("16mm", "paper_subpixel", stride=stride)
        if pub is None or sub is None:
            continue
        ratio = _ratio(pub["fx_err_rms_px"], sub["fx_err_rms_px"])
        parts.append(
            f"every {stride} steps: published {_fmt(pub['fx_err_rms_px'])} px "
            f"({pub['used']}/{pub['runs']} converged), sub-pixel {_fmt(sub['fx_err_rms_px'])} px "
            f"({sub['used']}/{sub['runs']}): {_fmt(ratio)}x"
        )
        if stride == strides[0]:
            met16 = bool(ratio >= 3)
    out.append(
        {
            "target": "sub-pixel variant >= 3x more accurate in fx (RMS) than published at "
            "16 mm, sweeping every step",
            "measured": "; ".join(parts) or "16 mm not run",
            "met": met16,
        }
    )

    parts, met35 = [], False
    for stride in sorted({int(r["stride"]) for r in obs if r["lens"] == "35mm"}):
        for method in ("mrcal", "paper_subpixel"):
            r = pick("35mm", method, stride=stride)
            if r is None:
                continue
            ok = r["used"] == r["runs"] and r["fx_err_rms_pct"] < 0.1
            parts.append(
                f"{method} stride {stride}: RMS {_fmt(r['fx_err_rms_pct'])} % "
                f"({r['converged']}/{r['runs']} converged, {r['used']} used)"
            )
            met35 |= bool(ok)
    out.append(
        {
            "target": "35 mm lens, fx error < 0.1 % (RMS) on the paper's 0.0129 deg turntable",
            "measured": "; ".join(parts) or "35 mm not run",
            "met": met35,
        }
    )
    return out


def _finite_or(v, default):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else default


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float, np.floating)) and math.isfinite(v) else "n/a"


def accuracy_figure(path, summary: Sequence[Mapping], bench: Mapping) -> None:
    """fx and u0 error (RMS over seeds, px) against focal length per method, baseline
    scenarios, with the Cramer-Rao bounds; a third panel: the fit's spread over its
    bound in every paper-like scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    base = bench["baseline"]
    rows = [
        r
        for r in summary
        if r["data"] == "observations"
        and (r["noise"], r["offset_mm"], r["stride"])
        == (base["noise"], float(base["offset_mm"]), int(base["stride"]))
    ]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    styles = {"paper_published": "s-", "paper_subpixel": "o-", "mrcal": "^-"}
    for ax, key in zip(axes[:2], ("fx", "u0"), strict=True):
        for method in METHODS:
            rs = sorted((r for r in rows if r["method"] == method), key=lambda r: r["focal_mm"])
            f = [r["focal_mm"] for r in rs]
            ax.plot(
                f, [r[f"{key}_err_rms_px"] for r in rs], styles[method], label=METHOD_LABELS[method]
            )
        rs = sorted((r for r in rows if r["method"] == "mrcal"), key=lambda r: r["focal_mm"])
        f = [r["focal_mm"] for r in rs]
        ax.plot(f, [r[f"crb_{key}_px"] for r in rs], "k--", label="Cramer-Rao bound, fit's model")
        ax.plot(f, [r[f"crb_axis_{key}_px"] for r in rs], "k:", label="bound, centre on the axis")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(sorted(set(f)), [f"{v:g}" for v in sorted(set(f))])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("focal length (mm)")
        ax.set_ylabel(f"{key} error, RMS over seeds (px)")
        ax.set_title(
            f"{key}: noise {base['noise']}, offset {float(base['offset_mm']):g} mm, "
            f"every {int(base['stride'])} steps"
        )
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    ax = axes[2]
    fit = [
        r
        for r in summary
        if r["data"] == "observations" and r["method"] == "mrcal" and r["noise"] == base["noise"]
    ]
    for i, r in enumerate(sorted(fit, key=lambda r: (r["focal_mm"], r["offset_mm"], r["stride"]))):
        v = r["fx_sd_over_crb"]
        lo, hi = r["fx_sd_over_crb_lo95"], r["fx_sd_over_crb_hi95"]
        if not math.isfinite(v):
            continue
        ax.errorbar([i], [v], yerr=[[v - lo], [hi - v]], fmt="o", color="C2")
        ax.annotate(
            r["scenario"],
            (i, v),
            rotation=90,
            fontsize=6,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.5, color="r", ls="--", lw=0.8, label="target 1.5")
    ax.set_yscale("log")
    ax.set_xticks([])
    ax.set_ylabel("fit's fx spread / Cramer-Rao bound (95 % interval)")
    ax.set_title("generalised fit, paper-like noise scenarios")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


_TEXT_COLUMNS = {"scenario", "data", "lens", "noise", "method", "failure", "held"}


def read_rows(path) -> list[dict]:
    """Rows of a scenario CSV (as `tables.write_csv` wrote them), typed back."""
    import csv

    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in ROW_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise LinecalError(
                path,
                f"not a benchmark scenario table (missing columns {', '.join(missing)})",
                "rerun the benchmark_accuracy target (the scenario rule writes these files)",
            )
        rows = []
        for r in reader:
            out = {}
            for k in ROW_COLUMNS:
                v = r[k]
                if k in _TEXT_COLUMNS:
                    out[k] = v
                elif k == "converged":
                    out[k] = v == "true"
                elif k in ("seed", "stride", "n_obs", "n_edges"):
                    out[k] = int(v) if v not in ("", "nan") else math.nan
                else:
                    out[k] = float(v) if v != "" else math.nan
            rows.append(out)
    return rows


# ------------------------------------------------------------------ files -----

SUMMARY_FORMATS = {
    c: "sig3" for c in SUMMARY_COLUMNS if c.endswith(("_px", "_um", "_pct")) or "_over_" in c
}
SUMMARY_SHOWN = (  # the columns of summary.md (summary.csv has them all)
    "scenario",
    "data",
    "method",
    "converged",
    "used",
    "fx_err_mean_px",
    "fx_err_sd_px",
    "fx_err_rms_pct",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "distortion_err_max_px",
    "fx_sd_over_sigma",
    "crb_fx_px",
    "fx_sd_over_crb",
    "u0_sd_over_crb",
)


def scenario_named(bench: Mapping, name: str) -> Scenario:
    """The scenario of the design `bench` called `name`, else a LinecalError."""
    known = {sc.name: sc for sc in scenarios(bench)}
    if name not in known:
        raise LinecalError(
            None,
            f"unknown scenario {name!r}",
            f"use one of {', '.join(known)} (config benchmarks.accuracy)",
        )
    return known[name]


def _settings(cfg: Mapping) -> dict:
    return {
        "edge_settings": config.settings(edges_mod.EdgeSettings, cfg.get("edges"), "edges"),
        "solver": config.settings(paper.PaperSettings, cfg.get("paper_solver"), "paper_solver"),
        "fit_settings": config.settings(linefit.FitSettings, cfg.get("mrcal_fit"), "mrcal_fit"),
    }


def _config_record(cfg: Mapping) -> dict:
    keep = ("edges", "paper_solver", "mrcal_fit", "simulation")
    return {**{k: cfg.get(k) for k in keep}, "benchmarks_accuracy": cfg["benchmarks"]["accuracy"]}


def write_scenario(cfg: Mapping, name: str, out) -> None:
    """One scenario's CSV (one row per seed and method) with its provenance sidecar;
    cfg: the validated workflow config."""
    bench = cfg["benchmarks"]["accuracy"]
    sc = scenario_named(bench, name)
    rows = run_scenario(cfg["simulation"], bench, sc, progress=LOG.info, **_settings(cfg))
    tables.write_csv(out, ROW_COLUMNS, rows)
    provenance.write_sidecar(out, provenance.record("bench_accuracy", {}, _config_record(cfg)))
    LOG.info("wrote %s (%d rows)", out, len(rows))


def write_summary(cfg: Mapping, row_files: Sequence, out_dir) -> list[dict]:
    """summary.csv/.md (one row per scenario, data and method), targets.md and
    accuracy.png in `out_dir`, each with a provenance sidecar; the targets."""
    bench = cfg["benchmarks"]["accuracy"]
    rows = [r for path in row_files for r in read_rows(path)]
    summary = summarise(rows, float(cfg["simulation"]["sensor"]["pixel_pitch_um"]))
    out_dir = Path(out_dir)
    found = targets(summary, bench)
    files = {
        out_dir / "summary.csv": tables.format_csv(SUMMARY_COLUMNS, summary),
        out_dir / "summary.md": tables.format_markdown(
            "Accuracy benchmark: error against the truth and the Cramer-Rao bound",
            SUMMARY_SHOWN,
            summary,
            SUMMARY_FORMATS,
        ),
        out_dir / "targets.md": tables.format_markdown(
            "Accuracy targets", ("target", "measured", "met"), found
        ),
    }
    tables.write_texts(files)
    figure = out_dir / "accuracy.png"
    accuracy_figure(figure, summary, bench)
    prov = provenance.record(
        "bench_accuracy_summary", {"rows": list(row_files)}, _config_record(cfg)
    )
    for path in [*files, figure]:
        provenance.write_sidecar(path, prov)
    for t in found:
        LOG.info("%s: %s (%s)", t["target"], t["measured"], "met" if t["met"] else "missed")
    return found
