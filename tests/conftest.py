"""Shared fixtures: the workflow config and small synthetic sessions."""

from __future__ import annotations

import copy
import logging
import shutil
import subprocess
import sys
from pathlib import Path

from linecal import jobenv

# the jobs' environment (BLAS on one thread, linecal.jobenv), set before numpy is first
# imported (importing linecal.config does it): on a busy machine a threaded BLAS call
# waits for busy cores
jobenv.set_job_environment()

import pytest  # noqa: E402 (after the job environment)
import yaml  # noqa: E402

from linecal import config as linecal_config  # noqa: E402
from linecal.workflow import stage  # noqa: E402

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
def written(tmp_path, small_simulation):
    """One small simulated 06mm session written to tmp_path/s01: (its folder, the sim)."""
    from linecal import session, simulate

    spec, seeds = simulate.session_spec(small_simulation, "06mm", 1)
    sim = simulate.simulate_session(spec, seeds)
    session.write_session(tmp_path / "s01", sim.meta, sim.image, sim.turntable, sim.truth)
    return tmp_path / "s01", sim


def recommend_fit_alone(block: dict, meta: dict) -> dict:
    """linecal.recommend's answer (to_dict) for a session whose paper solve gave nothing
    and whose generalised fit is `block` (LineFit.to_dict()), of an 8 mm session `meta`."""
    from linecal.recommend import recommend
    from linecal.record import Calibration

    cal = Calibration(
        path="x/calibration.yaml",
        session_path="sim/08mm",
        lens="08mm",
        session="s01",
        nominal_focal_length_mm=8.0,
        pixels=int(meta["sensor"]["pixels"]),
        pixel_pitch_um=float(meta["sensor"]["pixel_pitch_um"]),
        sensor=meta["sensor"],
        paper={"converged": False, "message": "not run"},
        intrinsics_history=[],
        joint_history=[],
        mrcal=block,
        applicability={},
    )
    return recommend(cal).to_dict()


@pytest.fixture(autouse=True)
def linecal_log():
    """Restores linecal's logger after every test (one that calls a tool's main, or
    stage.start / run_rule, routes it to a stream pytest then closes)."""
    log = logging.getLogger(stage.LOGGER)
    saved = (list(log.handlers), log.propagate, log.level)
    yield log
    for handler in log.handlers:
        if handler not in saved[0]:
            handler.close()
    log.handlers[:], log.propagate, log.level = saved


# The small workflow configuration of the end-to-end tests: 2 sessions each of 6 and
# 16 mm, 3 stripes per session.
SMALL_WORKFLOW = {
    "simulation": {"sessions_per_lens": 2, "lenses": ["06mm", "16mm"], "board": {"stripes": 3}}
}


def workflow_cmd(
    workdir: Path, *args: str, overlay: str = "small.yaml", root: Path = ROOT
) -> list[str]:
    """The workflow's command line on `workdir`: the project's config, then the
    workdir's `overlay` config, 2 cores, then `args` (`root`: the repository's)."""
    return [
        str(Path(sys.executable).parent / "snakemake"),
        "--snakefile", str(root / "Snakefile"),
        "--directory", str(workdir),
        "--configfile", str(root / "config" / "config.yaml"), str(workdir / overlay),
        "--cores", "2",
        *args,
    ]  # fmt: skip


@pytest.fixture(scope="session")
def small_workflow(tmp_path_factory):
    """One run of the small configuration from scratch, shared by the end-to-end tests
    (which read it, or copy it with `copy_workflow` to change it): its folder and the
    console of that first run."""
    work = tmp_path_factory.mktemp("small_workflow")
    (work / "small.yaml").write_text(yaml.safe_dump(SMALL_WORKFLOW))
    r = subprocess.run(workflow_cmd(work), capture_output=True, text=True, check=False)
    console = r.stdout + r.stderr
    if r.returncode != 0:
        raise AssertionError(f"snakemake exit {r.returncode}:\n{console[-6000:]}")
    return work, console


def copy_workflow(src: Path, dest: Path) -> Path:
    """A run's folder (data, results, Snakemake's metadata) copied: reruns start from a
    calibrated state without recomputing it."""
    shutil.copytree(src, dest, symlinks=True)
    shutil.rmtree(dest / ".snakemake" / "locks", ignore_errors=True)
    return dest
