"""The per-session stages of the workflow as functions of files: read, compute, write.

    simulate(cfg["simulation"], "06mm", 1, "data/synthetic/06mm/s01")
    extract_edges(session_yaml, captures, turntable, "edges.vnl", "observations.vnl.gz")
    solve_paper(session_yaml, "edges.vnl", "paper.yaml", cfg["paper_solver"], "subpixel")
    fit_mrcal(session_yaml, "observations.vnl.gz", "mrcal.yaml", "camera.cameramodel",
              "residuals.vnl.gz", paper_yaml="paper.yaml", settings=cfg["mrcal_fit"])

Each is the whole work of the rule of the same name (scripts/<rule>.py calls it
through linecal.workflow.stage.run_rule); the math is in linecal.simulate,
linecal.edges, linecal.paper and linecal.linefit. Every output carries its
provenance and is written to a temporary name and renamed; bad input is a
LinecalError (file, problem, fix). No Snakemake here: the functions take paths
and plain config blocks.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
from pathlib import Path

import numpy as np

from linecal import config, edges, fileio, paper, provenance, session, vnlog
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
    """(edges, observations) of a loaded session with the config's `edges` settings."""
    return edges.extract_session(
        s.image,  # PNG samples: made linear stripe by stripe
        s.stripe,
        s.pan_deg,
        s.reference_row,
        s.u_m_px,
        s.fx_guess_px,
        config.settings(edges.EdgeSettings, settings, "edges"),
        source=source,
        progress=progress,
    )


def extract_edges(
    session_yaml, captures, turntable, edges_out, observations_out, settings: dict | None = None
) -> None:
    """edges.vnl (one row per edge: u_i and theta_i of both variants) and
    observations.vnl.gz (one row per edge per capture) of one session."""
    s = session.load_session_files(session_yaml, captures, turntable)
    LOG.info(
        "%s: %d captures x %d px, %d stripes", s.directory, *s.image.shape, len(s.reference_row)
    )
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
    prov = provenance.record(
        "extract_edges",
        {"session_yaml": session_yaml, "captures": captures, "turntable": turntable},
        {"edges": dict(settings or {})},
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


def solve_paper(
    session_yaml, edges_vnl, out, solver: dict | None = None, edges_variant: str = "subpixel"
) -> None:
    """paper.yaml: the paper's solver (eqs. 5-11, 16; Sections 2.2-2.4) on the reference
    edges of every stripe, its iteration history, sigmas and Section 3.3's check.

    A solve that does not converge is an error (the paper: the data are wrong,
    recapture), except outside Section 3.3's range, where it is kept with
    converged: false; a session outside that range is marked applicability.ok: false.
    """
    meta = session.read_session_meta(session_yaml)
    u_col, theta_col = edges.EDGE_VARIANTS[edges_variant]
    table = vnlog.read_numeric(edges_vnl, ("in_reference", u_col, theta_col))
    use = edges.solver_edges(table, edges_variant)
    u_px, theta_rad = table[u_col][use], np.radians(table[theta_col][use])
    u_m = float(meta["sensor"]["image_center_px"])
    LOG.info("%d edges (%s variant), u_m = %.2f px", int(use.sum()), edges_variant, u_m)
    settings = config.settings(paper.PaperSettings, solver, "paper_solver")
    sol = paper.solve_paper(u_px, theta_rad, u_m, settings)
    for r in sol.joint_history:
        LOG.info(
            "Section 2.4 round %d: fx %.3f u0 %.3f k1 %.5f k2 %.5f",
            *(r.iteration, r.fx_px, r.u0_px, r.k1, r.k2),
        )
    appl = paper.applicability(
        sol.fx_px, sol.u0_px, int(meta["sensor"]["pixels"]), float(meta["turntable"]["step_deg"])
    )
    _judge_paper(sol, appl, edges_vnl)
    unc = paper.paper_uncertainty(u_px, theta_rad, u_m, sol)
    block = {**sol.to_dict(), "edges_variant": edges_variant}
    block.update({k: unc[k] for k in ("fx_sigma_px", "u0_sigma_px", "k1_sigma", "k2_sigma")})
    block["covariance_fx_u0_k1_k2"] = unc["covariance"]
    prov = provenance.record(
        "solve_paper",
        {"session_yaml": session_yaml, "edges": edges_vnl},
        {"paper_solver": dict(solver or {}), "paper_edges": edges_variant},
    )
    provenance.write_yaml_with_provenance(
        out,
        {"paper": block, "applicability": appl},
        prov,
        header=f"the paper's solver on {edges_vnl}",
    )
    LOG.info(
        "fx %.2f px, u0 %.2f px, k1 %.5f, k2 %.5f after %d rounds",
        *(sol.fx_px, sol.u0_px, sol.k1, sol.k2, sol.iterations),
    )


def _judge_paper(sol, appl: dict, edges_vnl) -> None:
    """The paper's rule on a solve that did not converge, and Section 3.3's warning."""
    if not sol.converged and appl["ok"]:
        raise LinecalError(
            edges_vnl,
            f"the paper's solver did not converge ({sol.message})",
            "recapture the session (the paper, Section 2.2: a solve that does not "
            "converge means the data are wrong)",
        )
    if not sol.converged:
        # outside Section 3.3's range the method makes no claim: not converging there
        # says so, it does not say the data are wrong; the generalised fit still runs
        LOG.warning(
            "the paper's solver did not converge, as Section 3.3 warns for a lens outside "
            "its range; its block is kept with converged: false and left out of Tables 1-5"
        )
    if not appl["ok"]:
        LOG.warning(
            "outside the paper's stated range (Section 3.3): beta %.5f deg <= alpha "
            "%.5f deg; results are marked applicability.ok: false",
            appl["beta_deg"],
            appl["alpha_deg"],
        )


# --------------------------------------------------------------- fit_mrcal -----


def read_observations(path) -> dict[str, np.ndarray]:
    """The columns of observations.vnl.gz the fit needs, rows with finite values only."""
    table = vnlog.read_numeric(path, OBS_COLUMNS)
    ok = np.isfinite(table["u_px"]) & np.isfinite(table["pan_deg"])
    for c in ("row", "stripe", "edge"):
        ok &= np.isfinite(table[c])
    if not ok.any():
        raise LinecalError(path, "no observation has a finite u_px", "rerun the edge stage")
    obs = {c: table[c][ok] for c in OBS_COLUMNS}
    for c in ("row", "stripe", "edge"):
        obs[c] = obs[c].astype(np.int64)
    return obs


def read_initial(paper_yaml) -> dict | None:
    """fx_px, u0_px, k1, k2 of the paper's solution (paper.yaml, `paper:` block)."""
    if not paper_yaml:
        return None
    block = session.read_yaml_mapping(paper_yaml, "paper.yaml").get("paper")
    if not isinstance(block, dict) or not {"fx_px", "u0_px"} <= set(block):
        raise LinecalError(
            paper_yaml,
            "no paper: block with fx_px and u0_px",
            "pass the paper.yaml of the solve_paper rule, or none",
        )
    return {k: block.get(k) for k in ("fx_px", "u0_px", "k1", "k2")}


def write_cameramodel_atomic(model, path, note: str) -> None:
    """mrcal writes to a path: write a temporary .cameramodel beside `path`, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".cameramodel", dir=path.parent)
    os.close(fd)
    try:
        model.write(tmp, note=note)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def fit_mrcal(
    session_yaml,
    observations_vnl,
    out_yaml,
    out_model,
    out_residuals,
    paper_yaml=None,
    settings: dict | None = None,
):
    """mrcal.yaml, camera.cameramodel and residuals.vnl(.gz) of the generalised fit
    (linecal.linefit) of every observation, started from the paper's solution.

    mrcal.yaml's `mrcal:` block: intrinsics, sigmas, axis offset, turntable
    terms, distortion band, rejected observations; the cameramodel has
    imagersize (pixels, 1) and rt_cam_ref zero, its provenance in a sidecar
    (mrcal keeps no extra keys); residuals: one row per observation. Returns
    the linefit.LineFit.
    """
    from linecal import linefit  # imports mrcal: only where the fit runs

    meta = session.read_session_meta(session_yaml)
    obs = read_observations(observations_vnl)
    fs = config.settings(linefit.FitSettings, settings, "mrcal_fit")
    initial = read_initial(paper_yaml)
    name = f"{meta['lens']}/{meta['session']}"
    LOG.info(
        "%s: %d observations, %s, initial intrinsics from %s",
        *(name, obs["u_px"].size, fs.lensmodel, paper_yaml or "the nominal focal length"),
    )
    fit = linefit.fit_session(obs, meta, fs, initial, progress=LOG.info)
    block = fit.to_dict()
    _log_fit(fit, block)
    inputs = {"session_yaml": session_yaml, "observations": observations_vnl}
    inputs |= {"paper": paper_yaml} if paper_yaml else {}
    prov = provenance.record("fit_mrcal", inputs, {"mrcal_fit": dict(settings or {})})
    listed = ", ".join(map(str, inputs.values()))
    provenance.write_yaml_with_provenance(
        out_yaml,
        {"mrcal": block},
        prov,
        header=f"linecal generalised line-projection fit of {name}\ninputs: {listed}",
    )
    note = _cameramodel_note(fit, block, meta, name, Path(session_yaml).parent, listed)
    write_cameramodel_atomic(linefit.cameramodel(fit, meta["sensor"]["pixels"]), out_model, note)
    provenance.write_sidecar(out_model, prov)
    _write_residuals(out_residuals, obs, fit, name, prov)
    return fit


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


def _cameramodel_note(fit, block: dict, meta: dict, name: str, directory: Path, inputs) -> str:
    return (
        f"linecal fit_mrcal: session {name} ({directory})\n"
        f"inputs: {inputs}\n"
        "method: generalised line-projection fit (linecal.linefit): every edge observation, "
        f"{fit.lensmodel}, axis offset and turntable terms, per-capture pan errors; "
        f"fx {fit.fx_px:.3f} +- {block['fx_sigma_px']:.3f} px, "
        f"u0 {fit.u0_px:.3f} +- {block['u0_sigma_px']:.3f} px, rms {fit.rms_px:.4f} px\n"
        f"a line camera: imagersize ({meta['sensor']['pixels']}, 1), only q[0] is meaningful"
    )


def _write_residuals(path, obs: dict, fit, name: str, prov: dict) -> None:
    table = {
        **{c: obs[c] for c in OBS_COLUMNS},
        "residual_px": fit.residual_px,
        "rejected": fit.rejected_mask.astype(np.int64),
    }
    comments = [
        f"linecal fit_mrcal residuals of {name}",
        "residual_px = u_px - the fitted model's u; rejected = 1: not used in the fit",
    ]
    text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(table, RESIDUAL_FORMATS, comments), prov
    )
    fileio.write_bytes_atomic(path, vnlog.encode(text, path))
