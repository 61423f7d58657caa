"""calibration.yaml, the per-session result of record: read and checked in one place.

    cal = read_calibration("results/sessions/synthetic/06mm/s01/calibration.yaml")
    cal.recommended["method"], cal.paper["fx_px"], cal.mrcal   # tables, figures, cross-check
    cal = parse_calibration(doc, path)       # the same from the contents (the writer's check)

`read_calibration` checks every field the tables, the figures and the
cross-check use, so each of them can trust what it gets: a converged block's
numbers are finite; an unconverged paper block's are NaN or null (its
histories may be empty); a fit without a result is `Calibration.mrcal` None.
The file is written by `linecal.calibration.write_calibration`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from linecal import lensmodel, session
from linecal.errors import LinecalError
from linecal.headbound import HeadBound

# the columns of paper.history (Tables 2 and 3 print them as they are)
INTRINSICS_HISTORY_COLUMNS = ("iteration", "fx_px", "tan_theta0", "u0_px")  # Section 2.2
JOINT_HISTORY_COLUMNS = ("iteration", "fx_px", "u0_px", *lensmodel.EQ15_DISTORTION)  # 2.4
PAPER_KEYS = ("fx_px", "u0_px", *lensmodel.EQ15_DISTORTION, "tan_theta0")
REGENERATE = "regenerate the file with the workflow (calibration.yaml format 1)"


def mrcal_keys(block: dict) -> tuple[str, ...]:
    """The numbers of an mrcal block the readers use: fx_px, u0_px, the distortion
    coefficients its lens model frees (`lensmodel.distortion_of`), fx and u0's sigmas."""
    return ("fx_px", "u0_px", *lensmodel.distortion_of(block), "fx_sigma_px", "u0_sigma_px")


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
    # mrcal.unstated_head_cone_px ({fx, u0}), read whether the fit converged or not
    unstated_head_cone_px: dict = field(default_factory=dict)
    # mrcal.unstated_head_bound (`linecal.headbound`), read whether the fit converged or not
    unstated_head_bound: HeadBound | None = None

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
        unstated_head_cone_px=_cone(path, doc),
        unstated_head_bound=_bound(path, doc),
    )


def _cone(path, doc: dict) -> dict:
    """mrcal.unstated_head_cone_px as {fx, u0: float}, or {} where the block has none."""
    mrcal = doc.get("mrcal")
    cone = mrcal.get("unstated_head_cone_px") if isinstance(mrcal, dict) else None
    if not cone:
        return {}
    where = "mrcal.unstated_head_cone_px."
    return {q: finite(path, f"{where}{q}", required(path, cone, q, where)) for q in ("fx", "u0")}


def _bound(path, doc: dict) -> HeadBound | None:
    """mrcal.unstated_head_bound as a HeadBound, or None where the block has none."""
    mrcal = doc.get("mrcal")
    bound = mrcal.get("unstated_head_bound") if isinstance(mrcal, dict) else None
    if not bound:
        return None
    where = "mrcal.unstated_head_bound."
    keys = ("tilt_max_deg", "fx_ratio")
    return HeadBound(*(finite(path, f"{where}{k}", required(path, bound, k, where)) for k in keys))


def read_calibration(path: str | Path, doc: dict | None = None) -> Calibration:
    """One calibration.yaml (format 1), every field the tables, figures and cross-check use
    checked: a LinecalError names the file and the field. `doc`: its contents where the
    caller has read them already (`session.read_result_yaml`), not read again."""
    path = Path(path)
    if doc is None:
        doc = session.read_result_yaml(path, "calibration.yaml")
    if doc.get("format") != 1:
        raise LinecalError(
            path, "not a calibration.yaml of format 1", "pass the workflow's calibration.yaml files"
        )
    return parse_calibration(doc, path)
