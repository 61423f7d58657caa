"""The accuracy benchmark's rows and what is made of them.

    rows = read_rows("scenarios/16mm-paper-z0mm-x4.csv")      # one row per seed, session, method
    summary = summarise(rows, pixel_pitch_um)                 # one row per scenario and method
    sessions_table(rows, bench), fixed_pattern_table(rows)    # issue 11's and 12's tables
    lens_stride_table(rows, bench)                            # issue 11's lens x stride
    head_table(rows, tilt_spans, fx_px)                       # issue 22's head factor

Statistics are over the runs whose estimate the method stands by (`used`):
the paper block's converged least-squares solves; the published procedure's
answer where its rounds stop, its rule met or not (`converged` counts the
former); every fit that produced a finite fx (the workflow reports a fit that
ran out of iterations too, flagged converged: false). sd over sigma: the
actual spread over the mean stated sigma (1 = honest); sd over crb: the
spread over the median bound of the runs (>= 1 for an unbiased estimator;
lo95 / hi95 its 95 % interval from the number of runs); wrong: |error| > 5
stated sigmas (fx or u0); wrong_flagged: a wrong one the split-half
cross-validation flagged.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence

import numpy as np

from benchmarks.design import HEAD_KINDS
from benchmarks.methods import NO_HEAD_METHOD, SESSION_METHODS, WRONG_MINIMUM_SIGMAS
from linecal.errors import LinecalError

SCENARIO_COLUMNS = (
    "scenario",
    "kind",
    "data",
    "flat_field",
    "lens",
    "focal_mm",
    "noise",
    "offset_mm",
    "stride",
    "prnu_pct",
    "board_mm",
)
ROW_COLUMNS = (
    *SCENARIO_COLUMNS,
    "seed",
    "session",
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
    "err_over_sigma",
    "cv_ok",
    "cv_worst_sigma",
    "edge_noise_px",
    "crb_fx_px",
    "crb_u0_px",
    "crb_axis_fx_px",
    "crb_axis_u0_px",
    "crb_ls_fx_px",
    "crb_ls_u0_px",
    "fx_per_px",
    "u0_per_px",
    "crossing_bias_px",
    "c_z_mm",
    "held",
    "n_obs",
    "n_tracks",
    "n_crossings",
    "n_edges",
)
TEXT_COLUMNS = {
    "scenario", "kind", "data", "flat_field", "lens", "noise", "board_mm", "method",
    "failure", "held", "cv_ok",
}  # fmt: skip
INT_COLUMNS = {"seed", "session", "stride", "n_obs", "n_tracks", "n_crossings", "n_edges"}
FIT_METHODS = ("mrcal", "mrcal_mount", NO_HEAD_METHOD)
CONVERGED_ONLY = ("paper_subpixel",)  # a least-squares solve that did not converge is no answer
SUMMARY_COLUMNS = (
    *SCENARIO_COLUMNS,
    "method",
    "runs",
    "converged",
    "used",
    "held",
    "cv_run",
    "cv_flagged",
    "wrong",
    "wrong_flagged",
    "fx_err_mean_px",
    "fx_err_sd_px",
    "fx_err_rms_px",
    "fx_err_rms_pct",
    "fx_err_sd_um",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "u0_err_se_px",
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
    "u0_sd_over_crb_lo95",
    "u0_sd_over_crb_hi95",
    "fx_sd_over_crb_axis",
    "crb_ls_fx_px",
    "crb_ls_u0_px",
    "u0_sd_over_crb_ls",
    "u0_sd_over_crb_ls_lo95",
    "u0_sd_over_crb_ls_hi95",
    "fx_per_px",
    "u0_per_px",
    "crossing_bias_mean_px",
)


def _cell(key: str, text: str):
    if key in TEXT_COLUMNS:
        return text
    if key == "converged":
        return text == "true"
    if key in INT_COLUMNS:
        return int(text) if text not in ("", "nan") else math.nan
    return float(text) if text != "" else math.nan


def read_rows(path) -> list[dict]:
    """Rows of a scenario CSV (as `tableformat.write_csv` wrote them), typed back."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in ROW_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise LinecalError(
                path,
                f"not a benchmark scenario table (missing columns {', '.join(missing)})",
                "rerun the benchmark_accuracy target (the scenario rule writes these files)",
            )
        return [{k: _cell(k, r[k]) for k in ROW_COLUMNS} for r in reader]


def output_row(values: Mapping) -> dict:
    """One output row: every ROW_COLUMNS key (NaN where unknown, "" for text)."""
    row = {c: values.get(c, math.nan) for c in ROW_COLUMNS}
    for c in TEXT_COLUMNS:
        if not isinstance(row[c], str):
            row[c] = ""
    return row


# ------------------------------------------------------------------ statistics


def sd_ci95(sd: float, n: int) -> tuple[float, float]:
    """95 % interval of a standard deviation from n normal samples (chi-square)."""
    from scipy.stats import chi2

    if n < 2 or not math.isfinite(sd):
        return math.nan, math.nan
    return (
        sd * math.sqrt((n - 1) / chi2.ppf(0.975, n - 1)),
        sd * math.sqrt((n - 1) / chi2.ppf(0.025, n - 1)),
    )


def values(rows, key) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=float)


def _finite(a: np.ndarray) -> np.ndarray:
    return a[np.isfinite(a)]


def mean(a) -> float:
    a = _finite(np.asarray(a, dtype=float))
    return float(np.mean(a)) if a.size else math.nan


def median(a) -> float:
    a = _finite(np.asarray(a, dtype=float))
    return float(np.median(a)) if a.size else math.nan


def _rms(a) -> float:
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def sd(a) -> float:
    return float(np.std(a, ddof=1)) if a.size > 1 else math.nan


def ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b > 0 else math.nan


def used_runs(method: str, rows: Sequence[Mapping]) -> list[Mapping]:
    """The runs a method stands by: converged least-squares solves of the paper block,
    every other run with a finite fx (the published rounds and the fits)."""
    if method in CONVERGED_ONLY:
        return [r for r in rows if r["converged"] is True]
    return [r for r in rows if math.isfinite(float(r["fx_err_px"]))]


def _held_summary(rows) -> str:
    """The fit's held parameters over the runs, e.g. "c_x k2: 15, k2: 5"."""
    counts: dict[str, int] = {}
    for r in rows:
        key = r["held"] or "none"
        counts[key] = counts.get(key, 0) + 1
    return ", ".join(f"{k}: {n}" for k, n in sorted(counts.items(), key=lambda kv: -kv[1]))


def _over_bound(spread: float, bound: float, n: int, key: str) -> dict:
    """spread / bound with its 95 % interval, as `<key>`, `<key>_lo95`, `<key>_hi95`."""
    lo, hi = sd_ci95(spread, n)
    return {
        key: ratio(spread, bound),
        f"{key}_lo95": ratio(lo, bound),
        f"{key}_hi95": ratio(hi, bound),
    }


def _minima(ok: Sequence[Mapping]) -> dict:
    """Cross-validation and wrong-minimum counts of the used runs."""
    wrong = [r for r in ok if float(r["err_over_sigma"]) > WRONG_MINIMUM_SIGMAS]
    return {
        "cv_run": sum(r["cv_ok"] in ("yes", "no") for r in ok),
        "cv_flagged": sum(r["cv_ok"] == "no" for r in ok),
        "wrong": len(wrong),
        "wrong_flagged": sum(r["cv_ok"] == "no" for r in wrong),
    }


def summary_row(rs: Sequence[Mapping], pixel_pitch_um: float) -> dict:
    """The statistics of one group (one scenario, data, flat field, method, board)."""
    first, method = rs[0], rs[0]["method"]
    ok = used_runs(method, rs)
    fx, u0 = values(ok, "fx_err_px"), values(ok, "u0_err_px")
    dist = values(ok, "distortion_err_px")
    fx_sd, u0_sd, n = sd(fx), sd(u0), len(ok)
    # the bound of the median seed: a seed where the fit held a different set
    # (e.g. c_x free: u0's bound 45 px instead of 0.4) must not dominate it
    crb = {k: median(values(ok, k)) for k in SUMMARY_COLUMNS if k.startswith("crb_")}
    fx_true = float(first["focal_mm"]) * 1000 / pixel_pitch_um
    sigma = {k: mean(values(ok, f"{k}_sigma_px")) for k in ("fx", "u0")}
    return {
        **{k: first[k] for k in SCENARIO_COLUMNS},
        "method": method,
        "runs": len(rs),
        "converged": sum(r["converged"] is True for r in rs),
        "used": n,
        "held": _held_summary(rs) if method in FIT_METHODS else "",
        **(_minima(ok) if method in FIT_METHODS else {}),
        "fx_err_mean_px": mean(fx),
        "fx_err_sd_px": fx_sd,
        "fx_err_rms_px": _rms(fx),
        "fx_err_rms_pct": 100 * _rms(fx) / fx_true,
        "fx_err_sd_um": fx_sd * pixel_pitch_um,
        "u0_err_mean_px": mean(u0),
        "u0_err_sd_px": u0_sd,
        "u0_err_se_px": u0_sd / math.sqrt(n) if n > 1 else math.nan,
        "u0_err_rms_px": _rms(u0),
        "u0_err_sd_um": u0_sd * pixel_pitch_um,
        "distortion_err_mean_px": mean(dist),
        "distortion_err_max_px": float(np.max(dist)) if dist.size else math.nan,
        "fx_sigma_mean_px": sigma["fx"],
        "u0_sigma_mean_px": sigma["u0"],
        "fx_sd_over_sigma": ratio(fx_sd, sigma["fx"]),
        "u0_sd_over_sigma": ratio(u0_sd, sigma["u0"]),
        **crb,
        **_over_bound(fx_sd, crb["crb_fx_px"], n, "fx_sd_over_crb"),
        **_over_bound(u0_sd, crb["crb_u0_px"], n, "u0_sd_over_crb"),
        "fx_sd_over_crb_axis": ratio(fx_sd, crb["crb_axis_fx_px"]),
        **_over_bound(u0_sd, crb["crb_ls_u0_px"], n, "u0_sd_over_crb_ls"),
        "fx_per_px": median(values(ok, "fx_per_px")),
        "u0_per_px": median(values(ok, "u0_per_px")),
        "crossing_bias_mean_px": mean(values(rs, "crossing_bias_px")),
    }


def group_key(r: Mapping) -> tuple:
    return (r["scenario"], r["data"], r["flat_field"], r["method"], r["board_mm"])


def summarise(rows: Sequence[Mapping], pixel_pitch_um: float) -> list[dict]:
    """One row per (scenario, data, flat field, method, board distances), in row order."""
    groups: dict[tuple, list[Mapping]] = {}
    for r in rows:
        groups.setdefault(group_key(r), []).append(r)
    return [
        {c: row.get(c, math.nan) for c in SUMMARY_COLUMNS}
        for row in (summary_row(rs, pixel_pitch_um) for rs in groups.values())
    ]


# ------------------------------------------------------------------ tables


SESSION_TABLE_COLUMNS = (
    "data",
    "lens",
    "stride",
    "sessions",
    "edge_stage_ok",
    "crossings_median",
    "tracks_median",
    "with_crossings",
    "paper_result",
    "published_converged",
    "fit_produced",
    "fit_converged",
    "cv_flagged",
    "wrong",
)


def baseline_cells(rows: Sequence[Mapping], bench: Mapping) -> dict[tuple, list[Mapping]]:
    """The session rows of the baseline noise and offset, by (data, lens, stride)."""
    base = bench["baseline"]
    key = (base["noise"], float(base["offset_mm"]))
    cells: dict[tuple, list[Mapping]] = {}
    for r in rows:
        if r["kind"] == "session" and (r["noise"], float(r["offset_mm"])) == key:
            cells.setdefault((r["data"], r["lens"], int(r["stride"])), []).append(r)
    return cells


def sessions_table(rows: Sequence[Mapping], bench: Mapping, min_edges: int) -> list[dict]:
    """Issue 11's first Done-when: per lens x stride (baseline noise and offset), how many
    sessions the edge stage took, their crossings, and whether the paper block (least
    squares, sub-pixel) has a result wherever the crossings exist (>= min_edges edges
    with a crossing: `with_crossings`) and the fit produced one."""
    cells = baseline_cells(rows, bench)
    out = []
    for (data, lens, stride), rs in sorted(cells.items()):
        by = {m: [r for r in rs if r["method"] == m] for m in SESSION_METHODS}
        fits = by["mrcal"]
        took = [r for r in fits if not r["failure"].startswith("edge stage")]
        crossing = [r for r in by["paper_subpixel"] if _count(r["n_edges"]) >= min_edges]
        out.append(
            {
                "data": data,
                "lens": lens,
                "stride": stride,
                "sessions": len(fits),
                "edge_stage_ok": len(took),
                "crossings_median": median(values(took, "n_crossings")),
                "tracks_median": median(values(took, "n_tracks")),
                "with_crossings": len(crossing),
                "paper_result": len(used_runs("paper_subpixel", crossing)),
                "published_converged": sum(r["converged"] is True for r in by["paper_published"]),
                "fit_produced": len(used_runs("mrcal", fits)),
                "fit_converged": sum(r["converged"] is True for r in fits),
                "cv_flagged": sum(r["cv_ok"] == "no" for r in fits),
                "wrong": sum(float(r["err_over_sigma"]) > WRONG_MINIMUM_SIGMAS for r in fits),
            }
        )
    return out


LENS_STRIDE_COLUMNS = (
    "data",
    "lens",
    "stride",
    "sessions",
    "paper_published",
    "paper_subpixel",
    "mrcal",
    "mrcal_converged",
    "fx_z_rms",
    "fx_within_2sigma",
    "u0_z_rms",
    "u0_within_2sigma",
    "fx_sigma_over_crb",
    "u0_sigma_over_crb",
    "fx_sd_over_crb",
    "u0_sd_over_crb",
)


def _z(rs: Sequence[Mapping], key: str) -> np.ndarray:
    """Each run's error over its own stated sigma (finite ones)."""
    return _finite(values(rs, f"{key}_err_px") / values(rs, f"{key}_sigma_px"))


def lens_stride_table(rows: Sequence[Mapping], bench: Mapping) -> list[dict]:
    """Issue 11's lens x stride table (baseline noise and offset): how many sessions
    each method calibrated (the published rounds: an answer; the paper block: a
    converged solve; the fit: a finite fx), and the fit's coverage: the rms of
    error / stated sigma over the runs (1: honest), the runs within 2 sigma, the
    stated sigma over the Cramer-Rao bound (median of the runs) and the spread
    over the bound."""
    cells = baseline_cells(rows, bench)
    out = []
    for (data, lens, stride), rs in sorted(
        cells.items(), key=lambda kv: (kv[0][0] != "rendered", kv[0])
    ):
        by = {m: [r for r in rs if r["method"] == m] for m in SESSION_METHODS}
        n = len(by["mrcal"])
        fits = used_runs("mrcal", by["mrcal"])
        row = {
            "data": data,
            "lens": lens,
            "stride": stride,
            "sessions": n,
            **{m: f"{len(used_runs(m, by[m]))}/{len(by[m])}" for m in SESSION_METHODS},
            "mrcal_converged": f"{sum(r['converged'] is True for r in by['mrcal'])}/{n}",
        }
        for key in ("fx", "u0"):
            z = _z(fits, key)
            row[f"{key}_z_rms"] = _rms(z)
            row[f"{key}_within_2sigma"] = f"{int(np.sum(np.abs(z) <= 2))}/{z.size}"
            ratio_run = values(fits, f"{key}_sigma_px") / values(fits, f"crb_{key}_px")
            row[f"{key}_sigma_over_crb"] = median(ratio_run)
            row[f"{key}_sd_over_crb"] = ratio(
                sd(_finite(values(fits, f"{key}_err_px"))), median(values(fits, f"crb_{key}_px"))
            )
        out.append(row)
    return out


def _count(v) -> int:
    return int(v) if isinstance(v, (int, float)) and math.isfinite(v) else 0


FIXED_PATTERN_COLUMNS = (
    "lens",
    "prnu_pct",
    "method",
    "seeds",
    "raw_u0_err_mean_px",
    "raw_u0_err_se_px",
    "raw_biased",
    "corrected_u0_err_mean_px",
    "corrected_u0_err_se_px",
    "corrected_biased",
    "raw_minus_corrected_u0_mean_px",
    "raw_minus_corrected_u0_se_px",
    "raw_crossing_bias_px",
    "raw_crossing_bias_se_px",
    "corrected_crossing_bias_px",
    "corrected_crossing_bias_se_px",
    "raw_u0_from_crossing_bias_px",
    "corrected_u0_from_crossing_bias_px",
)
VIEWS = ("raw", "corrected")


def _bias(a: np.ndarray) -> tuple[float, float, str]:
    """(mean, standard error, "yes"/"no": the mean beyond its noise, two-sided t 95 %)."""
    from scipy.stats import t

    a = _finite(np.asarray(a, dtype=float))
    if a.size < 2:
        return mean(a), math.nan, "n/a"
    se = sd(a) / math.sqrt(a.size)
    return float(np.mean(a)), se, "yes" if abs(np.mean(a)) > t.ppf(0.975, a.size - 1) * se else "no"


def _fixed_pattern_cell(runs: Sequence[Mapping], method: str) -> dict:
    """One lens, PRNU level and method: u0's error raw and corrected, their paired
    difference, the crossings' common position error and the u0 bias it predicts
    (the paper block: -b times u0's common-offset sensitivity)."""
    by_seed: dict[int, dict[str, Mapping]] = {}
    for r in runs:
        by_seed.setdefault(int(r["seed"]), {})[r["flat_field"]] = r
    out = {"seeds": len(by_seed)}
    for view in VIEWS:
        rs = [v[view] for v in by_seed.values() if view in v]
        m, se, biased = _bias(values(rs, "u0_err_px"))
        out.update(
            {f"{view}_u0_err_mean_px": m, f"{view}_u0_err_se_px": se, f"{view}_biased": biased}
        )
        b, b_se, _ = _bias(values(rs, "crossing_bias_px"))
        out.update({f"{view}_crossing_bias_px": b, f"{view}_crossing_bias_se_px": b_se})
        sens = median(values(rs, "u0_per_px")) if method == "paper_subpixel" else math.nan
        out[f"{view}_u0_from_crossing_bias_px"] = -sens * b
    pair = [
        float(v["raw"]["u0_err_px"]) - float(v["corrected"]["u0_err_px"])
        for v in by_seed.values()
        if len(v) == 2
    ]
    m, se, _ = _bias(np.array(pair))
    return {**out, "raw_minus_corrected_u0_mean_px": m, "raw_minus_corrected_u0_se_px": se}


def fixed_pattern_table(rows: Sequence[Mapping]) -> list[dict]:
    """Issue 12's PRNU Done-when: per lens, PRNU level and method, u0's bias over the
    seeds raw and flat-field corrected (mean, standard error, beyond its noise?), the
    paired difference raw - corrected of the same sessions, and the mechanism: the
    error common to the crossings' positions (`sessions.crossing_bias_px`) and the u0
    bias it predicts for the paper block."""
    cells: dict[tuple, list[Mapping]] = {}
    fixed = [r for r in rows if r["kind"] == "fixed_pattern"]
    for method in SESSION_METHODS:
        for r in used_runs(method, [r for r in fixed if r["method"] == method]):
            cells.setdefault((r["lens"], float(r["prnu_pct"]), method), []).append(r)
    return [
        {"lens": lens, "prnu_pct": prnu, "method": method, **_fixed_pattern_cell(runs, method)}
        for (lens, prnu, method), runs in sorted(cells.items())
    ]


HEAD_COLUMNS = (
    "scenario",
    "data",
    "board_mm",
    "tilt_span_deg",
    "method",
    "runs",
    "used",
    "fx_err_mean_px",
    "fx_err_mean_pct",
    "fx_err_sd_px",
    "fx_sd_over_sigma",
    "fx_sd_over_crb",
    "fx_z_max",
    "u0_err_mean_px",
    "u0_err_sd_px",
    "u0_sd_over_sigma",
    "u0_sd_over_crb",
    "u0_z_max",
    "fx_bias_removed_px",
    "fx_bias_removed_pct",
    "u0_bias_removed_px",
)


def _head_row(rs: Sequence[Mapping], method: str, fx_true: float) -> dict:
    """One method of one head cell: errors, spread over the mean sigma and the bound
    (the median run's: `crb_*` is the extended model's), the largest |error| / sigma."""
    ok = used_runs(method, rs)
    fx, u0 = values(ok, "fx_err_px"), values(ok, "u0_err_px")
    row = {"method": method, "runs": len(rs), "used": len(ok)}
    for key, err in (("fx", fx), ("u0", u0)):
        z = _z(ok, key)
        row.update(
            {
                f"{key}_err_mean_px": mean(err),
                f"{key}_err_sd_px": sd(err),
                f"{key}_sd_over_sigma": ratio(sd(err), mean(values(ok, f"{key}_sigma_px"))),
                f"{key}_sd_over_crb": ratio(sd(err), median(values(ok, f"crb_{key}_px"))),
                f"{key}_z_max": float(np.max(np.abs(z))) if z.size else math.nan,
            }
        )
    row["fx_err_mean_pct"] = 100 * row["fx_err_mean_px"] / fx_true
    return row


def head_table(
    rows: Sequence[Mapping], tilt_spans: Mapping[str, float], fx_px: Mapping[str, float]
) -> list[dict]:
    """Issue 22's head factor: per head scenario, data and board (a mount's session,
    or its joint fit, board "1000+2000"), the fit with the head stated (`mrcal`, the
    joint `mrcal_mount`) and without it (`mrcal_no_head`, its sigmas widened as the
    answer of record's); the bias removed = the mean error without the head minus
    with it (px, % of the true fx). `tilt_spans`: {scenario: tilt span, deg};
    `fx_px`: {lens: the true fx, px}."""
    cells: dict[tuple, list[Mapping]] = {}
    for r in rows:
        if r["kind"] in HEAD_KINDS:
            cells.setdefault((r["scenario"], r["data"], r["board_mm"]), []).append(r)
    out = []
    for (scenario, data, board), rs in cells.items():
        fx_true = float(fx_px[rs[0]["lens"]])
        by = {}
        for method in ("mrcal", "mrcal_mount", NO_HEAD_METHOD):
            sel = [r for r in rs if r["method"] == method]
            if sel:
                by[method] = _head_row(sel, method, fx_true)
        with_head = by.get("mrcal") or by.get("mrcal_mount")
        base = {"scenario": scenario, "data": data, "board_mm": board}
        base["tilt_span_deg"] = tilt_spans.get(scenario, math.nan)
        for method, row in by.items():
            if method == NO_HEAD_METHOD and with_head is not None:
                for key in ("fx", "u0"):
                    d = row[f"{key}_err_mean_px"] - with_head[f"{key}_err_mean_px"]
                    row[f"{key}_bias_removed_px"] = d
                row["fx_bias_removed_pct"] = 100 * row["fx_bias_removed_px"] / fx_true
            out.append({**base, **row})
    return [{c: r.get(c, math.nan) for c in HEAD_COLUMNS} for r in out]
