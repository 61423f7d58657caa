"""The workflow on a real (one-node) Slurm cluster gives the local results.

ci/slurm-up.sh installs and starts munged, slurmctld and slurmd on this machine
(root and apt-get needed; otherwise it exits 3 and this test is skipped, with
the reason); the small configuration (one synthetic 6 mm session, three
stripes) then runs once through `--profile profiles/slurm`
(snakemake-executor-plugin-slurm) and once locally (`--profile
profiles/default`), each in its own directory. Checked:

- the jobs really went through Slurm: every job id the executor reports is seen
  by `squeue` during the run and is started and completed (exit 0) in
  slurmctld's log, and the per-session work (rule session) is among them;
- every file under results/sessions, results/tables and the simulated data/ is
  byte-identical between the two runs (results/logs is not compared);
- both wall times are printed (`pytest -s`) and recorded as properties.

ci/slurm-down.sh stops the cluster afterwards, unless it was already up before
the test (then whoever started it stops it). Deselect with `-m "not slurm"`.
"""

from __future__ import annotations

import difflib
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from conftest import apt_lock

pytestmark = pytest.mark.slurm

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
UP = ROOT / "ci" / "slurm-up.sh"
DOWN = ROOT / "ci" / "slurm-down.sh"
STATE = Path(os.environ.get("LINECAL_SLURM_DIR", "/tmp/linecal-slurm"))
SMALL = {"simulation": {"sessions_per_lens": 1, "lenses": ["06mm"], "board": {"stripes": 3}}}
COMPARED = ("results/sessions", "results/tables", "data")
SKIP_CODE = 3  # ci/slurm-up.sh: not root / no apt-get
RUN_TIMEOUT = 240  # s; a hung status query (sacct without slurmdbd) must not hang CI


@pytest.fixture(scope="module")
def slurm_cluster():
    with apt_lock():  # it may apt-get install Slurm, while another test installs chromium
        up = subprocess.run(["bash", str(UP)], capture_output=True, text=True, timeout=600)
    if up.returncode == SKIP_CODE:
        pytest.skip(f"no Slurm test cluster: {up.stderr.strip()}")
    already_up = up.returncode == 0 and "already up" in up.stderr
    try:
        if up.returncode != 0:
            pytest.fail(f"ci/slurm-up.sh failed ({up.returncode}):\n{up.stdout}\n{up.stderr}")
        yield STATE
    finally:
        if not already_up:
            down = subprocess.run(["bash", str(DOWN)], capture_output=True, text=True, timeout=120)
            print(down.stderr, end="")
            assert down.returncode == 0, f"ci/slurm-down.sh failed:\n{down.stdout}\n{down.stderr}"


def run_workflow(workdir: Path, profile: str) -> tuple[subprocess.CompletedProcess, float]:
    (workdir / "small.yaml").write_text(yaml.safe_dump(SMALL))
    cmd = [
        str(SNAKEMAKE),
        "--profile", str(ROOT / "profiles" / profile),
        "--snakefile", str(ROOT / "Snakefile"),
        "--directory", str(workdir),
        "--configfile", str(ROOT / "config" / "config.yaml"), str(workdir / "small.yaml"),
    ]  # fmt: skip
    start = time.monotonic()
    try:
        r = subprocess.run(
            cmd, cwd=workdir, capture_output=True, text=True, timeout=RUN_TIMEOUT, check=False
        )
    except subprocess.TimeoutExpired as e:  # partial output, as bytes
        out, err = (
            x.decode(errors="replace") if isinstance(x, bytes) else x or ""
            for x in (e.stdout, e.stderr)
        )
        pytest.fail(
            f"snakemake --profile {profile} hung (> {RUN_TIMEOUT} s):\n{out[-3000:]}\n{err[-6000:]}"
        )
    wall = time.monotonic() - start
    if r.returncode != 0:
        pytest.fail(
            f"snakemake --profile {profile} failed:\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}"
        )
    return r, wall


class QueueWatcher(threading.Thread):
    """Polls squeue once a second; keeps every (job id, name, state, comment) seen."""

    def __init__(self):
        super().__init__(daemon=True)
        self.seen: dict[str, tuple[str, str, str]] = {}
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            r = subprocess.run(
                ["squeue", "--noheader", "--states=all", "--format=%i|%j|%T|%k"],
                capture_output=True, text=True, check=False,
            )  # fmt: skip
            for line in r.stdout.splitlines():
                parts = line.strip().split("|")
                if len(parts) == 4:
                    self.seen[parts[0]] = (parts[1], parts[2], parts[3])
            self.stop.wait(1.0)


def result_files(workdir: Path) -> dict[str, bytes]:
    files = {}
    for top in COMPARED:
        for p in sorted((workdir / top).rglob("*")):
            if p.is_file():
                files[str(p.relative_to(workdir))] = p.read_bytes()
    return files


def describe_difference(name: str, a: bytes, b: bytes) -> str:
    try:
        lines = difflib.unified_diff(
            a.decode().splitlines(), b.decode().splitlines(), "local/" + name, "slurm/" + name,
            lineterm="", n=1,
        )  # fmt: skip
        return "\n".join(list(lines)[:30])
    except UnicodeDecodeError:
        return f"{name}: binary files differ ({len(a)} vs {len(b)} bytes)"


def test_slurm_run_matches_local_run(slurm_cluster, tmp_path, record_property):
    ctld_log = slurm_cluster / "slurmctld.log"
    log_offset = ctld_log.stat().st_size if ctld_log.exists() else 0

    local_dir = tmp_path / "local"
    slurm_dir = tmp_path / "slurm"
    local_dir.mkdir()
    slurm_dir.mkdir()

    _, local_wall = run_workflow(local_dir, "default")

    watcher = QueueWatcher()
    watcher.start()
    try:
        slurm_run, slurm_wall = run_workflow(slurm_dir, "slurm")
    finally:
        watcher.stop.set()
        watcher.join(timeout=10)

    print(
        f"\nwall time, two-session run: Slurm {slurm_wall:.1f} s, local {local_wall:.1f} s"
        f" (ratio {slurm_wall / local_wall:.1f})"
    )
    record_property("slurm_wall_s", round(slurm_wall, 1))
    record_property("local_wall_s", round(local_wall, 1))

    # --- the jobs went through Slurm ------------------------------------------------
    output = slurm_run.stdout + slurm_run.stderr
    submitted = dict(
        re.findall(r"has been submitted with SLURM jobid (\d+) \(log: \S*/rule_(\w+?)/", output)
    )
    assert submitted, f"no job was submitted to Slurm:\n{output[-3000:]}"
    rules = set(submitted.values())
    # the per-session work: rule session (config session_jobs: one, the default)
    assert "session" in rules, f"the session jobs ran outside Slurm (submitted: {rules})"
    print(f"Slurm jobs: {len(submitted)}, rules {sorted(rules)}")
    record_property("slurm_jobs", len(submitted))

    run_id = re.search(r"SLURM run ID: (\S+)", output).group(1)
    for job_id, rule in submitted.items():
        assert job_id in watcher.seen, f"squeue never listed Slurm job {job_id} ({rule})"
        name, _, comment = watcher.seen[job_id]
        assert name == run_id and comment.startswith(f"rule_{rule}"), watcher.seen[job_id]

    ctld = ctld_log.read_text(errors="replace")[log_offset:]
    started = set(re.findall(r"(?:Started|Allocate) JobId=(\d+)", ctld))
    completed = set(re.findall(r"_job_complete: JobId=(\d+) WEXITSTATUS 0", ctld))
    for job_id, rule in submitted.items():
        assert job_id in started, f"slurmctld never started job {job_id} ({rule})"
        assert job_id in completed, f"slurmctld has no successful end of job {job_id} ({rule})"

    # --- same results, byte for byte -------------------------------------------------
    local = result_files(local_dir)
    slurm = result_files(slurm_dir)
    assert any(name.startswith("results/sessions/") for name in local), sorted(local)
    assert any(name.startswith("results/tables/") for name in local), sorted(local)
    assert sorted(slurm) == sorted(local), (
        f"only local: {sorted(set(local) - set(slurm))}; "
        f"only Slurm: {sorted(set(slurm) - set(local))}"
    )
    differing = [name for name in local if local[name] != slurm[name]]
    assert not differing, "results differ between the local and the Slurm run:\n" + "\n".join(
        describe_difference(name, local[name], slurm[name]) for name in differing
    )
    print(f"{len(local)} result files identical ({', '.join(COMPARED)})")
