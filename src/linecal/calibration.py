"""calibration.yaml, the per-session result of record: written once, read and checked once.

    write_calibration(files, "paper.yaml", "synthetic/06mm/s01", "calibration.yaml",
                      "mrcal.yaml", "camera.cameramodel")
    cal = read_calibration("results/sessions/synthetic/06mm/s01/calibration.yaml")
    cal.recommended["method"], cal.paper["fx_px"], cal.mrcal   # tables, figures, cross-check

A calibration.yaml (format 1) puts the session's identity and sensor next to
the blocks the two methods wrote: `recommended` (the answer of record,
linecal.recommend), `mount` (its id, when session.yaml has a mount block),
`paper` (paper.yaml, with its Section 2.2 and 2.4 iteration histories),
`mrcal` (mrcal.yaml) and `applicability` (Section 3.3), with the provenance of
every input. Either method may have failed (its block says `converged: false`
and why); a session where neither gave a result gets no calibration.yaml (a
LinecalError naming both reasons). camera.cameramodel is the recommended
result as an mrcal camera model.

`read_calibration` checks every field the tables, the figures and the
cross-check use, so each of them can trust what it gets: a converged block's
numbers are finite; an unconverged paper block's are NaN or null (its
histories may be empty); a fit without a result is `Calibration.mrcal` None.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from linecal import fileio, lensmodel, provenance, session
from linecal.errors import LinecalError

SESSION_FILES = {
    "session_yaml": "session.yaml",
    "captures": "captures.png",
    "turntable": "turntable.vnl",
}
# the columns of paper.history (Tables 2 and 3 print them as they are)
INTRINSICS_HISTORY_COLUMNS = ("iteration", "fx_px", "tan_theta0", "u0_px")  # Section 2.2
JOINT_HISTORY_COLUMNS = ("iteration", "fx_px", "u0_px", *lensmodel.EQ15_DISTORTION)  # 2.4
PAPER_KEYS = ("fx_px", "u0_px", *lensmodel.EQ15_DISTORTION, "tan_theta0")
REGENERATE = "regenerate the file with the workflow (calibration.yaml format 1)"


def mrcal_keys(block: dict) -> tuple[str, ...]:
    """The numbers of an mrcal block the readers use: fx_px, u0_px, the distortion
    coefficients its lens model frees (`lensmodel.distortion_of`), fx and u0's sigmas."""
    return ("fx_px", "u0_px", *lensmodel.distortion_of(block), "fx_sigma_px", "u0_sigma_px")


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
    from linecal import recommend  # it reads Calibration objects of this module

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
    import mrcal
    import numpy as np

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


@dataclass(frozen=True)
class Calibration:
    """One checked calibration.yaml.

    paper: the `paper:` block as written, its PAPER_KEYS as floats (NaN when the
    solve has no result: `converged` False); intrinsics_history, joint_history:
    paper.history's rounds (Tables 2 and 3), typed; mrcal: the `mrcal:` block (its
    `mrcal_keys` as floats), None when the session has no generalised fit result
    (`mrcal_message` then says why); recommended: the answer of record; mount: the
    mount id or None.
    """

    path: str
    session_path: str
    lens: str
    session: str
    nominal_focal_length_mm: float
    pixels: int
    pixel_pitch_um: float
    sensor: dict
    paper: dict
    intrinsics_history: list[dict]
    joint_history: list[dict]
    mrcal: dict | None
    applicability: dict
    recommended: dict = field(default_factory=dict)
    mount: str | None = None
    mrcal_message: str = ""
    board_distance_mm: float | None = None  # session.yaml's board.distance_mm, where stated

    @property
    def converged(self) -> bool:
        """Whether the paper's solve reached its least-squares solution (a result)."""
        return bool(self.paper.get("converged", True))


def finite(path, where: str, value) -> float:
    """`value` as a finite float, else a LinecalError naming `where` in `path`."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x):
        raise LinecalError(
            path, f"{where}: {value!r} is not a finite number", "write a plain decimal number there"
        )
    return x


def number_or_nan(path, where: str, value) -> float:
    """`value` as a float, NaN for null / .nan (a block without a result)."""
    if value is None:
        return math.nan
    try:
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError):
        raise LinecalError(path, f"{where}: {value!r} is not a number", REGENERATE) from None


def required(path, block, key: str, where: str = ""):
    """block[key], else a LinecalError 'no <where><key>'."""
    if not isinstance(block, dict) or key not in block:
        raise LinecalError(path, f"no {where}{key}", REGENERATE)
    return block[key]


def _numbers(path, block: dict, keys, where: str, solved: bool = True) -> dict:
    read = finite if solved else number_or_nan
    return {k: read(path, f"{where}{k}", required(path, block, k, where)) for k in keys}


def _history(path, paper: dict, name: str, columns, solved: bool) -> list[dict]:
    rows = required(path, required(path, paper, "history", "paper."), name, "paper.history.")
    if not isinstance(rows, list) or (solved and not rows):
        raise LinecalError(path, f"paper.history.{name} is not a non-empty list", REGENERATE)
    return [
        {
            c: (int if c == "iteration" else float)(
                finite(
                    path, f"paper.history.{name}[{i}].{c}", required(path, r, c, f"{name}[{i}].")
                )
            )
            for c in columns
        }
        for i, r in enumerate(rows)
    ]


def _mrcal_block(path, doc: dict) -> tuple[dict | None, str]:
    """(the mrcal block with its numbers checked, or None; why there is none)."""
    mrcal = doc.get("mrcal")
    if not isinstance(mrcal, dict):
        return None, "no generalised fit"
    if mrcal.get("converged", True) is not True:
        return None, str(mrcal.get("message") or "the fit did not converge")
    try:
        keys = mrcal_keys(mrcal)
    except ValueError as e:  # a lens model linecal does not describe
        raise LinecalError(path, f"mrcal.lensmodel: {e}", REGENERATE) from None
    return {**mrcal, **_numbers(path, mrcal, keys, "mrcal.")}, ""


def parse_calibration(doc: dict, path) -> Calibration:
    """A Calibration from calibration.yaml's contents (`read_calibration` without the file)."""
    sensor, paper = required(path, doc, "sensor"), required(path, doc, "paper")
    if not isinstance(paper, dict) or not isinstance(sensor, dict):
        raise LinecalError(path, "sensor and paper must be mappings", REGENERATE)
    solved = paper.get("converged", True) is True
    mrcal, why = _mrcal_block(path, doc)
    mount = doc.get("mount")
    return Calibration(
        path=str(path),
        session_path=str(required(path, doc, "session_path")),
        lens=str(required(path, doc, "lens")),
        session=str(required(path, doc, "session")),
        nominal_focal_length_mm=finite(
            path, "nominal_focal_length_mm", required(path, doc, "nominal_focal_length_mm")
        ),
        pixels=int(finite(path, "sensor.pixels", required(path, sensor, "pixels", "sensor."))),
        pixel_pitch_um=finite(
            path, "sensor.pixel_pitch_um", required(path, sensor, "pixel_pitch_um", "sensor.")
        ),
        sensor=sensor,
        paper={**paper, **_numbers(path, paper, PAPER_KEYS, "paper.", solved)},
        intrinsics_history=_history(path, paper, "intrinsics", INTRINSICS_HISTORY_COLUMNS, solved),
        joint_history=_history(path, paper, "joint", JOINT_HISTORY_COLUMNS, solved),
        mrcal=mrcal,
        applicability=doc.get("applicability") or {},
        recommended=doc.get("recommended") or {},
        mount=str(mount["id"]) if isinstance(mount, dict) and "id" in mount else None,
        mrcal_message=why,
        board_distance_mm=(
            finite(path, "board_distance_mm", doc["board_distance_mm"])
            if doc.get("board_distance_mm") is not None
            else None
        ),
    )


def read_calibration(path: str | Path) -> Calibration:
    """One calibration.yaml (format 1), every field the tables, figures and cross-check use
    checked: a LinecalError names the file and the field."""
    path = Path(path)
    doc = session.read_result_yaml(path, "calibration.yaml")
    if doc.get("format") != 1:
        raise LinecalError(
            path, "not a calibration.yaml of format 1", "pass the workflow's calibration.yaml files"
        )
    return parse_calibration(doc, path)
