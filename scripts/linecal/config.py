"""The workflow configuration: config/config.yaml validated against schemas/config.schema.yaml.

cfg = load_config("config/config.yaml")   # defaults filled in, like Snakemake's validate
"""

from __future__ import annotations

from pathlib import Path

import yaml

from linecal.errors import LinecalError

CONFIG_SCHEMA = Path(__file__).resolve().parents[2] / "schemas" / "config.schema.yaml"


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
            path, f"invalid configuration ({e})", "see schemas/config.schema.yaml for every key"
        ) from None
    return cfg
