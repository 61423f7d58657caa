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


def validate(cfg: dict) -> dict:
    """`cfg` checked against the config schema (CONFIG_SCHEMA) and filled with its
    defaults in place, as `snakemake.utils.validate(cfg, CONFIG_SCHEMA)` does: JSON Schema
    Draft 2020-12, each property's default set before its block is checked, the schema's
    `$id` its file's URI (its `$ref`s are local), the first violation raised as
    Snakemake's WorkflowError("Error validating config file.", error). The schema is
    parsed by libyaml (Snakemake's reader takes PyYAML's Python parser, most of its
    cost at the workflow's start); returns `cfg`."""
    # imported here: a job that reads its settings from params imports no jsonschema
    import jsonschema
    from referencing import Registry, Resource
    from snakemake_interface_common.exceptions import WorkflowError

    schema = safeyaml.load(CONFIG_SCHEMA, "the config schema", result=True)
    schema["$id"] = CONFIG_SCHEMA.as_uri()
    registry = Registry().with_resource(str(CONFIG_SCHEMA), Resource.from_contents(schema))
    base = jsonschema.Draft202012Validator
    check_properties = base.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for name, subschema in properties.items():
                if "default" in subschema:
                    instance.setdefault(name, subschema["default"])
        yield from check_properties(validator, properties, instance, schema)

    filling = jsonschema.validators.extend(base, {"properties": set_defaults})
    try:
        filling(schema, registry=registry).validate(cfg)
    except jsonschema.ValidationError as e:
        raise WorkflowError("Error validating config file.", e) from None
    return cfg


def check_config_files(paths) -> None:
    """Each config file read again by linecal's reader, which refuses what Snakemake's
    takes (a key given twice: the last wins there), as a LinecalError naming the file;
    by libyaml (a file libyaml refuses by the Python parser, for its message)."""
    for path in paths:
        raw = safeyaml.read_bytes(path, "the config")
        safeyaml.loads_mapping(raw, path, "the config", result=True)


def load_config(path: str | Path, overrides: dict | None = None) -> dict:
    """config file `path` (with `overrides`) read by linecal's reader and `validate`d;
    every problem a LinecalError naming the file."""
    path = Path(path)
    cfg = safeyaml.load(path, "the config") or {}
    if not isinstance(cfg, dict):
        raise LinecalError(path, "the config must be a YAML mapping", "write key: value pairs")
    cfg.update(overrides or {})
    try:
        validate(cfg)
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
