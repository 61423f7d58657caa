"""The workflow configuration: config/config.yaml validated against its schema.

    cfg = load_config("config/config.yaml")   # defaults filled in, like Snakemake's validate
    schema_path("config")                     # src/linecal/schemas/config.schema.yaml
    es = settings(edges.EdgeSettings, cfg["edges"], "edges")   # a bad value: LinecalError

The schemas (config and session.yaml) are package data of linecal; the
schema's defaults of `edges`, `paper_solver` and `mrcal_fit` are those of the
settings dataclasses (tests/test_config.py checks it).
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping, Sequence
from pathlib import Path

from linecal import safeyaml
from linecal.errors import LinecalError
from linecal.jobenv import (  # noqa: F401 (the job environment, re-exported)
    BLAS_ONE_THREAD,
    NUMPY_NO_HUGEPAGES,
    set_job_environment,
)

SCHEMAS = Path(__file__).resolve().parent / "schemas"


def schema_path(name: str) -> Path:
    """The JSON schema `name` ("config" or "session") shipped with the package."""
    return SCHEMAS / f"{name}.schema.yaml"


CONFIG_SCHEMA = schema_path("config")


def load_config(path: str | Path, overrides: dict | None = None) -> dict:
    from snakemake.utils import validate

    path = Path(path)
    cfg = safeyaml.load(path, "the config") or {}
    if not isinstance(cfg, dict):
        raise LinecalError(path, "the config must be a YAML mapping", "write key: value pairs")
    cfg.update(overrides or {})
    try:
        validate(cfg, str(CONFIG_SCHEMA))
    except Exception as e:  # snakemake's WorkflowError carries the jsonschema message
        raise LinecalError(
            path,
            f"invalid configuration ({e})",
            "see src/linecal/schemas/config.schema.yaml for every key",
        ) from None
    return cfg


def settings[T](cls: type[T], values: Mapping | None, key: str) -> T:
    """`cls.from_mapping(values)`: the settings of config block `key`, as a LinecalError if bad."""
    try:
        return cls.from_mapping(values)  # a LinecalError of its own passes as it is
    except (TypeError, ValueError) as e:
        raise LinecalError(
            None,
            f"bad {key} settings in the config ({e})",
            f"see {key} in src/linecal/schemas/config.schema.yaml ({cls.__name__} in "
            f"{cls.__module__})",
        ) from None


def selected_sessions(sessions: Sequence[str], patterns: str | Sequence[str] | None) -> list[str]:
    """The sessions (paths below the data root) that config `sessions` selects: all for
    None, else those matching one of the shell-style patterns (fnmatch, `*` matches `/`
    too). A pattern that matches no session is a LinecalError (a typo runs nothing)."""
    if patterns is None:
        return list(sessions)
    patterns = [patterns] if isinstance(patterns, str) else list(patterns)
    unmatched = [p for p in patterns if not fnmatch.filter(sessions, p)]
    if unmatched or not patterns:
        shown = ", ".join(list(sessions)[:6]) + (", ..." if len(sessions) > 6 else "")
        raise LinecalError(
            None,
            f"config sessions: {', '.join(unmatched) or '[]'} matches none of the sessions "
            f"under the data root ({shown or 'none found'})",
            "give patterns of session paths below data_dir, e.g. --config 'sessions=lab/*', "
            "or sessions=null for all",
        )
    return [s for s in sessions if any(fnmatch.fnmatchcase(s, p) for p in patterns)]
