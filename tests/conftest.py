"""Shared fixtures: the workflow config and small synthetic sessions."""

from __future__ import annotations

import copy
import logging
from pathlib import Path

import pytest

from linecal import config as linecal_config
from linecal.workflow import stage

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def workflow_config():
    return linecal_config.load_config(ROOT / "config" / "config.yaml")


@pytest.fixture
def small_simulation(workflow_config):
    """The default simulation block with fewer stripes (fast)."""
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 3
    return sim


@pytest.fixture
def linecal_log():
    """Restores linecal's logger after a test that routes it (stage.start, run_rule)."""
    log = logging.getLogger(stage.LOGGER)
    saved = (list(log.handlers), log.propagate, log.level)
    yield log
    for handler in log.handlers:
        if handler not in saved[0]:
            handler.close()
    log.handlers[:], log.propagate, log.level = saved
