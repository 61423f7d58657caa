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
YAML is read with `yaml.safe_load` only. Session paths are confined to the data
root (no `..`, no symlink that leaves it) and made of letters, digits, `.`,
`_`, `-`, so no name can smuggle anything into a shell command or a path.
"""

from __future__ import annotations

import datetime
import io
import logging
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

if TYPE_CHECKING:
    import jsonschema

from linecal import head, vnlog
from linecal.errors import LinecalError
from linecal.flatfield import FlatField

SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "session.schema.yaml"
COMPONENT = re.compile(r"^[A-Za-z0-9._-]+$")
SESSION_PATH = r"[A-Za-z0-9._-]+(?:/[A-Za-z0-9._-]+)*"
TURNTABLE_COLUMNS = ("row", "stripe", "pan_deg", "reference")

# Refuse images whose header promises more than this before decoding them:
# 2**30 samples (1 GiB as 8-bit) holds a 16384-px session of 3000+ captures per
# stripe and ten stripes.
MAX_PNG_SAMPLES = 2**30
DOCS = "docs/session-format.md"
MAX_YAML_BYTES = 1_000_000
# the results the workflow writes itself (a 16k-pixel session's mrcal.yaml is 2 MB): a
# stage never refuses a file a stage wrote
MAX_RESULT_YAML_BYTES = 256_000_000
MAX_VNL_BYTES = 200_000_000


@cache
def session_schema() -> dict:
    return yaml.safe_load(SCHEMA_PATH.read_text())


def check_session_path(rel: str, data_root: str | Path | None = None) -> str:
    """Validate a session path relative to the data root; return it in posix form."""
    parts = rel.split("/")
    for part in parts:
        if part in ("", ".", "..") or not COMPONENT.match(part):
            raise LinecalError(
                rel,
                f"session path component {part!r} is not allowed",
                "name session folders with letters, digits, '.', '_' and '-' only "
                "(no '..', no spaces)",
            )
    if data_root is not None:
        root = Path(data_root).resolve()
        real = (Path(data_root) / rel).resolve()
        if root != real and root not in real.parents:
            raise LinecalError(
                Path(data_root) / rel,
                f"the session resolves to {real}, outside the data root {root}",
                "copy the session into the data root instead of linking to it",
            )
    return rel


def discover_sessions(data_root: str | Path) -> list[str]:
    """Sorted paths (relative to `data_root`) of every folder holding a session.yaml.

    Symbolic links are followed so that a session linked from outside the data
    root is refused loudly rather than skipped.
    """
    root = Path(data_root)
    if not root.is_dir():
        return []
    found, seen = [], set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:  # a link cycle
            dirnames.clear()
            continue
        seen.add(real)
        dirnames.sort()
        if "session.yaml" not in filenames:
            continue
        rel = Path(dirpath).relative_to(root).as_posix()
        if rel == ".":
            raise LinecalError(
                Path(dirpath) / "session.yaml",
                "a session.yaml sits directly in the data root",
                "put each session in its own folder below the data root, e.g. data/mylens/s01/",
            )
        found.append(check_session_path(rel, root))
    return sorted(found)


def _load_yaml_mapping(
    path: Path, what: str, loader=yaml.SafeLoader, max_bytes: int = MAX_YAML_BYTES
) -> dict:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise LinecalError(path, f"{what} is missing", f"write {path.name} (see {DOCS})") from None
    if size > max_bytes:
        raise LinecalError(
            path,
            f"{size} bytes is far too large for {what}",
            f"keep {path.name} under {max_bytes} bytes",
        )
    try:
        raw = path.read_bytes()
        try:
            data = yaml.load(raw, Loader=loader)  # a safe loader: SafeLoader or CSafeLoader
        except yaml.YAMLError:
            if loader is yaml.SafeLoader:
                raise
            data = yaml.safe_load(raw)  # the Python parser's message, or its reading
    except yaml.YAMLError as e:
        raise LinecalError(
            path, f"not valid YAML ({str(e).splitlines()[0]})", "fix the YAML syntax"
        ) from None
    except (UnicodeDecodeError, ValueError) as e:
        raise LinecalError(path, f"not valid YAML text ({e})", "write it as UTF-8 YAML") from None
    except RecursionError:
        raise LinecalError(
            path, "YAML nested too deeply to read", "write a flat key: value mapping"
        ) from None
    if not isinstance(data, dict):
        raise LinecalError(
            path,
            f"{what} must be a YAML mapping, found {type(data).__name__}",
            f"write key: value pairs at the top level (see {DOCS})",
        )
    return data


def _dates_to_strings(value):
    if isinstance(value, dict):
        return {k: _dates_to_strings(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_dates_to_strings(v) for v in value]
    if isinstance(value, (datetime.date, datetime.datetime)):
        return value.isoformat()
    return value


def _schema_error(e: jsonschema.ValidationError, path) -> LinecalError:
    """A LinecalError for the first schema violation, in the contract's words."""
    where = ".".join(str(p) for p in e.path) or "(top level)"
    if e.validator == "additionalProperties":
        unknown = sorted(map(str, set(e.instance) - set(e.schema.get("properties", {}))))
        allowed = ", ".join(e.schema.get("properties", {}))
        return LinecalError(
            path,
            f"unknown key(s) {', '.join(unknown)} in {where}",
            f"check the spelling; allowed here: {allowed} (free-form data goes under extra:)",
        )
    if e.validator == "required":
        return LinecalError(path, f"{where}: {e.message}", f"add the missing key (see {DOCS})")
    if e.validator == "dependentRequired":
        key, missing = next(
            (k, [n for n in needs if n not in e.instance])
            for k, needs in e.validator_value.items()
            if k in e.instance and any(n not in e.instance for n in needs)
        )
        return LinecalError(
            path,
            f"{where}: {key} is given without {', '.join(missing)}",
            f"add {', '.join(missing)} or leave {key} out (see {DOCS})",
        )
    described = " ".join(e.schema.get("description", "").split()).rstrip(".")
    fix = f"correct the value: {described}" if described else "correct the value"
    if e.validator in ("pattern", "oneOf", "anyOf"):  # jsonschema's words are a regex or vague
        return LinecalError(path, f"{where}: {e.instance!r} is not allowed", f"{fix} (see {DOCS})")
    return LinecalError(path, f"{where}: {e.message}", f"{fix} (see {DOCS})")


def _first_non_finite(value, where=""):
    """(dotted key, value) of the first NaN or infinity in a parsed mapping, or None."""
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        if isinstance(value, float) and not np.isfinite(value):
            return where, value
        return None
    for k, v in items:
        found = _first_non_finite(v, f"{where}.{k}" if where else str(k))
        if found is not None:
            return found
    return None


def validate_session_meta(meta: dict, path: str | Path | None = None) -> dict:
    """Validate a parsed session.yaml against the package's session schema; fill defaults."""
    if not isinstance(meta, dict):
        raise LinecalError(
            path, "session.yaml must be a YAML mapping", "write key: value pairs at the top level"
        )
    bad_keys = [k for k in meta if not isinstance(k, str)]
    if bad_keys:
        raise LinecalError(path, f"key {bad_keys[0]!r} is not a string", "use plain names as keys")
    import jsonschema  # here: jobs that read no session.yaml do not import it

    meta = _dates_to_strings(meta)
    validator = jsonschema.Draft202012Validator(session_schema())
    errors = sorted(validator.iter_errors(meta), key=lambda e: (list(e.path), e.message))
    if errors:
        raise _schema_error(errors[0], path)
    bad = _first_non_finite({k: v for k, v in meta.items() if k != "extra"})
    if bad is not None:
        raise LinecalError(
            path,
            f"{bad[0]} is {bad[1]} (not a finite number)",
            f"write a finite value (see {DOCS})",
        )
    meta = dict(meta)
    sensor = dict(meta["sensor"])
    sensor.setdefault("image_center_px", (sensor["pixels"] - 1) / 2)
    if not 0 <= sensor["image_center_px"] <= sensor["pixels"] - 1:
        raise LinecalError(
            path,
            f"sensor.image_center_px {sensor['image_center_px']} is off the "
            f"sensor (0 .. {sensor['pixels'] - 1})",
            "leave it out to use (pixels - 1) / 2",
        )
    meta["sensor"] = sensor
    return meta


def read_session_meta(path: str | Path) -> dict:
    path = Path(path)
    return validate_session_meta(_load_yaml_mapping(path, "session.yaml"), path)


def read_yaml_mapping(path: str | Path, what: str | None = None) -> dict:
    """A YAML file that must hold a mapping (safe_load, size-limited)."""
    path = Path(path)
    return _load_yaml_mapping(path, what or path.name)


# libyaml's safe loader where PyYAML has it (6-9x faster on calibration.yaml): for the
# workflow's own results (written by yaml.safe_dump); what people write (session.yaml,
# the config) is read by the Python parser, whose messages the errors quote
_RESULT_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_result_yaml(path: str | Path, what: str | None = None) -> dict:
    """`read_yaml_mapping` of a result the workflow wrote (paper.yaml, mrcal.yaml,
    calibration.yaml): the same mapping, by libyaml; a file it cannot read goes to the
    Python parser, for its message."""
    path = Path(path)
    return _load_yaml_mapping(path, what or path.name, _RESULT_LOADER, MAX_RESULT_YAML_BYTES)


def read_truth(path: str | Path) -> dict:
    return read_yaml_mapping(path, "truth.yaml")


# ---------------------------------------------------------------- PNG -----


@dataclass(frozen=True)
class PngRole:
    """What a PNG of a session holds, for the reader's messages."""

    name: str  # file name in the contract
    noun: str  # "the captures", ...
    width_fix: str


CAPTURES_PNG = PngRole(
    "captures.png",
    "the captures",
    "re-export the captures at full sensor width or correct sensor.pixels",
)
FLAT_PNG = PngRole(
    "flat.png",
    "the flat-field captures",
    "capture the flat at full sensor width, with the camera settings of captures.png",
)
DARK_PNG = PngRole(
    "dark.png",
    "the dark captures",
    "capture the dark at full sensor width, with the camera settings of captures.png",
)


def png_header(data: bytes, path: str | Path, role: PngRole = CAPTURES_PNG):
    """(width, height, bit_depth, color_type) from PNG bytes, after checking its chunk structure.

    Walks every chunk and checks its CRC, so a truncated or corrupted file is
    refused with a clear message before any decoding (and before a huge image
    is allocated).
    """
    return _png_header(io.BytesIO(data), len(data), path, role)


def _png_header(f, size: int, path, role: PngRole):
    """`png_header` of an open binary file of `size` bytes, read chunk by chunk."""
    fix = f"re-export {role.noun} as a grayscale PNG (row r = capture r)"
    if f.read(8) != b"\x89PNG\r\n\x1a\n":
        raise LinecalError(path, "not a PNG file (bad signature)", fix)
    pos, header, seen_end = 8, None, False
    while pos < size:
        head = f.read(8)
        if pos + 12 > size or len(head) < 8:
            raise LinecalError(
                path,
                f"truncated PNG (chunk header cut at byte {pos})",
                "copy the file again; it is incomplete",
            )
        length, ctype = struct.unpack(">I4s", head)
        end = pos + 12 + length
        if end > size:
            raise LinecalError(
                path,
                f"truncated PNG ({ctype.decode('latin1')!r} chunk needs "
                f"{end} bytes, file has {size})",
                "copy the file again; it is incomplete",
            )
        body = f.read(length)
        (crc,) = struct.unpack(">I", f.read(4))
        if zlib.crc32(body, zlib.crc32(ctype)) & 0xFFFFFFFF != crc:
            raise LinecalError(
                path,
                f"corrupted PNG (CRC mismatch in chunk {ctype.decode('latin1')!r} at byte {pos})",
                "copy the file again; it is damaged",
            )
        if ctype == b"IHDR":
            header = struct.unpack(">IIBB", body[:10])
        if ctype == b"IEND":
            seen_end = True
            break
        pos = end
    if header is None:
        raise LinecalError(path, "PNG has no IHDR header", fix)
    if not seen_end:
        raise LinecalError(
            path, "truncated PNG (no IEND chunk)", "copy the file again; it is incomplete"
        )
    return header


def read_captures(path: str | Path, pixels: int) -> np.ndarray:
    """The line captures as a (captures, pixels) uint8 or uint16 array, validated."""
    return read_png_samples(path, pixels, CAPTURES_PNG)


def read_png_samples(path: str | Path, pixels: int, role: PngRole = CAPTURES_PNG) -> np.ndarray:
    """A session PNG (captures, flat or dark) as a (rows, pixels) uint8/uint16 array, validated."""
    import cv2

    path = Path(path)
    try:
        with path.open("rb") as f:  # checked chunk by chunk: the file is never held whole
            width, height, bit_depth, color_type = _png_header(
                f, os.fstat(f.fileno()).st_size, path, role
            )
    except FileNotFoundError:
        raise LinecalError(
            path, f"{role.name} is missing", f"write {role.noun} as {role.name}"
        ) from None
    if width * height > MAX_PNG_SAMPLES:
        raise LinecalError(
            path,
            f"{width} x {height} samples exceeds the limit of "
            f"{MAX_PNG_SAMPLES:,} samples per session",
            "split the session into several sessions",
        )
    if color_type != 0:
        raise LinecalError(
            path,
            f"PNG colour type {color_type} is not grayscale",
            f"store {role.noun} as a single-channel (grayscale) PNG",
        )
    if bit_depth not in (8, 16):
        raise LinecalError(
            path,
            f"PNG bit depth {bit_depth} is not supported",
            "store 8- or 16-bit samples (a smaller ADC MSB-aligned)",
        )
    if width != pixels:
        raise LinecalError(
            path,
            f"width is {width} px but session.yaml says sensor.pixels: {pixels}",
            role.width_fix,
        )
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.shape != (height, width):
        raise LinecalError(path, "PNG could not be decoded", f"re-export {role.noun}")
    expected = np.uint8 if bit_depth == 8 else np.uint16
    if image.dtype != expected:
        raise LinecalError(
            path,
            f"decoded as {image.dtype}, expected {expected.__name__}",
            f"re-export {role.noun}",
        )
    return image


# ----------------------------------------------------------- turntable -----


def read_turntable(path: str | Path, captures: int | None = None) -> dict[str, np.ndarray]:
    """turntable.vnl as arrays sorted by row; validates the columns and their consistency."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise LinecalError(
            path, "turntable.vnl is missing", "write the turntable log (one record per capture)"
        ) from None
    if size > MAX_VNL_BYTES:
        raise LinecalError(
            path, f"{size} bytes exceeds the limit of {MAX_VNL_BYTES}", "split the session"
        )
    columns, rows, _ = vnlog.read(path)
    missing = [c for c in TURNTABLE_COLUMNS if c not in columns]
    if missing:
        raise LinecalError(
            path,
            f"missing column(s) {', '.join(missing)} (the legend is '# {' '.join(columns)}')",
            "start the file with '# row stripe pan_deg reference'",
        )
    if not rows:
        raise LinecalError(path, "no records", "write one record per capture")
    idx = {c: columns.index(c) for c in columns}
    n = len(rows)
    row = np.empty(n, np.int64)
    stripe = np.empty(n, np.int64)
    pan = np.empty(n, float)
    ref = np.empty(n, bool)
    for i, (lineno, fields) in enumerate(rows):
        for name, out in (("row", row), ("stripe", stripe)):
            text = fields[idx[name]]
            try:
                out[i] = int(text)
            except (ValueError, OverflowError):
                raise LinecalError(
                    path,
                    f"line {lineno}: {name} {text!r} is not an integer",
                    f"write whole numbers in the {name} column",
                ) from None
        text = fields[idx["pan_deg"]]
        try:
            pan[i] = float(text)
        except ValueError:
            raise LinecalError(
                path,
                f"line {lineno}: pan_deg {text!r} is not a number",
                "write the turntable's pan reading in degrees",
            ) from None
        if not np.isfinite(pan[i]):
            raise LinecalError(
                path,
                f"line {lineno}: pan_deg is {text} (not finite)",
                "write the turntable's actual pan reading; drop the capture "
                "(and its PNG row) if the reading was lost",
            )
        text = fields[idx["reference"]]
        if text not in ("0", "1"):
            raise LinecalError(
                path,
                f"line {lineno}: reference {text!r} is not 0 or 1",
                "mark the aligned reference capture of each stripe with 1, all others with 0",
            )
        ref[i] = text == "1"
    order = np.argsort(row, kind="stable")
    row, stripe, pan, ref = row[order], stripe[order], pan[order], ref[order]
    dup = row[1:][row[1:] == row[:-1]]
    if dup.size:
        raise LinecalError(
            path,
            f"row {dup[0]} is listed more than once",
            "give every capture row exactly one record",
        )
    expected_n = captures if captures is not None else n
    if captures is not None and n != captures:
        raise LinecalError(
            path,
            f"{n} records but captures.png has {captures} rows",
            "write exactly one record per PNG row",
        )
    missing_rows = np.setdiff1d(np.arange(expected_n), row)
    if missing_rows.size:
        raise LinecalError(
            path,
            f"row {missing_rows[0]} has no record (rows must be 0 .. {expected_n - 1}, each once)",
            "write one record for every PNG row",
        )
    extra = [c for c in columns if c not in TURNTABLE_COLUMNS]
    out = {"row": row, "stripe": stripe, "pan_deg": pan, "reference": ref}
    for c in extra:
        out[c] = np.array([rows[k][1][idx[c]] for k in order])
    for s in np.unique(stripe):
        nref = int(np.count_nonzero(ref[stripe == s]))
        if nref != 1:
            raise LinecalError(
                path,
                f"stripe {s} has {nref} reference captures",
                "mark exactly one capture per stripe (the aligned pose of step 3 "
                "of the procedure) with reference 1",
            )
    return out


@dataclass(frozen=True)
class Mount:
    """A session's `mount` block: sessions sharing `id` are one rig, calibrated jointly."""

    id: str
    axis_offset_mm: tuple[float, float] | None = None  # hand-measured prior [x, z]
    axis_offset_sigma_mm: tuple[float, float] | None = None  # its 1-sigma [x, z]

    @classmethod
    def from_meta(cls, meta: dict) -> Mount | None:
        """From validated session.yaml contents; a scalar sigma applies to x and z."""
        block = meta.get("mount")
        if block is None:
            return None
        offset = block.get("axis_offset_mm")
        if offset is None:
            return cls(str(block["id"]))
        sigma = block["axis_offset_sigma_mm"]
        sigma_xz = (sigma, sigma) if isinstance(sigma, (int, float)) else sigma
        return cls(
            str(block["id"]),
            (float(offset[0]), float(offset[1])),
            (float(sigma_xz[0]), float(sigma_xz[1])),
        )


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
        files = list(self.files) or [
            self.directory / n for n in ("session.yaml", "captures.png", "turntable.vnl")
        ]
        return files + (list(self.flat_field.files) if self.flat_field is not None else [])


OPTIONAL_FILES = ("flat.png", "dark.png", "truth.yaml")


def load_session(data_root: str | Path, rel: str, flat_field: bool = True) -> Session:
    """Read and cross-check every file of one session (flat.png and dark.png where present)."""
    check_session_path(rel, data_root)
    d = Path(data_root) / rel
    for name in ("session.yaml", "captures.png", "turntable.vnl", *OPTIONAL_FILES):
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
) -> Session:
    """`load_session` from explicit file paths (how the stage scripts are called).

    flat_png / dark_png default to flat.png / dark.png beside captures_png when
    those exist; flat_field=False ignores both (the uncorrected captures)."""
    meta = read_session_meta(session_yaml)
    image = read_captures(captures_png, meta["sensor"]["pixels"])
    turntable = read_turntable(turntable_vnl, captures=image.shape[0])
    # revision 3 (linecal.head): a pan_over_tilt head needs tilt_deg; a tilt logged
    # differently per stripe with no turntable.head stated is worth a warning
    head.check_turntable(meta, turntable, turntable_vnl)
    if warning := head.tilt_warning(meta, turntable):
        logging.getLogger(__name__).warning("%s: %s", session_yaml, warning)
    reference_row = {
        int(s): int(turntable["row"][(turntable["stripe"] == s) & turntable["reference"]][0])
        for s in np.unique(turntable["stripe"])
    }
    ff = None
    if flat_field:
        flat_png, dark_png = find_flat_files(captures_png, flat_png, dark_png)
        if flat_png is not None:
            ff = FlatField.from_files(flat_png, dark_png, meta["sensor"]["pixels"])
    directory = Path(session_yaml).parent
    files = tuple(Path(f) for f in (session_yaml, captures_png, turntable_vnl))
    return Session(
        rel or directory.as_posix(), directory, meta, image, turntable, reference_row, ff, files
    )


def find_flat_files(captures_png, flat_png=None, dark_png=None) -> tuple[Path | None, Path | None]:
    """(flat.png, dark.png) of a session: the given paths, else the files beside
    captures.png that exist; a dark without a flat is refused."""
    beside = Path(captures_png).parent
    if flat_png is None and (beside / "flat.png").is_file():
        flat_png = beside / "flat.png"
    if dark_png is None and (beside / "dark.png").is_file():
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


def group_mounts(metas: dict[str, dict], data_root: str | Path | None = None) -> dict:
    """{mount id: sorted session paths} of the sessions (path -> validated meta) that
    have a `mount`; refuses a mount whose sessions differ in lens, sensor or prior."""
    groups: dict[str, list[str]] = {}
    for rel in sorted(metas):
        mount = Mount.from_meta(metas[rel])
        if mount is not None:
            groups.setdefault(mount.id, []).append(rel)
    for mount_id, paths in groups.items():
        first = metas[paths[0]]
        for rel in paths[1:]:
            problem = _mount_mismatch(first, metas[rel])
            if problem:
                where = Path(data_root) / rel if data_root is not None else Path(rel)
                raise LinecalError(
                    where / "session.yaml",
                    f"mount {mount_id!r}: {problem} in {paths[0]}",
                    "sessions of one mount share one lens and one mounting: give this "
                    "session another mount id, or correct it",
                )
    return groups


def _mount_mismatch(a: dict, b: dict) -> str | None:
    for key, what in (("lens", "lens label"), ("sensor", "sensor"), ("mount", "mount prior")):
        if a.get(key) != b.get(key):
            return f"its {what} {b.get(key)!r} differs from {a.get(key)!r}"
    return None


# ------------------------------------------------------------- writing -----


def encode_png(image: np.ndarray) -> bytes:
    """Grayscale 8- or 16-bit PNG bytes (deterministic for equal input).

    zlib's run-length strategy: on line captures (smooth rows, sharp edges) it
    measured 4 times faster than the default strategy at level 6 and 3 % smaller.
    """
    import cv2

    if image.ndim != 2 or image.dtype not in (np.uint8, np.uint16):
        raise ValueError("captures must be a 2-D uint8 or uint16 array")
    rle = [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    params = [cv2.IMWRITE_PNG_COMPRESSION, 6, *rle]
    ok, buf = cv2.imencode(".png", image, params)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def format_turntable(turntable: dict[str, np.ndarray], comments=()) -> str:
    """turntable.vnl text: the four contract columns first, extra columns after."""
    formats = {"pan_deg": "%.7f", "tilt_deg": "%.5f"}
    ordered = {c: turntable[c] for c in TURNTABLE_COLUMNS}
    ordered.update({c: v for c, v in turntable.items() if c not in TURNTABLE_COLUMNS})
    return vnlog.format_table(ordered, formats, comments)


def write_session(
    directory: str | Path,
    meta: dict,
    image: np.ndarray,
    turntable: dict,
    truth: dict | None = None,
    flat: np.ndarray | None = None,
    dark: np.ndarray | None = None,
) -> list[Path]:
    """Write a session directory in the contract's form; each file atomically.

    flat.png / dark.png are written when given and removed when not (a stale
    flat from an earlier run must not correct new captures)."""
    from linecal import fileio

    directory = Path(directory)
    validate_session_meta(meta, directory / "session.yaml")  # never write an invalid session
    if dark is not None and flat is None:
        raise ValueError("a dark capture needs a flat (dark.png without flat.png is refused)")
    paths = []
    png = directory / "captures.png"
    fileio.write_bytes_atomic(png, encode_png(image))
    paths.append(png)
    for name, samples in (("flat.png", flat), ("dark.png", dark)):
        if samples is None:
            (directory / name).unlink(missing_ok=True)
            continue
        fileio.write_bytes_atomic(directory / name, encode_png(samples))
        paths.append(directory / name)
    vnl = directory / "turntable.vnl"
    fileio.write_text_atomic(vnl, format_turntable(turntable, ["pan readings in degrees"]))
    paths.append(vnl)
    if truth is not None:
        t = directory / "truth.yaml"
        fileio.write_yaml_atomic(
            t,
            truth,
            header="parameters this synthetic session was made with; no solver reads this file",
        )
        paths.append(t)
    yml = directory / "session.yaml"  # last: its presence marks a complete session
    fileio.write_yaml_atomic(yml, meta)
    paths.append(yml)
    return paths
