"""calibration.yaml, the per-session result of record: written once (read and checked
once by `linecal.record`).

    write_calibration(files, "paper.yaml", "synthetic/06mm/s01", "calibration.yaml",
                      "mrcal.yaml", "camera.cameramodel")

A calibration.yaml (format 1) puts the session's identity and sensor next to
the blocks the two methods wrote: `recommended` (the answer of record,
linecal.recommend), `mount` (its id, when session.yaml has a mount block),
`paper` (paper.yaml, with its Section 2.2 and 2.4 iteration histories),
`mrcal` (mrcal.yaml) and `applicability` (Section 3.3), with the provenance of
every input. Either method may have failed (its block says `converged: false`
and why); a session where neither gave a result gets no calibration.yaml (a
LinecalError naming both reasons). camera.cameramodel is the recommended
result as an mrcal camera model. The file written is checked by the same
reader as every other use of it (`record.parse_calibration`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from linecal import fileio, jobenv, provenance, recommend, session
from linecal.errors import LinecalError
from linecal.record import parse_calibration

with jobenv.distutils_hidden():  # the first import of mrcal in rule session's job
    import mrcal

SESSION_FILES = {
    "session_yaml": "session.yaml",
    "captures": "captures.png",
    "turntable": "turntable.vnl",
}


def _read_blocks(paper_yaml, mrcal_yaml) -> tuple[dict, dict | None, dict]:
    """paper.yaml's paper and applicability blocks, mrcal.yaml's mrcal block (None: no fit)."""
    solved = session.read_result_yaml(paper_yaml)
    fitted = None if mrcal_yaml is None else session.read_result_yaml(mrcal_yaml)
    for path, doc, key in ((paper_yaml, solved, "paper"), (mrcal_yaml, fitted, "mrcal")):
        if doc is not None and not isinstance(doc.get(key), dict):
            raise LinecalError(path, f"no {key}: block", "rerun the workflow for the session")
    mrcal = None if fitted is None else fitted["mrcal"]
    return solved["paper"], mrcal, solved.get("applicability") or {}


def no_result(session_path: str, session_dir, paper: dict, mrcal: dict, results_dir) -> None:
    """The session's one error when neither method gave a result (file, problem, fix)."""
    fixes = [mrcal.get("fix")] if mrcal.get("fix") else []
    fixes.append(
        "check the captures (make check SESSION=<its folder>) and the edge stage's log: "
        "the board must be swept across the whole sensor in every stripe"
    )
    raise LinecalError(
        session_dir,
        f"neither method gave a calibration of {session_path}: the paper's method: "
        f"{paper.get('message') or 'no solution'}; the generalised fit: "
        f"{mrcal.get('message') or 'no solution'} (paper.yaml and mrcal.yaml in {results_dir})",
        "; ".join(fixes),
    )


def write_calibration(
    session_files: dict,
    paper_yaml,
    session_path: str,
    out,
    mrcal_yaml=None,
    model_out=None,
) -> dict:
    """calibration.yaml of one session from its session.yaml, paper.yaml and mrcal.yaml,
    and (with `model_out`) camera.cameramodel of the recommended result; returns the
    `recommended` block.

    session_files: {"session_yaml", "captures", "turntable": path}; the raw
    captures and turntable log are recorded as inputs too. Without mrcal_yaml
    the calibration has no `mrcal` block (the paper's method alone). Raises a
    LinecalError (and writes nothing) when neither method gave a result.
    """
    meta = session.read_session_meta(session_files["session_yaml"])
    paper, mrcal, appl = _read_blocks(paper_yaml, mrcal_yaml)
    if not (_has_result(paper) or _has_result(mrcal or {})):
        session_dir = Path(str(session_files["session_yaml"])).parent
        no_result(session_path, session_dir, paper, mrcal or {}, Path(str(paper_yaml)).parent)
    doc = {
        "format": 1,
        "session_path": session_path,
        "lens": meta["lens"],
        "session": meta["session"],
        "nominal_focal_length_mm": meta["nominal_focal_length_mm"],
        "source": meta["source"],
        "sensor": meta["sensor"],
    }
    distance = (meta.get("board") or {}).get("distance_mm")
    # what a paper-alone answer is widened by (`recommend`), after the answer in the file
    extra = {"board_distance_mm": float(distance)} if distance else {}
    mount = session.Mount.from_meta(meta)
    blocks = {"paper": paper, **({"mrcal": mrcal} if mrcal is not None else {})}
    blocks["applicability"] = appl
    rec = recommend.recommend(parse_calibration({**doc, **extra, **blocks}, out))
    doc["recommended"] = rec.to_dict()
    if mount is not None:
        doc["mount"] = {"id": mount.id}
    doc |= extra
    doc |= blocks
    inputs = {**session_files, "paper": paper_yaml}
    inputs |= {"mrcal": mrcal_yaml} if mrcal_yaml is not None else {}
    prov = provenance.record("calibration", inputs, {"session_path": session_path})
    if model_out is not None:
        write_cameramodel(model_out, rec, meta, session_path, prov)
    provenance.write_yaml_with_provenance(
        out, doc, prov, header=f"linecal calibration of {session_path}"
    )
    return doc["recommended"]


def write_cameramodel(path, rec, meta: dict, session_path: str, prov: dict) -> None:
    """camera.cameramodel: the recommended intrinsics (the generalised fit's when no
    method is recommended), imagersize (pixels, 1), rt_cam_ref zero; provenance in a
    sidecar (mrcal keeps no extra keys)."""
    pixels = int(meta["sensor"]["pixels"])
    model = mrcal.cameramodel(
        intrinsics=(rec.model_lensmodel, np.asarray(rec.model_intrinsics, dtype=float)),
        imagersize=np.array([pixels, 1]),
        rt_cam_ref=np.zeros(6),
    )
    note = (
        f"linecal calibration of {session_path}: {rec.model_note}\n"
        f"a line camera: imagersize ({pixels}, 1), only q[0] is meaningful"
    )
    with fileio.atomic_path(path, ".cameramodel") as tmp:
        model.write(str(tmp), note=note)
    provenance.write_sidecar(path, prov)


def _has_result(block: dict) -> bool:
    """Whether a method's block holds a result: converged, fx and u0 finite."""
    if block.get("converged") is not True:
        return False
    return all(_is_finite(block.get(k)) for k in ("fx_px", "u0_px"))


def _is_finite(value) -> bool:
    try:
        return not isinstance(value, bool) and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False
