"""The configuration: the schema's defaults are the settings dataclasses' defaults.

Proves:
- the schema's `edges`, `paper_solver` and `mrcal_fit` blocks list exactly the
  fields of EdgeSettings, PaperSettings and FitSettings, each with the
  dataclass default (same value and type; a list where the field is a tuple);
- config/config.yaml, validated, gives exactly the dataclass defaults (nothing
  it restates differs from them);
- a misspelt or mistyped setting is a LinecalError naming the config block, in
  the schema's validation and in `config.settings`; mrcal_fit systematic_pan_estimate
  takes auto, true or false and nothing else (not "true", not 1).
"""

import copy
import dataclasses
from pathlib import Path

import pytest
import yaml

from linecal import LinecalError, config, edges, linefit, paper

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = {
    "edges": edges.EdgeSettings,
    "paper_solver": paper.PaperSettings,
    "mrcal_fit": linefit.FitSettings,
}


def schema_block(key):
    schema = yaml.safe_load(config.schema_path("config").read_text())
    return schema["properties"][key]


@pytest.mark.parametrize("key", BLOCKS)
def test_schema_defaults_are_the_dataclass_defaults(key):
    block = schema_block(key)
    assert block["additionalProperties"] is False, f"{key}: a typo must be an error"
    fields = {f.name: f.default for f in dataclasses.fields(BLOCKS[key])}
    listed = block["properties"]
    assert set(listed) == set(fields), f"{key}: schema and {BLOCKS[key].__name__} differ"
    for name, default in fields.items():
        given = listed[name]["default"]
        if isinstance(default, tuple):
            given = tuple(given)
        assert given == default and type(given) is type(default), (key, name, given, default)
        assert listed[name].get("description"), f"{key}.{name} has no description"


def test_the_config_file_gives_the_defaults(workflow_config):
    for key, cls in BLOCKS.items():
        assert config.settings(cls, workflow_config[key], key) == cls(), key


def test_bad_settings_are_a_linecal_error(tmp_path, workflow_config):
    with pytest.raises(LinecalError, match="bad edges settings") as e:
        config.settings(edges.EdgeSettings, {"window_half_pixels": 8}, "edges")
    assert "edges" in e.value.fix
    with pytest.raises(LinecalError, match="bad mrcal_fit settings"):
        config.settings(linefit.FitSettings, {"lensmodel": "LENSMODEL_PINHOLE"}, "mrcal_fit")
    with pytest.raises(LinecalError, match="unknown paper_solver setting"):
        config.settings(paper.PaperSettings, {"max_round": 3}, "paper_solver")
    bad = tmp_path / "config.yaml"
    bad.write_text(yaml.safe_dump({"edges": {"window_half_pixels": 8}}))
    with pytest.raises(LinecalError, match="window_half_pixels") as e:
        config.load_config(bad)
    assert e.value.path == str(bad)


@pytest.mark.parametrize("value", ["auto", True, False])
def test_systematic_pan_estimate_takes_auto_true_or_false(tmp_path, value):
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"mrcal_fit": {"systematic_pan_estimate": value}}))
    cfg = config.load_config(path)
    fs = config.settings(linefit.FitSettings, cfg["mrcal_fit"], "mrcal_fit")
    assert fs.systematic_pan_estimate == value and type(fs.systematic_pan_estimate) is type(value)


@pytest.mark.parametrize("junk", ["yes", "true", 1, None])
def test_systematic_pan_estimate_refuses_anything_else(tmp_path, junk):
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump({"mrcal_fit": {"systematic_pan_estimate": junk}}))
    with pytest.raises(LinecalError, match="systematic_pan_estimate") as e:
        config.load_config(path)
    assert e.value.path == str(path) and "auto" in e.value.problem
    with pytest.raises(LinecalError, match="use auto, true or false") as e:
        config.settings(linefit.FitSettings, {"systematic_pan_estimate": junk}, "mrcal_fit")
    assert "mrcal_fit" in e.value.fix


def test_selected_sessions():
    sessions = ["lab/12mm/s01", "lab/12mm/s02", "synthetic/06mm/s01", "synthetic/16mm/s01"]
    assert config.selected_sessions(sessions, None) == sessions
    assert config.selected_sessions(sessions, "lab/*") == sessions[:2]
    assert config.selected_sessions(sessions, ["*/s01", "lab/12mm/s02"]) == sessions
    with pytest.raises(LinecalError, match="config sessions: lab/8mm/\\* matches none"):
        config.selected_sessions(sessions, ["lab/*", "lab/8mm/*"])


def test_the_tests_run_blas_as_the_jobs_do():
    """tests/conftest.py sets the job environment (linecal.jobenv) before numpy's import."""
    import os

    from linecal.config import BLAS_ONE_THREAD

    assert {k: os.environ.get(k) for k in BLAS_ONE_THREAD} == BLAS_ONE_THREAD


def test_compile_package_writes_the_bytecode_a_job_loads(tmp_path, monkeypatch):
    """The jobs' bytecode (linecal.jobenv.compile_package): written with
    PYTHONDONTWRITEBYTECODE set, rewritten after an edit, left alone when current, and
    what a new process imports (no compile from source)."""
    import importlib.util
    import os
    import subprocess
    import sys
    from pathlib import Path

    from linecal import jobenv

    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    mod = pkg / "sub" / "mod.py"
    mod.write_text("VALUE = 1\n")
    pyc = Path(importlib.util.cache_from_source(str(mod)))
    assert jobenv.compile_package(pkg) == 3 and pyc.is_file()
    assert jobenv.compile_package(pkg) == 0
    mod.write_text("VALUE = 22\n")  # another size: stale whatever the clock says
    assert jobenv.compile_package(pkg) == 1
    (pkg / "broken.py").write_text("def (:\n")  # left to its import's SyntaxError
    assert jobenv.compile_package(pkg) == 0
    unwritable = pkg / "ro.py"  # its .pyc's path a folder: no .pyc can be written there
    unwritable.write_text("X = 1\n")
    Path(importlib.util.cache_from_source(str(unwritable))).mkdir()
    assert jobenv.compile_package(pkg) == 0  # left to its import, no error
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(tmp_path)}
    code = "import pkg.sub.mod as m; print(m.VALUE)"
    cmd = [sys.executable, "-v", "-c", code]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert out.stdout.split()[0] == "22"
    assert f"matches {mod}" in out.stderr  # loaded from its .pyc, not compiled from source


def test_mrcal_is_imported_without_setuptools_and_distutils_stays_importable():
    """Rule session's job imports mrcal (linecal.calibration) with `distutils` hidden
    (linecal.jobenv.distutils_hidden): numpysane takes packaging's version class and
    setuptools' shim loads no setuptools; after it the process imports distutils as
    before. In a new process: what it imports is its own."""
    import subprocess
    import sys

    code = """
import sys
import linecal.calibration, numpysane
print(sorted({m.split(".")[0] for m in sys.modules} & {"setuptools", "distutils"}))
print(numpysane.StrictVersion.__module__)
import distutils.version
print(distutils.version.__name__)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:3] == ["[]", "packaging.version", "distutils.version"]


VALID_CASES = {
    "the config file": None,
    "empty": {},
    "nested defaults": {"simulation": {"lenses": ["06mm"]}},
}
BAD_CASES = {
    "a typo in a block": {"edges": {"window_half_pixels": 8}},
    "a bad enum": {"mrcal_fit": {"systematic_pan_estimate": "yes"}},
    "an unknown key": {"simulat": True},
    "a wrong type": {"simulate": "maybe", "sessions": 5},
    "a block not a mapping": {"edges": 5},
}


@pytest.mark.parametrize("case", [*VALID_CASES, *BAD_CASES])
def test_validate_is_snakemakes(case):
    """linecal.config.validate fills and refuses as snakemake.utils.validate does, on the
    same schema: the same defaults filled in, the same error for a bad config."""
    from snakemake.utils import validate as snakemake_validate

    given = {**VALID_CASES, **BAD_CASES}[case]
    if given is None:  # the config file as read, its defaults not filled in
        given = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    outcome = {}
    for name in ("linecal", "snakemake"):
        cfg = copy.deepcopy(given)
        try:
            if name == "linecal":
                config.validate(cfg)
            else:
                snakemake_validate(cfg, str(config.CONFIG_SCHEMA))
            outcome[name] = ("valid", cfg)
        except Exception as e:  # the errors are what is compared
            outcome[name] = (type(e).__name__, str(e))
    assert outcome["linecal"] == outcome["snakemake"]
    kind, value = outcome["linecal"]
    if case in BAD_CASES:
        assert kind == "WorkflowError" and "Error validating config file" in value, value
    else:  # the defaults were filled in
        assert kind == "valid" and value["mrcal_fit"]["lensmodel"] == "LENSMODEL_OPENCV4"
