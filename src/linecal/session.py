"""Reading and validating session directories (shared/spec/session-format.md, format 1).

    paths = discover_sessions("data")               # ["synthetic/06mm/s01", ...]
    s = load_session("data", "synthetic/06mm/s01")  # validates all three files together
    s.image          # (captures, pixels) uint8/uint16, row r = capture r
    s.pan_deg        # (captures,) pan reading of each row
    s.stripe         # (captures,) stripe id of each row
    s.reference_row  # {stripe: row of its reference capture}

Every problem raises `LinecalError` naming the file, the problem and the fix.
YAML is read with `yaml.safe_load` only. Session paths are confined to the data
root (no `..`, no symlink that leaves it) and made of letters, digits, `.`,
`_`, `-`, so no name can smuggle anything into a shell command or a path.
"""

from __future__ import annotations

import datetime
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import jsonschema
import numpy as np
import yaml

from linecal import vnlog
from linecal.errors import LinecalError

SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "session.schema.yaml"
COMPONENT = re.compile(r"^[A-Za-z0-9._-]+$")
SESSION_PATH = r"[A-Za-z0-9._-]+(?:/[A-Za-z0-9._-]+)*"
TURNTABLE_COLUMNS = ("row", "stripe", "pan_deg", "reference")

# Refuse images whose header promises more than this before decoding them.
MAX_PNG_SAMPLES = 200_000_000
MAX_YAML_BYTES = 1_000_000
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


def _load_yaml_mapping(path: Path, what: str) -> dict:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise LinecalError(
            path, f"{what} is missing", f"write {path.name} (see the README)"
        ) from None
    if size > MAX_YAML_BYTES:
        raise LinecalError(
            path,
            f"{size} bytes is far too large for {what}",
            f"keep {path.name} under {MAX_YAML_BYTES} bytes",
        )
    try:
        data = yaml.safe_load(path.read_bytes())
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
            "write key: value pairs at the top level (see the README)",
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


def validate_session_meta(meta: dict, path: str | Path | None = None) -> dict:
    """Validate a parsed session.yaml against the package's session schema; fill defaults."""
    if not isinstance(meta, dict):
        raise LinecalError(
            path, "session.yaml must be a YAML mapping", "write key: value pairs at the top level"
        )
    bad_keys = [k for k in meta if not isinstance(k, str)]
    if bad_keys:
        raise LinecalError(path, f"key {bad_keys[0]!r} is not a string", "use plain names as keys")
    meta = _dates_to_strings(meta)
    validator = jsonschema.Draft202012Validator(session_schema())
    errors = sorted(validator.iter_errors(meta), key=lambda e: (list(e.path), e.message))
    if errors:
        e = errors[0]
        where = ".".join(str(p) for p in e.path) or "(top level)"
        if e.validator == "additionalProperties":
            unknown = sorted(map(str, set(e.instance) - set(e.schema.get("properties", {}))))
            allowed = ", ".join(e.schema.get("properties", {}))
            raise LinecalError(
                path,
                f"unknown key(s) {', '.join(unknown)} in {where}",
                f"check the spelling; allowed here: {allowed} (free-form data goes under extra:)",
            )
        if e.validator == "required":
            raise LinecalError(
                path,
                f"{where}: {e.message}",
                "add the missing key (see the session format in the README)",
            )
        raise LinecalError(
            path,
            f"{where}: {e.message}",
            "correct the value (see the session format in the README)",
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


def read_truth(path: str | Path) -> dict:
    return read_yaml_mapping(path, "truth.yaml")


# ---------------------------------------------------------------- PNG -----


def png_header(data: bytes, path: str | Path) -> tuple[int, int, int, int]:
    """(width, height, bit_depth, color_type) from a PNG, after checking its chunk structure.

    Walks every chunk and checks its CRC, so a truncated or corrupted file is
    refused with a clear message before any decoding (and before a huge image
    is allocated).
    """
    fix = "re-export the captures as a grayscale PNG (row r = capture r)"
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise LinecalError(path, "not a PNG file (bad signature)", fix)
    pos, header, seen_end = 8, None, False
    while pos < len(data):
        if pos + 12 > len(data):
            raise LinecalError(
                path,
                f"truncated PNG (chunk header cut at byte {pos})",
                "copy the file again; it is incomplete",
            )
        length, ctype = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 12 + length
        if end > len(data):
            raise LinecalError(
                path,
                f"truncated PNG ({ctype.decode('latin1')!r} chunk needs "
                f"{end} bytes, file has {len(data)})",
                "copy the file again; it is incomplete",
            )
        body = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : end])
        if zlib.crc32(ctype + body) & 0xFFFFFFFF != crc:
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
    import cv2

    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise LinecalError(
            path, "captures.png is missing", "write the line captures as captures.png"
        ) from None
    width, height, bit_depth, color_type = png_header(data, path)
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
            "store the captures as a single-channel (grayscale) PNG",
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
            "re-export the captures at full sensor width or correct sensor.pixels",
        )
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2 or image.shape != (height, width):
        raise LinecalError(path, "PNG could not be decoded", "re-export the captures")
    expected = np.uint8 if bit_depth == 8 else np.uint16
    if image.dtype != expected:
        raise LinecalError(
            path,
            f"decoded as {image.dtype}, expected {expected.__name__}",
            "re-export the captures",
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


@dataclass
class Session:
    """One validated session: metadata, captures and turntable log, consistent."""

    path: str
    directory: Path
    meta: dict
    image: np.ndarray
    turntable: dict[str, np.ndarray]
    reference_row: dict[int, int] = field(default_factory=dict)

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

    def input_files(self) -> list[Path]:
        return [self.directory / n for n in ("session.yaml", "captures.png", "turntable.vnl")]


def load_session(data_root: str | Path, rel: str) -> Session:
    """Read and cross-check session.yaml, captures.png and turntable.vnl of one session."""
    check_session_path(rel, data_root)
    d = Path(data_root) / rel
    for name in ("session.yaml", "captures.png", "turntable.vnl", "truth.yaml"):
        check_session_path(f"{rel}/{name}", data_root)  # no file may link out of the root
    return load_session_files(d / "session.yaml", d / "captures.png", d / "turntable.vnl", rel)


def load_session_files(
    session_yaml, captures_png, turntable_vnl, rel: str | None = None
) -> Session:
    """`load_session` from explicit file paths (how the stage scripts are called)."""
    meta = read_session_meta(session_yaml)
    image = read_captures(captures_png, meta["sensor"]["pixels"])
    turntable = read_turntable(turntable_vnl, captures=image.shape[0])
    reference_row = {
        int(s): int(turntable["row"][(turntable["stripe"] == s) & turntable["reference"]][0])
        for s in np.unique(turntable["stripe"])
    }
    directory = Path(session_yaml).parent
    return Session(rel or directory.as_posix(), directory, meta, image, turntable, reference_row)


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
    directory: str | Path, meta: dict, image: np.ndarray, turntable: dict, truth: dict | None = None
) -> list[Path]:
    """Write a session directory in the contract's form; each file atomically."""
    from linecal import fileio

    directory = Path(directory)
    validate_session_meta(meta, directory / "session.yaml")  # never write an invalid session
    paths = []
    png = directory / "captures.png"
    fileio.write_bytes_atomic(png, encode_png(image))
    paths.append(png)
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
