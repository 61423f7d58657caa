"""session.yaml: its schema, validated with the contract's messages, and its mount block.

meta = read_session_meta("data/6mm/s01/session.yaml")   # defaults filled in
meta = validate_session_meta(parsed, "session.yaml")
Mount.from_meta(meta)                                   # or None

The workflow checks its sessions' session.yaml against the schema when it builds its
jobs (`schema_checked_environment`, in Snakemake's process, which has jsonschema loaded
for the config) and hands the digests of the bytes that passed to its jobs in their
environment (SCHEMA_CHECKED_ENV; not in params, which would make a rerun of every job
whose session.yaml the run itself wrote). Rule session's job checks only other bytes
(`trust_schema_check`), so that it imports no jsonschema for a file checked already.

The workflow reads each session.yaml several times when it builds its jobs (the digests
above, the mounts, drift's lens labels): the bytes are read every time (every file check
of `safeyaml.read_bytes` made), their parse and their check done once per process for
the same bytes (`read_session_yaml`, `read_session_meta`: by their SHA-256, so an edited
file is parsed and checked again, whatever its size or times).
"""

from __future__ import annotations

import copy
import datetime
import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import jsonschema

from linecal.errors import LinecalError
from linecal.safeyaml import DOCS, load, loads_mapping, read_bytes

SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "session.schema.yaml"

# SHA-256 digests of session.yaml bytes that passed the schema check (`trust_schema_check`)
_SCHEMA_CHECKED: set[str] = set()
# the environment variable of the digests the workflow's jobs are given, space-separated
SCHEMA_CHECKED_ENV = "LINECAL_SCHEMA_CHECKED"
# at most this many characters in it (Linux refuses one of more than 128 kB to a new
# process): beyond, no digest is given and the jobs check every session.yaml
MAX_SCHEMA_CHECKED_CHARS = 65_000


@cache
def session_schema() -> dict:
    return load(SCHEMA_PATH)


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


def validate_session_meta(
    meta: dict, path: str | Path | None = None, schema_checked: bool = False
) -> dict:
    """Validate a parsed session.yaml against the package's session schema (unless
    `schema_checked`: its bytes passed already) and the checks beyond it; fill defaults."""
    if not isinstance(meta, dict):
        raise LinecalError(
            path, "session.yaml must be a YAML mapping", "write key: value pairs at the top level"
        )
    bad_keys = [k for k in meta if not isinstance(k, str)]
    if bad_keys:
        raise LinecalError(path, f"key {bad_keys[0]!r} is not a string", "use plain names as keys")
    meta = _dates_to_strings(meta)
    if not schema_checked:
        import jsonschema  # here: jobs that read no session.yaml do not import it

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


# session.yaml contents parsed (not validated) and validated (the schema checked) in this
# process, by the SHA-256 of the bytes: a file's parse and check made once per content
_PARSED: dict[str, dict] = {}
_VALIDATED: dict[str, dict] = {}


def _read(path: Path) -> tuple[str, dict]:
    """(the SHA-256 of session.yaml `path`'s bytes, their parsed mapping: shared, not to be
    changed); the bytes read now, their parse by `_PARSED` when seen before."""
    raw = read_bytes(path, "session.yaml")
    sha256 = hashlib.sha256(raw).hexdigest()
    if sha256 not in _PARSED:
        _PARSED[sha256] = loads_mapping(raw, path, "session.yaml")
    return sha256, _PARSED[sha256]


def read_session_yaml(path: str | Path) -> dict:
    """session.yaml `path` parsed, not validated (what `safeyaml.read_yaml_mapping` gives
    and the same errors), parsed once per process while its bytes are the same."""
    return copy.deepcopy(_read(Path(path))[1])


def read_session_meta(path: str | Path) -> dict:
    """session.yaml `path` read and validated (`validate_session_meta`), its schema check
    left out when its bytes are those of a digest `trust_schema_check` was given;
    parsed and checked once per process while its bytes are the same."""
    path = Path(path)
    sha256, parsed = _read(path)
    if sha256 not in _VALIDATED:
        trusted = sha256 in _SCHEMA_CHECKED
        _VALIDATED[sha256] = validate_session_meta(copy.deepcopy(parsed), path, trusted)
    return copy.deepcopy(_VALIDATED[sha256])


def schema_checked_sha256(path: str | Path) -> str:
    """The SHA-256 of session.yaml `path`'s bytes if they pass `validate_session_meta`, else
    "" (missing, unreadable or invalid: the job that reads it says why)."""
    path = Path(path)
    try:
        sha256, parsed = _read(path)
        if sha256 not in _VALIDATED:
            _VALIDATED[sha256] = validate_session_meta(copy.deepcopy(parsed), path)
    except (LinecalError, OSError):
        return ""
    return sha256


def schema_checked_environment(paths: Iterable[str | Path]) -> str:
    """SCHEMA_CHECKED_ENV's value: the digests (`schema_checked_sha256`) of the session.yaml
    files `paths` that pass the check, space-separated; "" beyond MAX_SCHEMA_CHECKED_CHARS."""
    value = " ".join(sorted(set(filter(None, map(schema_checked_sha256, paths)))))
    return value if len(value) <= MAX_SCHEMA_CHECKED_CHARS else ""


def trust_schema_check(sha256s: Iterable[str]) -> None:
    """Let this process's `read_session_meta` leave out the schema check of session.yaml
    bytes with these digests (of `schema_checked_sha256`; "" is ignored)."""
    _SCHEMA_CHECKED.update(s for s in sha256s if s)


def trust_job_environment() -> None:
    """`trust_schema_check` of the digests the workflow gave this job in its environment
    (SCHEMA_CHECKED_ENV: the session.yaml bytes checked when it built its jobs)."""
    trust_schema_check(os.environ.get(SCHEMA_CHECKED_ENV, "").split())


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
