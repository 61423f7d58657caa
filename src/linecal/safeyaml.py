"""YAML files read safely: a size limit, a safe loader, and a LinecalError for every problem.

    meta = read_yaml_mapping("data/6mm/s01/session.yaml", "session.yaml")
    doc = read_result_yaml("results/sessions/6mm/s01/calibration.yaml", "calibration.yaml")

What people write (session.yaml, templates, truth.yaml) is read by PyYAML's Python
parser, whose messages the errors quote; the workflow's own results by libyaml.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from linecal.errors import LinecalError

DOCS = "docs/session-format.md"
MAX_YAML_BYTES = 1_000_000
# the results the workflow writes itself (a 16k-pixel session's mrcal.yaml is 2 MB): a
# stage never refuses a file a stage wrote
MAX_RESULT_YAML_BYTES = 256_000_000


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
