"""Fit one session with the generalised line-projection model (linecal.linefit, mrcal).

    python scripts/fit_mrcal.py SESSION_DIR/session.yaml OBSERVATIONS.vnl \
        --out mrcal.yaml --model camera.cameramodel --residuals residuals.vnl \
        [--paper paper.yaml] [--settings mrcal_fit.yaml]

Uses every observation of every tracked edge (observations.vnl of the edge
stage), with the paper's solution (paper.yaml) as the initial intrinsics when
given. Writes mrcal.yaml (`mrcal:` block: intrinsics, sigmas, axis offset,
turntable terms, distortion band, rejected observations), camera.cameramodel
(imagersize (pixels, 1), rt_cam_ref zero; its provenance in the sidecar
camera.cameramodel.provenance.yaml, since mrcal keeps no extra keys) and
residuals.vnl (one row per observation; .gz compresses). Every file is written
to a temporary name beside it and renamed.
"""

import argparse
import contextlib
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
# one BLAS thread: jobs run side by side, and a fixed summation order keeps
# the results byte-identical run to run
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from linecal import LinecalError, fileio, linefit, provenance, session, vnlog
from linecal.workflow import stage

OBS_COLUMNS = ("row", "stripe", "edge", "pan_deg", "u_px")
RESIDUAL_FORMATS = {"pan_deg": "%.6f", "u_px": "%.4f", "residual_px": "%.5f"}


def read_observations(path) -> dict[str, np.ndarray]:
    """The columns the fit needs, rows with a finite u_px and pan_deg only."""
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
            "pass the paper.yaml written by scripts/solve_paper.py, or leave --paper out",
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


def run(
    session_yaml,
    observations_vnl,
    out_yaml,
    out_model,
    out_residuals,
    paper_yaml=None,
    settings=None,
    log_path=None,
):
    log = stage.start("fit_mrcal", log_path)
    meta = session.read_session_meta(session_yaml)
    obs = read_observations(observations_vnl)
    try:
        fs = linefit.FitSettings.from_mapping(settings)
    except (TypeError, ValueError) as e:
        raise LinecalError(
            None, f"bad mrcal_fit settings ({e})", "see FitSettings in linecal/linefit.py"
        ) from None
    initial = read_initial(paper_yaml)
    name = f"{meta['lens']}/{meta['session']}"
    log.info(
        "%s: %d observations, %s, initial intrinsics from %s",
        name,
        obs["u_px"].size,
        fs.lensmodel,
        paper_yaml or "the nominal focal length",
    )
    fit = linefit.fit_session(obs, meta, fs, initial, progress=log.info)
    if not fit.converged:
        log.warning("the fit did not converge: %s", fit.message)
    for pname, why in fit.held.items():
        log.info("held %s: %s", pname, why)
    block = fit.to_dict()
    off = block["axis_offset_mm"]
    log.info(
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
    inputs = f"{session_yaml}, {observations_vnl}" + (f", {paper_yaml}" if paper_yaml else "")
    prov = provenance.record(
        "fit_mrcal",
        {
            "session_yaml": session_yaml,
            "observations": observations_vnl,
            **({"paper": paper_yaml} if paper_yaml else {}),
        },
        {"mrcal_fit": dict(settings or {})},
    )
    provenance.write_yaml_with_provenance(
        out_yaml,
        {"mrcal": block},
        prov,
        header=f"linecal generalised line-projection fit of {name}\ninputs: {inputs}",
    )
    note = (
        f"linecal fit_mrcal: session {name} ({Path(session_yaml).parent})\n"
        f"inputs: {inputs}\n"
        "method: generalised line-projection fit (linecal.linefit): every edge observation, "
        f"{fit.lensmodel}, axis offset and turntable terms, per-capture pan errors; "
        f"fx {fit.fx_px:.3f} +- {block['fx_sigma_px']:.3f} px, "
        f"u0 {fit.u0_px:.3f} +- {block['u0_sigma_px']:.3f} px, rms {fit.rms_px:.4f} px\n"
        f"a line camera: imagersize ({meta['sensor']['pixels']}, 1), only q[0] is meaningful"
    )
    write_cameramodel_atomic(linefit.cameramodel(fit, meta["sensor"]["pixels"]), out_model, note)
    provenance.write_sidecar(out_model, prov)
    table = {
        "row": obs["row"],
        "stripe": obs["stripe"],
        "edge": obs["edge"],
        "pan_deg": obs["pan_deg"],
        "u_px": obs["u_px"],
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
    fileio.write_bytes_atomic(out_residuals, vnlog.encode(text, out_residuals))
    return fit


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("session_yaml")
    p.add_argument("observations", help="observations.vnl of the session (extract_edges.py)")
    p.add_argument("--out", required=True, help="mrcal.yaml to write")
    p.add_argument("--model", required=True, help="camera.cameramodel to write")
    p.add_argument("--residuals", required=True, help="residuals.vnl to write")
    p.add_argument("--paper", help="paper.yaml (solve_paper.py) for the initial intrinsics")
    p.add_argument("--settings", help="YAML mapping of FitSettings (the mrcal_fit config block)")
    a = p.parse_args(argv)

    def go():
        settings = session.read_yaml_mapping(a.settings) if a.settings else None
        run(a.session_yaml, a.observations, a.out, a.model, a.residuals, a.paper, settings)

    return stage.main_guard(go, "fit_mrcal")


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            sm.input.session_yaml,
            sm.input.observations,
            sm.output.solution,
            sm.output.model,
            sm.output.residuals,
            getattr(sm.input, "paper", None),
            dict(sm.params.settings or {}),
            stage.snakemake_log(sm),
        ),
        "fit_mrcal",
        getattr(sm.params, "failure", None),
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
