"""The figure rules' work: read a session's results, draw (linecal.plots.figures), write
the PNGs with their provenance.

    outputs = {name: f"{folder}/{name}.png" for name in SESSION_FIGURES}
    write_session_figures("calibration.yaml", "edges.vnl", "observations.vnl.gz",
                          "captures.png", "turntable.vnl", outputs, residuals="residuals.vnl.gz")
    write_lens_figures([{"calibration": ..., "outputs": outputs}, ...])   # a lens's sessions
    write_aggregate_figures(calibration_yamls, {name: ... for name in AGGREGATE_FIGURES})

Per session: residuals.png (both methods against u), distortion.png
(displacement across the sensor, mrcal's 1-sigma band), convergence.png
(Tables 2-3 as plots), sweep.png (one stripe's captures with the detected
edges). Across sessions: repeatability.png (fx, u0 per session of each lens)
and applicability.png (Section 3.3). A calibration.yaml without an `mrcal:`
block, or no residuals, gives the paper method's figures alone. Each PNG is
written atomically, with its provenance in <name>.png.provenance.yaml.
"""

from __future__ import annotations

import importlib.metadata
import logging
import os
from collections.abc import Mapping, Sequence

import numpy as np

from linecal import failresult, pngfile, provenance, safeyaml, vnlog
from linecal.errors import LinecalError
from linecal.plots import AGGREGATE_FIGURES, SESSION_FIGURES, figures
from linecal.record import Calibration, calibration_of, read_calibration

LOG = logging.getLogger(__name__)

OBS_COLUMNS = ("row", "u_px", "polarity")
RESIDUAL_COLUMNS = ("u_px", "residual_px", "rejected")
SWEEP_COLUMNS = ("row", "stripe", "pan_deg", "reference")  # of turntable.vnl


def read_residuals(path) -> dict | None:
    """residuals.vnl of the mrcal fit as float columns; None when it holds no rows."""
    if path is None:
        return None
    table = vnlog.read_numeric(path, RESIDUAL_COLUMNS)
    return table if table["u_px"].size else None


def _label(cal: Calibration) -> str:
    return f"{cal.session_path or cal.lens + '/' + cal.session} ({cal.lens})"


def _record(name: str, inputs: dict, settings: dict) -> dict:
    return provenance.record(
        name,
        {k: v for k, v in inputs.items() if v is not None},
        settings,
        extra={"matplotlib": importlib.metadata.version("matplotlib")},
    )


def read_sweep_columns(path, captures: int) -> dict[str, np.ndarray]:
    """turntable.vnl's SWEEP_COLUMNS sorted by row (row, stripe as integers, reference as
    flags), its records counted against the `captures` rows of captures.png before
    anything is decoded. The file is the one rule session checked against the data
    contract (linecal.turntable.read_turntable) before these figures' calibration.yaml
    was made from it: here it is read as numbers, not checked field by field again."""
    table = vnlog.read_numeric(path, SWEEP_COLUMNS)
    if table["row"].size != captures:
        raise LinecalError(
            path,
            f"{table['row'].size} records but captures.png has {captures} rows",
            "write exactly one record per PNG row",
        )
    order = np.argsort(table["row"], kind="stable")
    out = {c: table[c][order] for c in SWEEP_COLUMNS}
    out["row"], out["stripe"] = out["row"].astype(np.int64), out["stripe"].astype(np.int64)
    out["reference"] = out["reference"] != 0
    return out


def _reference_rows(turntable: Mapping) -> dict[int, int]:
    ref = turntable["reference"]
    rows, stripes = turntable["row"], turntable["stripe"]
    return {int(s): int(rows[ref & (stripes == s)][0]) for s in np.unique(stripes)}


def write_session_figures(
    calibration,
    edges_vnl,
    observations,
    captures,
    turntable,
    outputs: Mapping,
    residuals=None,
    max_rows: int = 300,
    calibration_doc: dict | None = None,
) -> None:
    """The four session figures; `outputs` maps each of SESSION_FIGURES to its PNG path.
    `calibration_doc`: the contents of `calibration` where the caller has read them."""
    if calibration_doc is None:
        cal = read_calibration(calibration)
    else:
        cal = calibration_of(calibration_doc, calibration)
    # the session reader's header-first path (as session.load_session_files): the header
    # checked and turntable.vnl's rows counted against it before anything is decoded;
    # then the captures up to the last the sweep shows (`figures.sweep_rows`), no further
    header = pngfile.check_header(captures, cal.pixels, pngfile.CAPTURES_PNG)
    table = read_sweep_columns(turntable, header.height)
    refs = _reference_rows(table)
    stripe = min(refs)  # the sweep's: the first stripe
    shown = figures.sweep_rows(table["stripe"], table["pan_deg"], refs[stripe], max_rows)[0]
    image = pngfile.decode_rows(captures, header, int(shown.max()) + 1, pngfile.CAPTURES_PNG)
    label, paper, mrcal = _label(cal), cal.paper, cal.mrcal
    if mrcal is None:
        LOG.info("%s: no mrcal block in %s: the paper method alone", label, calibration)
    res = figures.paper_residuals(vnlog.read_numeric(edges_vnl, figures.EDGE_COLUMNS), paper)
    mrcal_res = read_residuals(residuals)
    if residuals is not None and mrcal_res is None:
        LOG.info("%s: %s holds no observations", label, residuals)
    figures.residuals_figure(outputs["residuals"], res, mrcal_res, cal.pixels, label)
    figures.distortion_figure(outputs["distortion"], cal.pixels, paper, mrcal, label)
    figures.convergence_figure(outputs["convergence"], paper, label)
    obs = vnlog.read_numeric(observations, OBS_COLUMNS)
    u_m = float(cal.sensor.get("image_center_px", (cal.pixels - 1) / 2))
    figures.sweep_figure(
        outputs["sweep"],
        image,
        table["stripe"],
        table["pan_deg"],
        refs,
        obs,
        u_m,
        stripe=stripe,
        max_rows=max_rows,
        title=label,
    )
    inputs = {
        "calibration": calibration,
        "edges": edges_vnl,
        "observations": observations,
        "captures": captures,
        "turntable": turntable,
        "residuals": residuals,
    }
    prov = _record("session_figures", inputs, {"max_rows": max_rows})
    for name in SESSION_FIGURES:
        provenance.write_sidecar(outputs[name], prov)
        LOG.info("wrote %s", outputs[name])


def write_lens_figures(sessions: Sequence[Mapping], max_rows: int = 300) -> None:
    """The four figures of each session of one lens, one session after another in one
    process (the figure code's imports and start-up paid once): each mapping holds the
    session's files as write_session_figures takes them (calibration, edges,
    observations, captures, turntable, residuals) and `outputs` ({figure: PNG path})."""
    if _tables_text(sessions) >= vnlog._COMPILED_LOAD_CHARS:
        # vnlog reads through its compiled kernels once numba is loaded (rule session's
        # stages have it from edge extraction); this job loads it where its tables
        # together are as large as one table for which vnlog itself would
        from linecal import _vnlog_kernels  # noqa: F401
    for files in sessions:
        doc = _result_doc(files["calibration"])  # read once: a failure, else the figures'
        failure = failresult.from_doc(doc)
        if failure is not None:  # its calibration.yaml is a failure result
            write_failed_figures(files["calibration"], failure, dict(files["outputs"]))
            continue
        write_session_figures(
            files["calibration"],
            files["edges"],
            files["observations"],
            files["captures"],
            files["turntable"],
            dict(files["outputs"]),
            residuals=files["residuals"],
            max_rows=max_rows,
            calibration_doc=doc,
        )


# text bytes per gzip byte of an observations or residuals table: below their ratio at
# vnlog.GZIP_LEVEL, so that the estimate errs small
_GZIP_RATIO = 2.5


def _tables_text(sessions: Sequence[Mapping]) -> float:
    """The text size (bytes, estimated from the files' sizes) of the sessions'
    observations and residuals tables: what write_lens_figures reads besides PNGs."""
    total = 0.0
    for files in sessions:
        for key in ("observations", "residuals"):
            path = files.get(key)
            try:
                size = os.stat(path).st_size if path is not None else 0
            except OSError:
                continue  # write_session_figures names the problem
            total += size * (_GZIP_RATIO if str(path).endswith(".gz") else 1.0)
    return total


def _result_doc(calibration) -> dict | None:
    """calibration.yaml's contents, None where they cannot be read as a mapping
    (write_session_figures then names the problem)."""
    try:
        return safeyaml.read_mapping(calibration, "calibration.yaml", result=True)
    except LinecalError:
        return None


def write_failed_figures(calibration, failure: failresult.Failure, outputs: Mapping) -> None:
    """The session figures of a session that failed: each says so and why (no plot), its
    sidecar records the failure (`failed`) and the calibration.yaml that states it."""
    lines = [f"stage: {failure.stage}", f"file: {failure.file or '-'}"]
    lines += [f"problem: {failure.problem}", f"fix: {failure.fix or '-'}"]
    prov = _record("session_figures", {"calibration": calibration}, {})
    for name in SESSION_FIGURES:
        figures.failed_figure(outputs[name], "No figure: the session failed", lines)
        provenance.write_sidecar(outputs[name], prov, extra={"failed": failure.fields()})
        LOG.info("wrote %s (the session failed: %s)", outputs[name], failure.sentence())


def write_aggregate_figures(calibrations: Sequence, outputs: Mapping) -> None:
    """repeatability.png and applicability.png from every session's calibration.yaml."""
    if not calibrations:
        raise LinecalError(None, "no calibration.yaml given", "run the calibration rule first")
    sessions = [figures.session_summary(read_calibration(c)) for c in calibrations]
    with_mrcal = sum(s["mrcal"] is not None for s in sessions)
    LOG.info("%d sessions, %d with an mrcal fit", len(sessions), with_mrcal)
    figures.repeatability_figure(outputs["repeatability"], sessions)
    figures.applicability_figure(outputs["applicability"], sessions)
    prov = _record("aggregate_figures", {"calibrations": list(calibrations)}, {})
    for name in AGGREGATE_FIGURES:
        provenance.write_sidecar(outputs[name], prov)
        LOG.info("wrote %s", outputs[name])
