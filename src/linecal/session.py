"""Reading and validating session directories (docs/session-format.md: format 1, revision 2).

    paths = discover_sessions("data")               # ["synthetic/06mm/s01", ...]
    s = load_session("data", "synthetic/06mm/s01")  # validates all its files together
    s.image          # (captures, pixels) uint8/uint16, row r = capture r
    s.pan_deg        # (captures,) pan reading of each row
    s.stripe         # (captures,) stripe id of each row
    s.reference_row  # {stripe: row of its reference capture}
    s.flat_field     # linecal.flatfield.FlatField from flat.png (+ dark.png), or None
    s.mount          # Mount (id, optional axis-offset prior), or None
    s.input_files()  # every file the session was read from (provenance)

Every problem raises `LinecalError` naming the file, the problem and the fix.
YAML is read by a safe loader with limits (`linecal.safeyaml`), every file only
if it is a regular file, captures.png's header checked against turntable.vnl
before it is decoded. Session paths are confined to the data root (no `..`, no
symlink that leaves it) and made of letters, digits, `.`, `_`, `-`, so no name
can smuggle anything into a shell command or a path.

The session's parts live in their own modules, re-exported here for callers:
`linecal.sessionpaths` (names, discovery), `linecal.safeyaml` (YAML read with
limits), `linecal.sessionmeta` (session.yaml and its mount block),
`linecal.pngfile` (captures.png, flat.png, dark.png), `linecal.turntable`
(turntable.vnl) and `linecal.sessionwrite` (writing a session).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from linecal import head, pngfile
from linecal.errors import LinecalError
from linecal.flatfield import FlatField
from linecal.pngfile import (
    CAPTURES_PNG,
    DARK_PNG,
    FLAT_PNG,
    MAX_PNG_SAMPLES,
    PngRole,
    encode_png,
    png_header,
    read_captures,
    read_png_samples,
)
from linecal.safeyaml import (
    DOCS,
    MAX_RESULT_YAML_BYTES,
    MAX_YAML_BYTES,
    read_result_yaml,
    read_truth,
    read_yaml_mapping,
)
from linecal.sessionmeta import (
    SCHEMA_PATH,
    Mount,
    read_session_meta,
    session_schema,
    validate_session_meta,
)
from linecal.sessionpaths import (
    COMPONENT,
    SESSION_PATH,
    check_inside,
    check_session_path,
    discover_sessions,
)
from linecal.sessionwrite import write_session
from linecal.turntable import MAX_VNL_BYTES, TURNTABLE_COLUMNS, format_turntable, read_turntable

__all__ = [
    "CAPTURES_PNG",
    "COMPONENT",
    "DARK_PNG",
    "DOCS",
    "FLAT_PNG",
    "MAX_PNG_SAMPLES",
    "MAX_RESULT_YAML_BYTES",
    "MAX_VNL_BYTES",
    "MAX_YAML_BYTES",
    "OPTIONAL_FILES",
    "SCHEMA_PATH",
    "SESSION_FILES",
    "SESSION_PATH",
    "TURNTABLE_COLUMNS",
    "Mount",
    "PngRole",
    "Session",
    "check_inside",
    "check_session_path",
    "discover_sessions",
    "encode_png",
    "find_flat_files",
    "format_turntable",
    "load_session",
    "load_session_files",
    "png_header",
    "read_captures",
    "read_png_samples",
    "read_result_yaml",
    "read_session_meta",
    "read_truth",
    "read_turntable",
    "read_yaml_mapping",
    "session_schema",
    "validate_session_meta",
    "write_session",
]


@dataclass
class Session:
    """One validated session: metadata, captures, turntable log and flat field, consistent."""

    path: str
    directory: Path
    meta: dict
    image: np.ndarray
    turntable: dict[str, np.ndarray]
    reference_row: dict[int, int] = field(default_factory=dict)
    flat_field: FlatField | None = None  # from flat.png (+ dark.png) beside the captures
    files: tuple[Path, ...] = ()  # session.yaml, captures.png, turntable.vnl as read

    @property
    def pixels(self) -> int:
        return int(self.meta["sensor"]["pixels"])

    @property
    def u_m_px(self) -> float:
        return float(self.meta["sensor"]["image_center_px"])

    @property
    def pixel_pitch_um(self) -> float:
        return float(self.meta["sensor"]["pixel_pitch_um"])

    @property
    def step_deg(self) -> float:
        return float(self.meta["turntable"]["step_deg"])

    @property
    def pan_deg(self) -> np.ndarray:
        return self.turntable["pan_deg"]

    @property
    def stripe(self) -> np.ndarray:
        return self.turntable["stripe"]

    @property
    def fx_guess_px(self) -> float:
        return self.meta["nominal_focal_length_mm"] * 1000.0 / self.pixel_pitch_um

    @property
    def mount(self) -> Mount | None:
        return Mount.from_meta(self.meta)

    def input_files(self) -> list[Path]:
        """Every file the session was read from: the three of format 1, then flat/dark."""
        files = list(self.files) or [self.directory / n for n in SESSION_FILES]
        return files + (list(self.flat_field.files) if self.flat_field is not None else [])


_LINK_FIX = "copy the file into the session instead of linking to it"
SESSION_FILES = ("session.yaml", "captures.png", "turntable.vnl")  # format 1's three
OPTIONAL_FILES = ("flat.png", "dark.png", "truth.yaml")


def load_session(data_root: str | Path, rel: str, flat_field: bool = True) -> Session:
    """Read and cross-check every file of one session (flat.png and dark.png where present)."""
    check_session_path(rel, data_root)
    d = Path(data_root) / rel
    for name in (*SESSION_FILES, *OPTIONAL_FILES):
        check_session_path(f"{rel}/{name}", data_root)  # no file may link out of the root
    return load_session_files(
        d / "session.yaml", d / "captures.png", d / "turntable.vnl", rel, flat_field=flat_field
    )


def load_session_files(
    session_yaml,
    captures_png,
    turntable_vnl,
    rel: str | None = None,
    flat_png=None,
    dark_png=None,
    flat_field: bool = True,
    data_root=None,
) -> Session:
    """`load_session` from explicit file paths (how the stage scripts are called).

    flat_png / dark_png default to flat.png / dark.png beside captures_png when
    those exist; flat_field=False ignores both (the uncorrected captures). With
    `data_root`, a file that resolves outside it (a symlink out) is refused."""
    given = [session_yaml, captures_png, turntable_vnl, flat_png, dark_png]
    for path in [p for p in given if p is not None] if data_root is not None else []:
        check_inside(path, data_root, "the data root", _LINK_FIX)
    meta = read_session_meta(session_yaml)
    header = pngfile.check_header(captures_png, meta["sensor"]["pixels"], CAPTURES_PNG)
    turntable = read_turntable(turntable_vnl, captures=header.height)  # before decoding
    # revision 3 (linecal.head): a pan_over_tilt head needs tilt_deg; a tilt logged
    # differently per stripe with no turntable.head stated is worth a warning
    head.check_turntable(meta, turntable, turntable_vnl)
    if warning := head.tilt_warning(meta, turntable):
        logging.getLogger(__name__).warning("%s: %s", session_yaml, warning)
    image = pngfile.decode(captures_png, header, CAPTURES_PNG)
    reference_row = {
        int(s): int(turntable["row"][(turntable["stripe"] == s) & turntable["reference"]][0])
        for s in np.unique(turntable["stripe"])
    }
    ff = None
    if flat_field:
        flat_png, dark_png = find_flat_files(captures_png, flat_png, dark_png)
        for path in [p for p in (flat_png, dark_png) if p is not None and data_root is not None]:
            check_inside(path, data_root, "the data root", _LINK_FIX)
        if flat_png is not None:
            ff = FlatField.from_files(flat_png, dark_png, meta["sensor"]["pixels"])
    directory = Path(session_yaml).parent
    files = tuple(Path(f) for f in (session_yaml, captures_png, turntable_vnl))
    return Session(
        rel or directory.as_posix(), directory, meta, image, turntable, reference_row, ff, files
    )


def find_flat_files(captures_png, flat_png=None, dark_png=None) -> tuple[Path | None, Path | None]:
    """(flat.png, dark.png) of a session: the given paths, else the files beside
    captures.png that exist (of any type: a FIFO or a dangling link is refused by the
    reader, not skipped); a dark without a flat is refused."""
    beside = Path(captures_png).parent
    if flat_png is None and os.path.lexists(beside / "flat.png"):
        flat_png = beside / "flat.png"
    if dark_png is None and os.path.lexists(beside / "dark.png"):
        dark_png = beside / "dark.png"
    if dark_png is not None and flat_png is None:
        raise LinecalError(
            dark_png,
            "dark.png without flat.png: a dark capture is only used to correct with a flat",
            "add flat.png (a uniformly lit white target, same lens and exposure) or remove "
            f"dark.png (see {DOCS})",
        )
    return (
        None if flat_png is None else Path(flat_png),
        None if dark_png is None else Path(dark_png),
    )
