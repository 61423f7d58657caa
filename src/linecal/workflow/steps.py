"""The per-session stages of the workflow as functions of files: read, compute, write.

    simulate(cfg["simulation"], "06mm", 1, "data/synthetic/06mm/s01")
    extract_edges(session_yaml, captures, turntable, "edges.vnl", "observations.vnl.gz",
                  cfg["edges"], flat_png=None, dark_png=None)
    solve_paper(session_yaml, "edges.vnl", "paper.yaml", cfg["paper_solver"], "subpixel",
                observations_vnl="observations.vnl.gz")
    fit_mrcal(session_yaml, "observations.vnl.gz", "mrcal.yaml", "residuals.vnl.gz",
              settings=cfg["mrcal_fit"])

Each is the whole work of the rule of the same name (scripts/<rule>.py calls it
through linecal.workflow.stage.run_rule); the math is in linecal.simulate,
linecal.edges, linecal.paper and linecal.linefit. Every output carries its
provenance and is written to a temporary name and renamed; bad input is a
LinecalError (file, problem, fix). No Snakemake here: the functions take paths
and plain config blocks.

The two methods run side by side on the edges and neither needs the other:
solve_paper always writes paper.yaml and fit_mrcal always writes mrcal.yaml,
a method that cannot give a result saying so (`converged: false` and its
`message`); the calibration rule (linecal.calibration) fails a session only
when neither did.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal import config, edges, fileio, head, lensmodel, paper, provenance, session, vnlog
from linecal import simulate as simulator
from linecal.errors import LinecalError

LOG = logging.getLogger(__name__)

EDGE_FORMATS = {
    "u_ref_px": "%.5f",
    "theta_deg": "%.7f",
    "theta_sigma_deg": "%.3e",
    "theta_nearest_deg": "%.7f",
}
OBS_FORMATS = {
    "pan_deg": "%.7f",
    "u_px": "%.4f",
    "contrast": "%.4f",
    "width_px": "%.3f",
    "fit_rms": "%.5f",
}
OBS_COLUMNS = ("row", "stripe", "edge", "pan_deg", "u_px")  # what the generalised fit reads
RESIDUAL_FORMATS = {"pan_deg": "%.6f", "u_px": "%.4f", "residual_px": "%.5f"}
# the failures of a method's math that leave the other method's result standing (a
# bug elsewhere, a TypeError or KeyError, still stops the stage)
METHOD_FAILURES = (LinecalError, ValueError, ArithmeticError)


# ---------------------------------------------------------------- simulate -----


def simulate(simulation: dict, lens_key: str, index: int, out_dir: str | Path) -> list[Path]:
    """One synthetic session of the built-in rig (session.yaml, captures.png,
    turntable.vnl, truth.yaml, and flat.png / dark.png for a catalog entry with a
    `flat_field` block) into `out_dir`; the same arguments give the same bytes."""
    spec, seeds = simulator.session_spec(simulation, lens_key, index)
    LOG.info("simulating %s session %s into %s", lens_key, spec["session_id"], out_dir)
    sim = simulator.simulate_session(spec, seeds, progress=LOG.info)
    stripes = sim.turntable["stripe"]
    counts = {int(s): int((stripes == s).sum()) for s in set(stripes)}
    LOG.info(
        "%d captures x %d px, %d stripes (%s captures each)",
        *sim.image.shape,
        len(counts),
        sorted(set(counts.values())),
    )
    paths = session.write_session(
        out_dir, sim.meta, sim.image, sim.turntable, sim.truth, flat=sim.flat, dark=sim.dark
    )
    for p in paths:
        LOG.info("wrote %s (%d bytes)", p, p.stat().st_size)
    return paths


# ----------------------------------------------------------- extract_edges -----


def session_edges(s: session.Session, settings: dict | None = None, source=None, progress=None):
    """(edges, observations) of a loaded session with the config's `edges` settings,
    flat-field corrected when the session has a flat: s.flat_field is applied inside the
    edge kernels, per row once its samples are linear (no float copy of the captures)."""
    return edges.extract_session(
        s.image,  # PNG samples: made linear row by row in the kernels
        s.stripe,
        s.pan_deg,
        s.reference_row,
        s.u_m_px,
        s.fx_guess_px,
        config.settings(edges.EdgeSettings, settings, "edges"),
        source=source,
        progress=progress,
        flat_field=s.flat_field,
    )


def extract_edges(
    session_yaml,
    captures,
    turntable,
    edges_out,
    observations_out,
    settings: dict | None = None,
    flat_png=None,
    dark_png=None,
    data_root=None,
) -> None:
    """edges.vnl (one row per edge: u_i and theta_i of both variants) and
    observations.vnl.gz (one row per edge per capture) of one session.

    flat_png / dark_png (the rule's inputs when the session has them; None: the
    files beside the captures, if any) correct the captures first; their files
    and FlatField.summary() are recorded in the provenance of both outputs.
    With `data_root` (the workflow's data_dir), a file that resolves outside it
    (a symlink out) is refused, as linecal-check refuses it.
    """
    s = session.load_session_files(
        session_yaml, captures, turntable, flat_png=flat_png, dark_png=dark_png, data_root=data_root
    )
    LOG.info(
        "%s: %d captures x %d px, %d stripes", s.directory, *s.image.shape, len(s.reference_row)
    )
    if s.flat_field is not None:
        LOG.info("flat-field correction: %s", s.flat_field.summary())
    edge_table, obs_table = session_edges(s, settings, str(captures), progress=LOG.info)
    ref = edge_table["in_reference"].astype(bool)
    crossed = ref & np.isfinite(edge_table["theta_deg"])
    LOG.info(
        "%d edge tracks, %d in the reference captures, %d reach u_m; %d observations",
        len(edge_table["edge"]),
        int(ref.sum()),
        int(crossed.sum()),
        len(obs_table["row"]),
    )
    comments = [
        f"linecal edges of {s.directory}",
        f"image centre u_m = {s.u_m_px} px",
        "theta: pan at the u_m crossing minus the reference pan, degrees",
    ]
    names = ("session_yaml", "captures", "turntable", "flat", "dark")
    prov = provenance.record(
        "extract_edges",
        dict(zip(names, s.input_files(), strict=False)),
        {"edges": dict(settings or {})},
        extra={"flat_field": s.flat_field.summary()} if s.flat_field is not None else None,
    )
    edges_text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(edge_table, EDGE_FORMATS, comments), prov
    )
    obs_text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(obs_table, OBS_FORMATS, comments[:1]), prov
    )
    fileio.write_bytes_atomic(observations_out, vnlog.encode(obs_text, observations_out))
    fileio.write_bytes_atomic(edges_out, vnlog.encode(edges_text, edges_out))


# ------------------------------------------------------------- solve_paper -----


def position_noise_px(obs: dict[str, np.ndarray]) -> float:
    """1-sigma of one edge position (px), from the tracks themselves: the third
    differences of u over four consecutive captures of a track (a smooth motion
    leaves ~0 there), robustly (MAD), over sqrt(20). It includes the per-capture
    pan jitter (a few thousandths of a pixel per 1e-4 deg), so it errs high. NaN
    when no track has four consecutive captures."""
    key = np.lexsort((obs["row"], obs["edge"], obs["stripe"]))
    row, u = obs["row"][key], obs["u_px"][key]
    track = obs["stripe"][key] * (int(obs["edge"].max()) + 1) + obs["edge"][key]
    consecutive = (np.diff(row) == 1) & (np.diff(track) == 0)
    run = consecutive[:-2] & consecutive[1:-1] & consecutive[2:]
    d3 = (u[3:] - 3 * u[2:-1] + 3 * u[1:-2] - u[:-3])[run]
    if d3.size == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(d3 - np.median(d3))) / math.sqrt(20.0))


@dataclass
class PaperEdges:
    """The edges the paper's solver uses and their error model (paper.edge_errors)."""

    u_px: np.ndarray
    theta_rad: np.ndarray
    sigmas: dict  # u_sigma_px, theta_sigma_rad, stripe, reference_sigma_rad (or empty)
    note: str  # how the edges are weighted, for the log and paper.yaml
    stripe: np.ndarray  # of each edge, as in edges.vnl
    edge: np.ndarray


def paper_edges(edges_vnl, observations_vnl, meta: dict, variant: str) -> PaperEdges:
    """u_i, theta_i of the reference edges (`variant`) and, when edges.vnl carries
    theta_sigma_deg (linecal's crossings), their weights: theta's sigma, the
    positions' noise (`position_noise_px`) and, with turntable.accuracy_deg
    stated, the reference pan's error common to every theta_i of a stripe."""
    u_col, theta_col = edges.EDGE_VARIANTS[variant]
    columns = vnlog.read(edges_vnl)[0]
    weighted = variant == "subpixel" and "theta_sigma_deg" in columns
    wanted = ("in_reference", "stripe", "edge", u_col, theta_col)
    table = vnlog.read_numeric(edges_vnl, wanted + (("theta_sigma_deg",) if weighted else ()))
    use = edges.solver_edges(table, variant)
    u_px, theta_rad = table[u_col][use], np.radians(table[theta_col][use])
    ids = (table["stripe"][use].astype(np.int64), table["edge"][use].astype(np.int64))
    if not weighted or observations_vnl is None:
        why = "no observations to measure the positions' noise from"
        if not weighted:
            why = (
                "the paper's variant" if variant == "pixel" else "edges.vnl has no theta_sigma_deg"
            )
        return PaperEdges(u_px, theta_rad, {}, f"unweighted ({why})", *ids)
    theta_sigma = np.radians(table["theta_sigma_deg"][use])
    noise = position_noise_px(read_observations(observations_vnl))
    if not (np.all(np.isfinite(theta_sigma) & (theta_sigma > 0)) and noise > 0):
        return PaperEdges(
            u_px, theta_rad, {}, "unweighted (a crossing or the noise has no sigma)", *ids
        )
    sigmas = {"u_sigma_px": noise, "theta_sigma_rad": theta_sigma}
    note = f"weighted: theta_sigma_deg per edge, u_sigma_px {noise:.4f} (the tracks' noise)"
    accuracy = meta["turntable"].get("accuracy_deg")
    if accuracy:
        sigmas |= {"stripe": table["stripe"][use], "reference_sigma_rad": math.radians(accuracy)}
        note += f", reference pan error {accuracy:g} deg per stripe (turntable.accuracy_deg)"
    return PaperEdges(u_px, theta_rad, sigmas, note, *ids)


def solve_paper(
    session_yaml,
    edges_vnl,
    out,
    solver: dict | None = None,
    edges_variant: str = "subpixel",
    observations_vnl=None,
) -> None:
    """paper.yaml: the least-squares solution of the paper's model (eqs. 5, 15; linecal.paper)
    on the reference edges of every stripe, its Section 2.2/2.4 rounds, sigmas, the paper's
    stop rule and Section 3.3's check.

    Always written: a solve without a result (too few crossings, edges that do not
    determine the four unknowns, eq. 8 / eq. 11 without an answer) has converged:
    false and its message; Section 3.3's check then uses the nominal focal length.
    The edges are weighted (`paper_edges`) when edges.vnl has theta_sigma_deg and
    observations.vnl.gz is given (the positions' noise). A bad paper_solver
    setting is an error (nothing written).
    """
    meta = session.read_session_meta(session_yaml)
    settings = config.settings(paper.PaperSettings, solver, "paper_solver")
    sensor = meta["sensor"]
    u_m = float(sensor["image_center_px"])
    pe = paper_edges(edges_vnl, observations_vnl, meta, edges_variant)
    LOG.info("%d edges (%s variant), u_m = %.2f px, %s", pe.u_px.size, edges_variant, u_m, pe.note)
    try:
        sol = paper.solve_paper(pe.u_px, pe.theta_rad, u_m, settings, **pe.sigmas)
        block = sol.to_dict() | {"rejected_edges": _rejected_edges(sol, pe)}
    except METHOD_FAILURES as e:
        block = unsolved_paper_block(e, pe.u_px.size, settings)
    block |= {"edges_variant": edges_variant, "weights": pe.note}
    block = _monotonic_over_sensor(block, int(sensor["pixels"]))
    _log_paper(block, settings)
    solved = block["converged"]
    fx_px = (
        block["fx_px"]
        if solved
        else meta["nominal_focal_length_mm"] * 1e3 / sensor["pixel_pitch_um"]
    )
    appl = paper.applicability(
        fx_px,
        block["u0_px"] if solved else u_m,
        int(sensor["pixels"]),
        float(meta["turntable"]["step_deg"]),
    )
    appl["fx_from"] = "paper" if solved else "nominal focal length"
    _warn_applicability(appl)
    prov = provenance.record(
        "solve_paper",
        {"session_yaml": session_yaml, "edges": edges_vnl}
        | ({"observations": observations_vnl} if pe.sigmas else {}),
        {"paper_solver": dict(solver or {}), "paper_edges": edges_variant},
    )
    provenance.write_yaml_with_provenance(
        out,
        {"paper": block, "applicability": appl},
        prov,
        header=f"the paper's model solved on {edges_vnl}",
    )


def _monotonic_over_sensor(block: dict, pixels: int) -> dict:
    """The paper block, no result where its k1, k2 fold the line over somewhere on the
    sensor (eq. 15 not monotonic there: no pixel-to-ray map; the edges it was fitted on
    may all lie where it is): converged false, the values kept as the last iterate."""
    if not block.get("converged"):
        return block
    u = np.linspace(0.0, pixels - 1.0, 201)
    try:
        lensmodel.displacement_px(u, block["fx_px"], block["u0_px"], block["k1"], block["k2"])
    except ValueError:
        message = (
            "the least-squares k1, k2 fold the line over on the sensor (eq. 15 is not "
            "monotonic between pixel 0 and the last): no pixel-to-ray map, so no result"
        )
        return block | {"converged": False, "message": message, "not_a_result": message}
    return block


def _rejected_edges(sol: paper.PaperSolution, pe: PaperEdges) -> list[dict]:
    """The edges the least squares left out as gross outliers, as edges.vnl names them."""
    return [
        {"stripe": int(pe.stripe[i]), "edge": int(pe.edge[i]), "residual_px": float(r)}
        for i, r in zip(np.flatnonzero(sol.rejected), sol.residuals_px[sol.rejected], strict=True)
    ]


def unsolved_paper_block(error: Exception, n_edges: int, settings: paper.PaperSettings) -> dict:
    """The paper block of a solve that raised on valid edges (eq. 8 / eq. 11 without an
    answer in round 0): no values, the error as the message."""
    message = f"{error.problem}; {error.fix}" if isinstance(error, LinecalError) else f"{error}"
    nan = math.nan
    return {
        **dict.fromkeys(("fx_px", "u0_px", "k1", "k2", "tan_theta0"), nan),
        "converged": False,
        "iterations": 0,
        "message": message,
        "n_edges": int(n_edges),
        "stop_rule": {"met": False, "round": None, "rounds_run": 0, "failure": message},
        "history": {"distortion_step": settings.distortion_step, "intrinsics": [], "joint": []},
    }


def _log_paper(block: dict, settings: paper.PaperSettings) -> None:
    for r in block["history"]["joint"]:
        LOG.info(
            "Section 2.4 round %d: fx %.3f u0 %.3f k1 %.5f k2 %.5f",
            *(r["iteration"], r["fx_px"], r["u0_px"], r["k1"], r["k2"]),
        )
    rule = block["stop_rule"]
    LOG.info(
        "the paper's stop rule (reported, not decisive): %s after %d rounds%s",
        f"met at round {rule['round']}" if rule["met"] else "not met",
        rule["rounds_run"],
        f" ({rule['failure']})" if rule.get("failure") else "",
    )
    if not block["converged"]:
        LOG.warning(
            "the paper's model has no least-squares solution here: %s; paper.yaml says "
            "converged: false (Tables 1-5 leave the session out; the generalised fit still runs)",
            block["message"],
        )
        return
    LOG.info(
        "least squares: fx %.3f +- %.3f px, u0 %.3f +- %.3f px, k1 %.5f, k2 %.5f "
        "(%d Gauss-Newton iterations)",
        *(block["fx_px"], block["fx_sigma_px"], block["u0_px"], block["u0_sigma_px"]),
        *(block["k1"], block["k2"], block["iterations"]),
    )
    if block.get("n_rejected"):
        LOG.warning(
            "least squares left out %d of %d edges as gross outliers (beyond %g robust sigmas; "
            "paper.yaml rejected_edges): a crossing on the wrong edge or a bad capture",
            block["n_rejected"],
            block["n_edges"],
            settings.reject_sigma,
        )


def _warn_applicability(appl: dict) -> None:
    if not appl["ok"]:
        LOG.warning(
            "outside the paper's stated range (Section 3.3): beta %.5f deg <= alpha "
            "%.5f deg (fx from the %s); results are marked applicability.ok: false",
            appl["beta_deg"],
            appl["alpha_deg"],
            appl["fx_from"],
        )


# --------------------------------------------------------------- fit_mrcal -----


def read_initial(paper_yaml) -> dict | None:
    """fx_px, u0_px, k1, k2 of a converged paper block (paper.yaml), else None: a start
    for linefit.fit_session where one is wanted (the workflow's fit needs none)."""
    if not paper_yaml:
        return None
    block = session.read_result_yaml(paper_yaml, "paper.yaml").get("paper")
    if not isinstance(block, dict) or not {"fx_px", "u0_px"} <= set(block):
        raise LinecalError(
            paper_yaml,
            "no paper: block with fx_px and u0_px",
            "pass the paper.yaml of the solve_paper rule, or none",
        )
    if block.get("converged") is False:
        return None
    return {k: block.get(k) for k in ("fx_px", "u0_px", "k1", "k2")}


def read_observations(path) -> dict[str, np.ndarray]:
    """The columns of observations.vnl.gz the fit needs, rows with finite values only."""
    table = vnlog.read_numeric(path, OBS_COLUMNS)
    ok = np.isfinite(table["u_px"]) & np.isfinite(table["pan_deg"])
    for c in ("row", "stripe", "edge"):
        ok &= np.isfinite(table[c])
    if not ok.any():
        raise LinecalError(
            path,
            "no observation has a finite u_px: the edge stage tracked no edge",
            "check the captures (contrast, focus, exposure) with linecal-check and rerun",
        )
    obs = {c: table[c][ok] for c in OBS_COLUMNS}
    for c in ("row", "stripe", "edge"):
        obs[c] = obs[c].astype(np.int64)
    return obs


def fit_mrcal(
    session_yaml,
    observations_vnl,
    out_yaml,
    out_residuals,
    settings: dict | None = None,
    turntable_vnl=None,
    out_covariance=None,
):
    """mrcal.yaml and residuals.vnl(.gz) of the generalised fit (linecal.linefit) of every
    observation, started from the nominal focal length (the paper's solve is not needed);
    with out_covariance, intrinsics_covariance.json: the intrinsics' covariance the fit
    has (linecal.tools.fitcovariance, for the hand-over; mrcal.yaml unchanged by it).

    mrcal.yaml's `mrcal:` block: intrinsics, sigmas, axis offset, turntable
    terms, distortion band, rejected observations (and the fit's split-half
    cross-validation when it runs one); residuals: one row per observation.
    A fit that cannot give a result writes `mrcal: {lensmodel, converged: false,
    message}` and residuals without rows. A bad mrcal_fit setting is an error.
    turntable_vnl (default: beside session.yaml) is read, and recorded in the
    provenance, for a pan_over_tilt head or, widening, no head stated
    (linecal.head.reads_turntable).
    Returns the linefit.LineFit, or None.
    """
    from linecal import linefit  # imports mrcal: only where the fit runs

    meta = session.read_session_meta(session_yaml)
    fs = config.settings(linefit.FitSettings, settings, "mrcal_fit")
    name = f"{meta['lens']}/{meta['session']}"
    fit, obs = None, None
    if turntable_vnl is None:
        turntable_vnl = Path(session_yaml).parent / "turntable.vnl"
    try:
        obs = read_observations(observations_vnl)
        # revision 3 (linecal.head): a pan_over_tilt head's tilt per observation
        obs = head.with_tilt(obs, meta, turntable_vnl, fs.unstated_head == "widen")
        LOG.info(
            "%s: %d observations, %s, from the nominal focal length",
            name,
            obs["u_px"].size,
            fs.lensmodel,
        )
        fit = linefit.fit_session(obs, meta, fs, None, progress=LOG.info)
        block = fit.to_dict()
        _log_fit(fit, block)
    except METHOD_FAILURES as e:
        LOG.warning(
            "the generalised fit gave no result: %s", e, exc_info=not isinstance(e, LinecalError)
        )
        block = no_result_block(e, obs, meta, fs)
    inputs = {"session_yaml": session_yaml, "observations": observations_vnl}
    if head.reads_turntable(meta, fs.unstated_head == "widen"):  # read for the tilts
        inputs["turntable"] = turntable_vnl
    prov = provenance.record("fit_mrcal", inputs, {"mrcal_fit": dict(settings or {})})
    listed = ", ".join(map(str, inputs.values()))
    provenance.write_yaml_with_provenance(
        out_yaml,
        {"mrcal": block},
        prov,
        header=f"linecal generalised line-projection fit of {name}\ninputs: {listed}",
    )
    _write_residuals(out_residuals, obs, fit, name, prov)
    if out_covariance is not None:
        from linecal.tools import fitcovariance

        fitcovariance.write_fit_covariance(
            out_covariance, fit, fs.lensmodel, out_yaml, fs.systematic_pan_shapes, prov
        )
    return fit


def no_result_block(error: Exception, obs, meta: Mapping, fs) -> dict:
    """fit_mrcal's mrcal block where the fit of `obs` (None: not read) raised `error`
    (`failed_fit_block`), an unstated head's cone and bound carried into it
    (`linefit.fit.unstated_head_failure`)."""
    from linecal.linefit.fit import unstated_head_failure  # imports mrcal: where a fit ran

    unstated = {} if obs is None else unstated_head_failure(obs, meta, fs, METHOD_FAILURES)
    return failed_fit_block(error, fs.lensmodel, unstated)


def failed_fit_block(error: Exception, lensmodel: str, unstated: Mapping | None = None) -> dict:
    """The mrcal block of a fit that gave no result: the error as the message (and its
    fix), with `unstated`, an unstated head's cone and bound
    (`linefit.fit.unstated_head_failure`; empty without one: the block as before)."""
    if isinstance(error, LinecalError):
        return {
            "lensmodel": lensmodel,
            "converged": False,
            "message": error.problem,
            "fix": error.fix,
            **dict(unstated or {}),
        }
    return {
        "lensmodel": lensmodel,
        "converged": False,
        "message": f"the fit failed ({type(error).__name__}: {error})",
        "fix": "report it with the session (the log has the traceback)",
        **dict(unstated or {}),
    }


def _log_fit(fit, block: dict) -> None:
    if not fit.converged:
        LOG.warning("the fit did not converge: %s", fit.message)
    for pname, why in fit.held.items():
        LOG.info("held %s: %s", pname, why)
    off = block["axis_offset_mm"]
    LOG.info(
        "fx %.3f +- %.3f px, u0 %.3f +- %.3f px, c_z %s mm, rms %.4f px, %d rejected, %.1f s",
        fit.fx_px,
        block["fx_sigma_px"],
        fit.u0_px,
        block["u0_sigma_px"],
        f"{off['z']:.3f}" if not off.get("z_held") else "held",
        fit.rms_px,
        block["n_rejected"],
        fit.runtime_s,
    )
    cv = block.get("cross_validation")
    if isinstance(cv, dict):
        LOG.info(
            "split halves %s: worst %.2f sigma over the sensor",
            "agree" if cv.get("ok") else "DISAGREE",
            cv.get("worst_sigma", math.nan),
        )


def _write_residuals(path, obs: dict | None, fit, name: str, prov: dict) -> None:
    """residuals.vnl.gz: one row per observation; without a fit, the columns alone."""
    columns = (*OBS_COLUMNS, "residual_px", "rejected")
    if fit is None:
        table = {c: np.zeros(0) for c in columns}
    else:
        table = {
            **{c: obs[c] for c in OBS_COLUMNS},
            "residual_px": fit.residual_px,
            "rejected": fit.rejected_mask.astype(np.int64),
        }
    comments = [
        f"linecal fit_mrcal residuals of {name}",
        "residual_px = u_px - the fitted model's u; rejected = 1: not used in the fit"
        if fit is not None
        else "the fit gave no result (mrcal.yaml says why): no rows",
    ]
    text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(table, RESIDUAL_FORMATS, comments), prov
    )
    fileio.write_bytes_atomic(path, vnlog.encode(text, path))
