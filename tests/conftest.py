"""Shared fixtures: the workflow config and small synthetic sessions."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

from linecal import config as linecal_config  # noqa: E402


@pytest.fixture(scope="session")
def workflow_config():
    return linecal_config.load_config(ROOT / "config" / "config.yaml")


@pytest.fixture
def small_simulation(workflow_config):
    """The default simulation block with fewer stripes (fast)."""
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 3
    return sim
