"""The workflow configuration: config/config.yaml validated against its schema.

    cfg = load_config("config/config.yaml")   # defaults filled in, like Snakemake's validate
    schema_path("config")                     # src/linecal/schemas/config.schema.yaml

The schemas (config and session.yaml) are package data of linecal.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from linecal.errors import LinecalError

SCHEMAS = Path(__file__).resolve().parent / "schemas"


def schema_path(name: str) -> Path:
    """The JSON schema `name` ("config" or "session") shipped with the package."""
    return SCHEMAS / f"{name}.schema.yaml"


CONFIG_SCHEMA = schema_path("config")


def load_config(path: str | Path, overrides: dict | None = None) -> dict:
    from snakemake.utils import validate

    path = Path(path)
    cfg = yaml.safe_load(path.read_text()) or {}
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
