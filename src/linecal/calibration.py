"""calibration.yaml, the per-session result of record: written once, read and checked once.

    write_calibration(files, "paper.yaml", "synthetic/06mm/s01", "calibration.yaml", "mrcal.yaml")
    cal = read_calibration("results/sessions/synthetic/06mm/s01/calibration.yaml")
    cal.paper["fx_px"], cal.mrcal, cal.intrinsics_history   # the tables, figures, cross-check

A calibration.yaml (format 1) puts the session's identity and sensor next to
the blocks the solvers wrote: `paper` (paper.yaml, with its Section 2.2 and 2.4
iteration histories), `mrcal` (mrcal.yaml, optional) and `applicability`
(Section 3.3), with the provenance of every input. `read_calibration` checks
every field the tables, the figures and the cross-check use, so each of them
can trust what it gets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from linecal import provenance, session
from linecal.errors import LinecalError

SESSION_FILES = {
    "session_yaml": "session.yaml",
    "captures": "captures.png",
    "turntable": "turntable.vnl",
}
# the columns of paper.history (Tables 2 and 3 print them as they are)
INTRINSICS_HISTORY_COLUMNS = ("iteration", "fx_px", "tan_theta0", "u0_px")  # Section 2.2
JOINT_HISTORY_COLUMNS = ("iteration", "fx_px", "u0_px", "k1", "k2")  # Section 2.4
PAPER_KEYS = ("fx_px", "u0_px", "k1", "k2", "tan_theta0")
MRCAL_KEYS = ("fx_px", "u0_px", "k1", "k2", "fx_sigma_px", "u0_sigma_px")
REGENERATE = "regenerate the file with the workflow (calibration.yaml format 1)"


def write_calibration(
    session_files: dict, paper_yaml, session_path: str, out, mrcal_yaml=None
) -> None:
    """calibration.yaml of one session from its session.yaml, paper.yaml and mrcal.yaml.

    session_files: {"session_yaml", "captures", "turntable": path}; the raw
    captures and turntable log are recorded as inputs too.
    """
    meta = session.read_session_meta(session_files["session_yaml"])
    solved = session.read_yaml_mapping(paper_yaml)
    calibration = {
        "format": 1,
        "session_path": session_path,
        "lens": meta["lens"],
        "session": meta["session"],
        "nominal_focal_length_mm": meta["nominal_focal_length_mm"],
        "source": meta["source"],
        "sensor": meta["sensor"],
        "paper": solved["paper"],
    }
    inputs = {**session_files, "paper": paper_yaml}
    if mrcal_yaml is not None:
        calibration["mrcal"] = session.read_yaml_mapping(mrcal_yaml)["mrcal"]
        inputs["mrcal"] = mrcal_yaml
    calibration["applicability"] = solved["applicability"]
    prov = provenance.record("calibration", inputs, {"session_path": session_path})
    provenance.write_yaml_with_provenance(
        out, calibration, prov, header=f"linecal calibration of {session_path}"
    )


@dataclass(frozen=True)
class Calibration:
    """One checked calibration.yaml.

    paper: the `paper:` block as written, its PAPER_KEYS as floats;
    intrinsics_history, joint_history: paper.history's rounds (Tables 2 and 3),
    typed; mrcal: the `mrcal:` block (its MRCAL_KEYS as floats), None when the
    session has no generalised fit.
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

    @property
    def converged(self) -> bool:
        """Whether the paper's solve converged (allowed not to only outside Section 3.3)."""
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


def required(path, block, key: str, where: str = ""):
    """block[key], else a LinecalError 'no <where><key>'."""
    if not isinstance(block, dict) or key not in block:
        raise LinecalError(path, f"no {where}{key}", REGENERATE)
    return block[key]


def _numbers(path, block: dict, keys, where: str) -> dict:
    return {k: finite(path, f"{where}{k}", required(path, block, k, where)) for k in keys}


def _history(path, paper: dict, name: str, columns) -> list[dict]:
    rows = required(path, required(path, paper, "history", "paper."), name, "paper.history.")
    if not isinstance(rows, list) or not rows:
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


def read_calibration(path: str | Path) -> Calibration:
    """One calibration.yaml (format 1), every field the tables, figures and cross-check use
    checked: a LinecalError names the file and the field."""
    path = Path(path)
    doc = session.read_yaml_mapping(path, "calibration.yaml")
    if doc.get("format") != 1:
        raise LinecalError(
            path, "not a calibration.yaml of format 1", "pass the workflow's calibration.yaml files"
        )
    sensor, paper = required(path, doc, "sensor"), required(path, doc, "paper")
    if not isinstance(paper, dict) or not isinstance(sensor, dict):
        raise LinecalError(path, "sensor and paper must be mappings", REGENERATE)
    mrcal = doc.get("mrcal")
    if isinstance(mrcal, dict):
        mrcal = {**mrcal, **_numbers(path, mrcal, MRCAL_KEYS, "mrcal.")}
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
        paper={**paper, **_numbers(path, paper, PAPER_KEYS, "paper.")},
        intrinsics_history=_history(path, paper, "intrinsics", INTRINSICS_HISTORY_COLUMNS),
        joint_history=_history(path, paper, "joint", JOINT_HISTORY_COLUMNS),
        mrcal=mrcal if isinstance(mrcal, dict) else None,
        applicability=doc.get("applicability") or {},
    )
