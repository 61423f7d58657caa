"""The accuracy benchmark's methods on one session (`benchmarks.sessions.SessionData`).

    rows = session_rows(data, BenchSettings(...))   # one row per method, with the bounds

- `paper_published`: the paper as published: pixel-level edges, each crossing
  at the nearest capture, the Section 2.2/2.4 rounds (eq. 16 as
  `paper_solver.distortion_step` reads it) stopped by the paper's rule (every
  parameter within 0.5 %, 15 rounds at most): its answer where the rounds stop,
  converged = the rule was met; the paper states no uncertainty;
- `paper_subpixel`: the paper block of the workflow: the least-squares solution
  of eq. 15 (`paper.solve_paper`) on sub-pixel edges with interpolated
  crossings, weighted by the edge noise, each crossing's theta_sigma_deg (where
  the edge stage gives it) and the reference pan's error common to a stripe
  (turntable.accuracy_deg); with the bound of the paper's model
  (`paper.least_squares_bound`, at the truth) and the sensitivity of its u0 and
  fx to a common offset of the crossings (`paper_study.common_offset_sensitivity`);
- `mrcal`: the generalised fit from the tracked edges alone
  (`linefit.fit_session(initial=None)`), with its split-half cross-validation
  verdict where the fit has one, and the Cramer-Rao bounds of its model
  (`crb_*`) and of the model with the centre on the axis (`crb_axis_*`);
- `mrcal_no_head`, on sessions of a pan_over_tilt head only: the same fit on the same
  observations with `turntable.head` left out, the tilts logged (mrcal_fit
  unstated_head: widen; no split-half cross-validation, which costs two more fits of
  a model that converges slowly on cone data): its sigmas the stated ones widened by
  the bias it reports (`unstated_head_px`), as the answer of record widens them. With
  `mrcal` on the same sessions it gives the bias the head model removes.

Every failure becomes a row with converged false and the problem, never an
exception: the benchmark counts them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from benchmarks.paper_study import common_offset_sensitivity
from benchmarks.sessions import SessionData, crossing_bias_px
from linecal import edges as edges_mod
from linecal import head, lensmodel, linefit, paper
from linecal.errors import LinecalError
from linecal.recommend import recommend
from linecal.record import parse_calibration
from linecal.workflow import steps

SESSION_METHODS = ("paper_published", "paper_subpixel", "mrcal")
NO_HEAD_METHOD = "mrcal_no_head"  # a pan_over_tilt session fitted without its head
WRONG_MINIMUM_SIGMAS = 5.0  # |error| beyond this many stated sigmas: a wrong minimum
FAILURES = (LinecalError, ValueError, np.linalg.LinAlgError)  # become rows, not errors


@dataclass(frozen=True)
class BenchSettings:
    """The settings the methods run with (the workflow config's blocks)."""

    edges: edges_mod.EdgeSettings = field(default_factory=edges_mod.EdgeSettings)
    solver: paper.PaperSettings = field(default_factory=paper.PaperSettings)
    fit: linefit.FitSettings = field(default_factory=linefit.FitSettings)
    u_sigma_px: float = 0.03  # the paper's weights: the sub-pixel edge noise


def problem_of(e: Exception) -> str:
    """The problem of a failure, without the fix (a LinecalError carries both)."""
    return e.problem if isinstance(e, LinecalError) else str(e)


def estimate_row(data: SessionData, params, fx_sigma: float, u0_sigma: float) -> dict:
    """Errors of fx, u0, k1, k2 against the truth, the stated sigmas and the error in
    stated sigmas (the larger of fx's and u0's)."""
    t = data.truth
    truth = (t["fx"], t["u0"], t["k1"], t["k2"])
    fx, u0, k1, k2 = (float(v) for v in params)
    row = {
        "fx_err_px": fx - truth[0],
        "u0_err_px": u0 - truth[1],
        "k1_err": k1 - truth[2],
        "k2_err": k2 - truth[3],
        "distortion_err_px": lensmodel.displacement_error_px(data.pixels, (fx, u0, k1, k2), truth),
        "fx_sigma_px": fx_sigma,
        "u0_sigma_px": u0_sigma,
    }
    with np.errstate(invalid="ignore", divide="ignore"):
        z = [abs(row[f"{k}_err_px"]) / row[f"{k}_sigma_px"] for k in ("fx", "u0")]
    row["err_over_sigma"] = max(z) if all(math.isfinite(v) for v in z) else math.nan
    return row


def _paper_edges(data: SessionData, variant: str):
    """(u_px, theta_rad, mask) of the edges the paper's solver uses in `variant`."""
    u_col, theta_col = edges_mod.EDGE_VARIANTS[variant]
    use = edges_mod.solver_edges(data.edges, variant)
    return data.edges[u_col][use], np.radians(data.edges[theta_col][use]), use


def run_published(data: SessionData, solver: paper.PaperSettings) -> dict:
    """The paper as published (see the module docstring)."""
    u, th, use = _paper_edges(data, "pixel")
    row = {"method": "paper_published", "n_edges": int(use.sum())}
    if u.size < solver.min_edges:
        return {**row, "converged": False, "failure": f"only {u.size} edges with a crossing"}
    try:  # history_rounds=1: the rounds end where the rule is met (or at max_rounds)
        r = paper.section24_rounds(u, th, data.u_m_px, replace(solver, history_rounds=1))
    except FAILURES as e:
        return {**row, "converged": False, "failure": problem_of(e)}
    rule = r.stop_rule
    failure = "" if rule.met else f"the paper's rule not met in {rule.rounds_run} rounds"
    failure += f" ({rule.failure})" if rule.failure else ""
    nan = math.nan
    return {
        **row,
        **estimate_row(data, r.params, nan, nan),
        "converged": rule.met,
        "failure": failure,
    }


def paper_errors(data: SessionData, use, u_sigma_px: float) -> dict:
    """The edges' error model of the paper block (`paper.edge_errors`' keywords): the
    edge noise, each crossing's theta_sigma_deg (NaN ones at the median of the others;
    none where the edge stage gives none) and the stripe's reference pan error."""
    errors = {"u_sigma_px": u_sigma_px}
    sig = np.asarray(data.edges.get("theta_sigma_deg", np.full(use.size, np.nan)))[use]
    ok = np.isfinite(sig) & (sig > 0)
    if np.any(ok):
        errors["theta_sigma_rad"] = np.radians(np.where(ok, sig, np.median(sig[ok])))
    accuracy = data.meta["turntable"].get("accuracy_deg")
    if accuracy is not None:
        errors["stripe"] = np.asarray(data.edges["stripe"])[use]
        errors["reference_sigma_rad"] = math.radians(float(accuracy))
    return errors


def run_least_squares(data: SessionData, st: BenchSettings) -> dict:
    """The paper block: least squares of eq. 15 on sub-pixel edges (module docstring)."""
    u, th, use = _paper_edges(data, "subpixel")
    row = {"method": "paper_subpixel", "n_edges": int(use.sum())}
    try:
        errors = paper_errors(data, use, st.u_sigma_px)
        sol = paper.solve_paper(u, th, data.u_m_px, st.solver, **errors)
    except FAILURES as e:
        return {**row, "converged": False, "failure": problem_of(e)}
    row.update(estimate_row(data, sol.params, sol.fx_sigma_px, sol.u0_sigma_px))
    row.update(converged=bool(sol.converged), failure="" if sol.converged else sol.message)
    if not sol.converged:
        return row
    t = data.truth
    truth = np.array([t["fx"], t["u0"], t["k1"], t["k2"]])
    noise = data.noise_px if data.noise_px is not None else st.u_sigma_px
    try:
        cov = paper.least_squares_bound(th, data.u_m_px, truth, **{**errors, "u_sigma_px": noise})
        row["crb_ls_fx_px"], row["crb_ls_u0_px"] = np.sqrt(np.diag(cov))[:2]
        one_round = replace(st.solver, max_rounds=1, history_rounds=1)  # LS: start-free
        sens = common_offset_sensitivity(u, th, data.u_m_px, settings=one_round, **errors)
        row["fx_per_px"], row["u0_per_px"] = sens.fx_px_per_px, sens.u0_px_per_px
    except FAILURES:
        pass  # NaN bound / sensitivity: the row says so by its empty cells
    return row


def run_fit(data: SessionData, settings: linefit.FitSettings) -> dict:
    """The generalised fit from the tracked edges alone, with its cross-validation; its
    sigmas the stated ones (mrcal.yaml's fx_sigma_px, u0_sigma_px: the covariance's
    with the held globals' and the systematic turntable allowance's shares)."""
    row = {"method": "mrcal", "n_obs": int(np.asarray(data.obs["u_px"]).size)}
    try:
        fit = linefit.fit_session(data.obs, data.meta, settings, initial=None)
    except FAILURES as e:
        return {**row, "converged": False, "failure": problem_of(e)}
    v, s = fit.values, fit.stated_sigmas()
    params = (v["fx"], v["u0"], v["k1"], v["k2"])
    row.update(estimate_row(data, params, s["fx"], s["u0"]))
    row.update(
        converged=bool(fit.converged),
        failure="" if fit.converged else f"did not converge: {fit.message}",
        c_z_mm=v["c_z"],
        held=" ".join(sorted(fit.held)),
        free_names=fit.free_names,
        psi_free=fit.psi_free,
        noise_fit_px=fit.noise_px,
    )
    cv = getattr(fit, "cross_validation", None)  # the split-half check, where the fit has it
    if cv is not None:
        row.update(cv_ok="yes" if cv.ok else "no", cv_worst_sigma=float(cv.worst_sigma))
    return row


def run_fit_no_head(data: SessionData, settings: linefit.FitSettings) -> dict:
    """The fit of a pan_over_tilt session with turntable.head left out (module docstring)."""
    meta = {**data.meta, "turntable": dict(data.meta["turntable"])}
    meta["turntable"].pop("head")
    row = {"method": NO_HEAD_METHOD, "n_obs": int(np.asarray(data.obs["u_px"]).size)}
    try:
        st = replace(settings, unstated_head="widen", cross_validation=False)
        fit = linefit.fit_session(data.obs, meta, st)
    except FAILURES as e:
        return {**row, "converged": False, "failure": problem_of(e)}
    v, s = fit.values, fit.stated_sigmas()
    bias = fit.unstated_head_px or {"fx": 0.0, "u0": 0.0}
    sigma = {q: math.hypot(s[q], bias[q]) if s[q] is not None else math.nan for q in bias}
    row.update(estimate_row(data, (v["fx"], v["u0"], v["k1"], v["k2"]), *sigma.values()))
    row.update(
        converged=bool(fit.converged),
        failure="" if fit.converged else f"did not converge: {fit.message}",
        c_z_mm=v["c_z"],
        held=" ".join(sorted(fit.held)),
    )
    return row


def fit_bounds(data: SessionData, fit_row: dict, st: BenchSettings) -> dict:
    """crb_* (the fit's free set and psi layout) and crb_axis_* (the centre held on the
    axis) at the truth, with the edge noise (rendered: the fit's measured noise)."""
    noise = data.noise_px if data.noise_px is not None else fit_row.get("noise_fit_px")
    if noise is None or not math.isfinite(noise):
        return {}
    free = fit_row.get("free_names") or [
        n for n in ("fx", "u0", "k1", "k2", "c_z", "c_x") if n != "c_x" or data.truth["c_z"]
    ]
    obs = data.ideal_observations(st.edges)
    out = {"edge_noise_px": float(noise)}
    for key, names, psi in (
        ("crb", free, fit_row.get("psi_free")),
        ("crb_axis", [n for n in free if not n.startswith("c_")], None),
    ):
        try:
            b = linefit.cramer_rao_bound(obs, data.meta, data.truth, noise, names, st.fit, psi)
        except FAILURES:  # singular: NaN
            continue
        out[f"{key}_fx_px"], out[f"{key}_u0_px"] = b["fx"], b["u0"]
    return out


INTERNAL_KEYS = ("free_names", "psi_free", "noise_fit_px")


def session_rows(data: SessionData, st: BenchSettings) -> list[dict]:
    """The three methods on one session (and `mrcal_no_head` on a pan_over_tilt head's);
    one row per method (without the scenario's columns), every row with the session's
    bounds and edge counts."""
    cone = head.Head.from_meta(data.meta).cone
    methods = (*SESSION_METHODS, NO_HEAD_METHOD) if cone else SESSION_METHODS
    common = {
        "flat_field": data.flat_field,
        "data": data.data,
        "board_mm": f"{data.board_distance_mm:g}",
        "edge_noise_px": data.noise_px if data.noise_px is not None else math.nan,
    }
    if data.edges is None:  # the edge stage refused it: no method runs
        return [
            {**common, "method": m, "converged": False, "failure": data.failure} for m in methods
        ]
    common["n_tracks"] = int(np.asarray(data.edges["theta_deg"]).size)
    common["n_crossings"] = int(np.isfinite(data.edges["theta_deg"]).sum())
    common["n_obs"] = int(np.asarray(data.obs["u_px"]).size)
    if data.data == "rendered":  # the image's position errors common to the crossings
        common["crossing_bias_px"] = crossing_bias_px(data, st.edges)
    rows = [run_published(data, st.solver), run_least_squares(data, st), run_fit(data, st.fit)]
    common.update(fit_bounds(data, rows[2], st))
    if cone:
        rows.append(run_fit_no_head(data, st.fit))
    return [{**common, **{k: v for k, v in r.items() if k not in INTERNAL_KEYS}} for r in rows]


def paper_block(edges: dict, meta: dict, u_sigma_px: float) -> tuple[dict, dict]:
    """(paper block, applicability) as the workflow's solve_paper writes them: eq. 15 by
    least squares on the sub-pixel reference edges (`benchmarks.methods`' weights), no
    result where it folds the line (`steps._monotonic_over_sensor`), Section 3.3 from its
    fx (the nominal one without a result)."""
    data = SessionData(None, meta, {}, "", "", u_sigma_px, edges, None)
    u, th, use = _paper_edges(data, "subpixel")
    sensor = meta["sensor"]
    settings = paper.PaperSettings()
    u_m = float(sensor.get("image_center_px", (int(sensor["pixels"]) - 1) / 2))
    try:
        errors = paper_errors(data, use, u_sigma_px)
        block = paper.solve_paper(u, th, u_m, settings, **errors).to_dict()
    except FAILURES as e:
        block = steps.unsolved_paper_block(e, u.size, settings)
    block = steps._monotonic_over_sensor(block, int(sensor["pixels"]))
    solved = bool(block["converged"])
    nominal = meta["nominal_focal_length_mm"] * 1e3 / sensor["pixel_pitch_um"]
    appl = paper.applicability(
        block["fx_px"] if solved else nominal,
        block["u0_px"] if solved else u_m,
        int(sensor["pixels"]),
        float(meta["turntable"]["step_deg"]),
    )
    return block, appl


def answer_of_record(fit_block: dict, paper_blocks: tuple[dict, dict], meta: dict) -> dict:
    """calibration.yaml's `recommended` block of a session from its mrcal and paper blocks,
    through the reader (`record.parse_calibration`) and `linecal.recommend`."""
    block, appl = paper_blocks
    doc = {
        "session_path": f"bench/{meta['lens']}",
        "lens": meta["lens"],
        "session": meta.get("session", "benchmark"),
        "nominal_focal_length_mm": meta["nominal_focal_length_mm"],
        "sensor": meta["sensor"],
        "paper": block,
        "mrcal": fit_block,
        "applicability": appl,
        "board_distance_mm": (meta.get("board") or {}).get("distance_mm"),
    }
    return recommend(parse_calibration(doc, "bench/calibration.yaml")).to_dict()
