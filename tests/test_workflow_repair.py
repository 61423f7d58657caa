"""The workflow repairs what changed behind its back, and bad folders and sessions stop
only themselves (issue 23: an edited result cannot reach a table).

From copies of the small run (conftest.small_workflow):
- an edited calibration.yaml (fx_px changed): the next plan reruns its session,
  the run gives results and tables byte-identical to the unbroken run (the
  tables never built from the edited file);
- a deleted and a truncated result (observations.vnl.gz, paper.yaml): the same;
- a run killed (SIGKILL) while its tables job runs, started again: the same;
- a run of selected sessions (config `sessions`) killed while it writes its tables,
  started again: tables byte-identical to the same run uninterrupted (issue 23
  item 4);
- `mount: 5` and a list as `mount` in one session.yaml: that session fails with
  its file, problem and fix, the other sessions are calibrated and tabled;
- a captures.png linked to a file outside the data root: that session fails with
  its file, problem and fix (as linecal-check refuses it), the other is calibrated;
- results_dir inside data_dir, either one a filesystem root, a simulation folder
  '..': refused at once, naming the setting and the fix; two work folders on one
  results folder: the second run is refused while the first holds it.
"""

import os
import shutil
import signal
import subprocess
import time

import yaml
from conftest import SMALL_WORKFLOW, copy_workflow, workflow_cmd
from test_workflow import assert_same_results, read_csv, snakemake

from linecal.workflow import failure, folders

SESSION = "synthetic/06mm/s01"
OTHER = "synthetic/16mm/s02"


def results_of(work, session=SESSION):
    return work / "results" / "sessions" / session


def test_an_edited_result_is_repaired_and_kept_out_of_the_tables(small_workflow, tmp_path):
    small_run = small_workflow[0]
    work = copy_workflow(small_run, tmp_path / "run")
    cal = results_of(work) / "calibration.yaml"
    text = cal.read_text()
    assert "fx_px: 1653" in text
    cal.write_text(text.replace("fx_px: 1653", "fx_px: 1853", 1))
    plan = snakemake(work, "-n")
    out = plan.stdout + plan.stderr
    assert "calibration.yaml: its content no longer matches" in out, out[-3000:]
    assert "session" in out and "tables" in out
    snakemake(work)
    assert_same_results(work, small_run)
    assert "Nothing to be done" in (lambda r: r.stdout + r.stderr)(snakemake(work, "-n"))


def test_a_deleted_and_a_truncated_result_are_repaired(small_workflow, tmp_path):
    small_run = small_workflow[0]
    work = copy_workflow(small_run, tmp_path / "run")
    (results_of(work) / "observations.vnl.gz").unlink()
    paper = results_of(work, OTHER) / "paper.yaml"
    paper.write_bytes(paper.read_bytes()[: paper.stat().st_size // 2])
    snakemake(work)
    assert_same_results(work, small_run)


def test_a_kill_in_the_tables_phase_resumes(small_workflow, tmp_path):
    small_run = small_workflow[0]
    work = copy_workflow(small_run, tmp_path / "run")
    shutil.rmtree(work / "results" / "tables")
    log = work / "results" / "logs" / "tables.log"
    log.unlink()
    kill_when(start_run(work), log)  # once the tables job has started
    snakemake(work, "--unlock")
    snakemake(work)
    assert_same_results(work, small_run)


def start_run(work, *args: str) -> subprocess.Popen:
    """The workflow on `work` started in its own process group (to be killed whole)."""
    return subprocess.Popen(
        workflow_cmd(work, *args),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def kill_when(proc, started, seconds=0.3, timeout=180):
    """SIGKILL the run `proc` (its process group) `seconds` after the file `started`
    appears (its job has begun); asserts it was still running."""
    deadline = time.monotonic() + timeout
    try:
        while not started.exists():
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        time.sleep(seconds)
        assert proc.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_a_kill_in_the_tables_of_selected_sessions_resumes(small_workflow, tmp_path):
    small_run = small_workflow[0]
    selected = ("--config", "sessions=lab/*")
    runs = {}
    for name in ("reference", "killed"):
        runs[name] = copy_workflow(small_run, tmp_path / name)
        lab = runs[name] / "data" / "lab" / "bench" / "s01"
        shutil.copytree(runs[name] / "data" / SESSION, lab)
        (lab / "truth.yaml").unlink()
        meta = yaml.safe_load((lab / "session.yaml").read_text())
        (lab / "session.yaml").write_text(yaml.safe_dump({**meta, "lens": "6mm-bench"}))
    snakemake(runs["reference"], *selected)
    work = runs["killed"]
    kill_when(start_run(work, *selected), work / "results" / "logs" / "tables_of_selected.log")
    snakemake(work, "--unlock")
    snakemake(work, *selected)
    assert_same_results(work, runs["reference"])
    t1 = read_csv(work / "results" / "tables" / "table1.csv")
    assert len(t1) == 5, t1
    assert not list((work / "results" / "tables").glob(".*"))  # no writer's temporary left


def test_a_bad_mount_block_fails_its_session_alone(small_workflow, tmp_path):
    small_run = small_workflow[0]
    data = tmp_path / "lab"
    for name, mount in (("good", None), ("five", 5), ("listed", ["m1", "m2"])):
        shutil.copytree(small_run / "data" / SESSION, data / "bench" / name)
        if mount is not None:
            path = data / "bench" / name / "session.yaml"
            meta = yaml.safe_load(path.read_text())
            path.write_text(yaml.safe_dump({**meta, "mount": mount}))
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL_WORKFLOW))
    r = snakemake(
        tmp_path, "--config", f"data_dir={data}", "simulate=false", "--keep-going", check=False
    )
    assert r.returncode != 0
    assert (tmp_path / "results" / "sessions" / "bench" / "good" / "calibration.yaml").exists()
    failed = read_csv(tmp_path / "results" / "tables" / "failed_sessions.csv")
    assert [r["session_path"] for r in failed] == ["bench/five", "bench/listed"]
    for row in failed:
        assert row["file"].endswith("session.yaml") and "mount" in row["problem"], row
        assert row["fix"]
    assert len(read_csv(tmp_path / "results" / "tables" / "table1.csv")) == 1
    crosscheck = read_csv(tmp_path / "results" / "tables" / "crosscheck.csv")
    assert [row["path"] for row in crosscheck] == ["bench/good"]


def test_a_captures_link_out_of_the_data_root_fails_its_session_alone(small_workflow, tmp_path):
    small_run = small_workflow[0]
    data, outside = tmp_path / "lab", tmp_path / "elsewhere"
    for name in ("good", "linked"):
        shutil.copytree(small_run / "data" / SESSION, data / "bench" / name)
    outside.mkdir()
    linked = data / "bench" / "linked" / "captures.png"
    linked.rename(outside / "captures.png")
    os.symlink(outside / "captures.png", linked)
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL_WORKFLOW))
    r = snakemake(
        tmp_path, "--config", f"data_dir={data}", "simulate=false", "--keep-going", check=False
    )
    assert r.returncode != 0
    results = tmp_path / "results" / "sessions" / "bench"
    assert (results / "good" / "calibration.yaml").exists()
    assert failure.read(results / "linked" / "edges.vnl").stage == "extract_edges"  # no result
    failed = read_csv(tmp_path / "results" / "tables" / "failed_sessions.csv")
    assert [(f["session_path"], f["stage"]) for f in failed] == [("bench/linked", "extract_edges")]
    assert failed[0]["file"].endswith("bench/linked/captures.png"), failed[0]
    assert "outside the data root" in failed[0]["problem"] and failed[0]["fix"], failed[0]
    assert len(read_csv(tmp_path / "results" / "tables" / "table1.csv")) == 1


def test_folders_that_would_mix_data_and_results_are_refused(small_workflow, tmp_path):
    work = small_workflow[0]
    cases = {
        "results_dir=data": "inside each other",
        "results_dir=data/synthetic": "inside each other",
        "data_dir=results/sessions": "inside each other",
        "results_dir=/": "filesystem root",
        "simulation={folder: ..}": "simulation.folder '..'",
    }
    for setting, problem in cases.items():
        r = snakemake(work, "-n", "--config", setting, check=False)
        out = r.stdout + r.stderr
        assert r.returncode != 0 and problem in out and "Fix:" in out, (setting, out[-1500:])


def test_a_config_key_given_twice_is_refused(small_workflow, tmp_path):
    """Snakemake's own reader would take the last of two `simulate:` keys; the run stops."""
    work = small_workflow[0]
    (tmp_path / "twice.yaml").write_text("simulate: true\nsimulate: false\n")
    r = snakemake(work, "-n", "--configfile", str(tmp_path / "twice.yaml"), check=False)
    out = r.stdout + r.stderr
    assert r.returncode != 0 and "twice.yaml" in out and "simulate" in out, out[-1500:]
    assert "Fix:" in out, out[-1500:]


def test_one_run_at_a_time_per_results_folder(small_workflow, tmp_path):
    """Two work folders, one absolute results folder: the second run stops before any job."""
    shared = tmp_path / "shared-results"
    fd = folders.lock_results(shared)  # the first run, holding the folder
    try:
        work = tmp_path / "second"
        work.mkdir()
        (work / "small.yaml").write_text(yaml.safe_dump(SMALL_WORKFLOW))
        r = snakemake(work, "--config", f"results_dir={shared}", check=False)
        out = r.stdout + r.stderr
        assert r.returncode != 0 and "another run" in out and "Fix:" in out, out[-2000:]
        assert not (work / "data").exists()  # no simulate job ran
        assert not (shared / "sessions").exists()
    finally:
        os.close(fd)


def test_a_kill_in_the_figures_phase_resumes(small_workflow, tmp_path):
    """SIGKILL inside a lens folder's figure job, --unlock, rerun: the figures (and their
    sidecars) byte-identical to the unbroken run's."""
    small_run = small_workflow[0]
    work = copy_workflow(small_run, tmp_path / "run")
    folder = "synthetic/06mm"
    shutil.rmtree(work / "results" / "figures" / "sessions" / folder)
    log = work / "results" / "logs" / "session_figures" / f"{folder}.log"
    log.unlink()
    kill_when(start_run(work), log, seconds=1.0)
    snakemake(work, "--unlock")
    snakemake(work)
    figures = [p.relative_to(small_run) for p in (small_run / "results" / "figures").rglob("*")]
    assert figures and sorted(figures) == sorted(
        p.relative_to(work) for p in (work / "results" / "figures").rglob("*")
    )
    for rel in (f for f in figures if (small_run / f).is_file()):
        assert (work / rel).read_bytes() == (small_run / rel).read_bytes(), rel
