"""Shared fixtures: the workflow config and small synthetic sessions.

`make test` runs pytest on two workers (pytest-xdist, `-n 2 --dist loadgroup`): the
tests of a module that share a module-scoped fixture go to one worker (the fixture
built once, `pytest_collection_modifyitems` below), the others one by one; the small
workflow run is built once for both workers (`small_workflow`). A plain `pytest` (or
`-n 0`, `-p no:xdist`) runs them all in one process.
"""

from __future__ import annotations

import contextlib
import copy
import fcntl
import logging
import shutil
import subprocess
import sys
import tempfile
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


def pytest_collection_modifyitems(config, items):
    """Under `--dist loadgroup`: every test that uses a module-scoped fixture is in its
    module's xdist group, so that the module's set-up is built on one worker, once; of
    the other tests, those that run the workflow (on a copy of the shared small run, or
    on Slurm) are handed out first, so that the short ones fill both workers' ends."""
    # a worker's `dist` is "no", its `loadgroup` set (xdist.remote.setup_config)
    if not config.getoption("loadgroup", default=False):
        return
    grouped = set()
    for item in items:
        fixtures = getattr(item, "_fixtureinfo", None)
        defs = fixtures.name2fixturedefs.values() if fixtures else ()
        if any(d[-1].scope == "module" for d in defs):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
            grouped.add(item)

    def runs_the_workflow(item) -> bool:
        return "small_workflow" in item.fixturenames or bool(item.get_closest_marker("slurm"))

    # stable: a group's tests keep their order (xdist sends the groups first anyway)
    items.sort(key=lambda item: not (item in grouped or runs_the_workflow(item)))


@contextlib.contextmanager
def exclusive(lock: Path):
    """Held by one process at a time (an flock on `lock`, made if missing)."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@contextlib.contextmanager
def apt_lock():
    """One apt-get at a time among the tests (and the test runs) of this machine: two
    tests that install packages on two workers would otherwise fail on dpkg's lock."""
    with exclusive(Path(tempfile.gettempdir()) / "linecal-tests-apt.lock"):
        yield


def run_shared_dir(tmp_path_factory, config) -> Path:
    """A folder of this test run shared by its xdist workers (their basetemps' parent),
    or the basetemp of a run in one process."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if hasattr(config, "workerinput") else base


@pytest.fixture(scope="session")
def small_workflow(tmp_path_factory, request):
    """One run of the small configuration from scratch, shared by the end-to-end tests
    (which read it, or copy it with `copy_workflow` to change it): its folder and the
    console of that first run. Built by the first worker that asks for it, under a lock
    the other waits on; a failed build is redone (and fails again) by the next."""
    top = run_shared_dir(tmp_path_factory, request.config)
    work, console_file = top / "small_workflow", top / "small_workflow.console"
    with exclusive(top / "small_workflow.lock"):
        if not console_file.is_file():
            shutil.rmtree(work, ignore_errors=True)  # a failed build's
            work.mkdir()
            (work / "small.yaml").write_text(yaml.safe_dump(SMALL_WORKFLOW))
            r = subprocess.run(workflow_cmd(work), capture_output=True, text=True, check=False)
            console = r.stdout + r.stderr
            if r.returncode != 0:
                raise AssertionError(f"snakemake exit {r.returncode}:\n{console[-6000:]}")
            part = console_file.with_name(f".{console_file.name}.part")
            part.write_text(console)
            part.replace(console_file)  # whole, or not there
    return work, console_file.read_text()


def copy_workflow(src: Path, dest: Path) -> Path:
    """A run's folder (data, results, Snakemake's metadata) copied: reruns start from a
    calibrated state without recomputing it."""
    shutil.copytree(src, dest, symlinks=True)
    shutil.rmtree(dest / ".snakemake" / "locks", ignore_errors=True)
    return dest
