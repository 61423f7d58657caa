"""The workflow end to end, through Snakemake, on a small configuration.

Two lenses (6 and 16 mm) x two synthetic sessions x three stripes:
- every per-session result and every table of the data contract appears, with
  the columns and keys docs/session-format.md names;
- the paper's solver recovers the generating fx and u0 (6 mm: fx within 1 px,
  u0 within 0.3 px, the issue's acceptance figures);
- a second run has nothing to do; a session copied to another data root and
  solved there with `simulate=false` gives byte-identical results (determinism,
  and the `--config data_dir=... simulate=false` contract other tools rely on);
- a run killed (SIGKILL) inside a stage and started again gives byte-identical
  results;
- a broken session fails alone, names its file, and leaves no result behind
  (each of its files a failure result that no reader takes for one); the run
  exits non-zero, the tables are built from the others and failed_sessions.csv
  lists it with its problem and fix;
- a calibrated session broken afterwards (truncated captures.png), rerun with
  and without --keep-going, keeps none of its results: its calibration.yaml,
  paper.yaml, mrcal.yaml, camera.cameramodel and figures are failure results
  (the figures say so, no plot), and no table or figure across sessions (their
  provenance lists their inputs) is made from it;
- a run of selected sessions (config `sessions:`) builds those alone, rewrites
  no other session's result, makes no second folder, and its tables describe
  every session under the data root (Tables 2-3 still from the built-in
  session); a run pointing another data root at the same results is refused;
- such a run writes the selected sessions' hand-over files and redraws the drift of
  their lens label from them and the label's other sessions that are current (a
  session out of date left out), no other session's or label's file rewritten;
- one job per stage (config session_jobs: stages) gives byte-identical results and
  tables to one job per session (the default), and a broken session keeps none of
  its results there too.
"""

import csv
import gzip
import json
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from conftest import SMALL_WORKFLOW, copy_workflow, workflow_cmd

SMALL = SMALL_WORKFLOW


def snakemake_cmd(workdir: Path, *args: str) -> list[str]:
    return workflow_cmd(workdir, *args)


def snakemake(workdir: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(snakemake_cmd(workdir, *args), capture_output=True, text=True, check=False)
    if check and r.returncode != 0:
        raise AssertionError(f"snakemake failed:\n{r.stdout[-3000:]}\n{r.stderr[-5000:]}")
    return r


@pytest.fixture
def small_run(small_workflow):
    """The shared small run (conftest.small_workflow): read here, copied to be changed."""
    return small_workflow[0]


def data_lines(path: Path):
    """A result's numbers without its provenance (which names the input paths)."""
    raw = path.read_bytes()
    if path.suffix == ".gz":
        raw = gzip.decompress(raw)
    if path.suffix == ".yaml":
        doc = yaml.safe_load(raw)
        doc.pop("provenance")
        return doc
    return [ln for ln in raw.splitlines() if not ln.startswith(b"#")]


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


TABLE_COLUMNS = {
    "table1": ["lens", "session", "fx_px", "u0_px", "k1", "k2"],
    "table2": ["iteration", "fx_px", "tan_theta0", "u0_px"],
    "table3": ["iteration", "fx_px", "u0_px", "k1", "k2"],
    "table4": ["lens", "fx_rsd_pct", "u0_rsd_pct", "k1_rsd_pct", "k2_rsd_pct"],
    "table5": ["lens", "focal_um", "principal_point_um", "distortion_um"],
}


def test_tables_follow_the_contract(small_run):
    tables = small_run / "results" / "tables"
    assert read_csv(tables / "failed_sessions.csv") == []  # none failed
    cross = read_csv(tables / "crosscheck.csv")
    assert len(cross) == 4 and all(r["verdict"] for r in cross)
    for name, columns in TABLE_COLUMNS.items():
        rows = read_csv(tables / f"{name}.csv")
        assert rows and list(rows[0]) == columns, name
        assert (tables / f"{name}.md").read_text().count("|") > 10
    assert [r["lens"] for r in read_csv(tables / "table4.csv")] == ["6mm", "16mm"]
    # Tables 2-3 default to the first built-in session, named in the title
    assert "session synthetic/06mm/s01" in (tables / "table2.md").read_text().splitlines()[0]
    assert {"cv_worst_sigma", "cv_ok", "recommended"} <= set(cross[0])
    assert {r["recommended"] for r in cross} <= {"mrcal", "paper", "none"}


def test_calibration_yaml_follows_the_contract(small_run):
    for path in sorted((small_run / "results" / "sessions").rglob("calibration.yaml")):
        cal = yaml.safe_load(path.read_text())
        paper = cal["paper"]
        for key in ("fx_px", "u0_px", "k1", "k2", "tan_theta0", "converged", "iterations"):
            assert key in paper, (path, key)
        assert paper["converged"] is True and isinstance(paper["iterations"], int)
        m = cal["mrcal"]
        for key in (
            "lensmodel",
            "fx_px",
            "u0_px",
            "k1",
            "k2",
            "fx_sigma_px",
            "u0_sigma_px",
            "rms_px",
        ):
            assert key in m, (path, key)
        assert m["lensmodel"] == "LENSMODEL_OPENCV4" and m["fx_sigma_px"] > 0
        fitted = yaml.safe_load((path.parent / "mrcal.yaml").read_text())["provenance"]
        assert {i["name"] for i in fitted["inputs"]} == {"session_yaml", "observations"}
        import mrcal

        model = mrcal.cameramodel(str(path.parent / "camera.cameramodel"))
        assert model.imagersize().tolist() == [1436, 1]
        appl = cal["applicability"]
        assert set(appl) >= {"alpha_deg", "beta_deg", "ok"}
        assert appl["alpha_deg"] == 0.0129 and appl["ok"] is True  # 6 and 16 mm are in range
        assert "truth" not in cal  # the solvers never see the truth
        rec = cal["recommended"]
        assert rec["method"] in ("mrcal", "paper") and rec["reason"], rec
        chosen = m if rec["method"] == "mrcal" else paper
        assert rec["fx_px"] == chosen["fx_px"] and rec["u0_sigma_px"] == chosen["u0_sigma_px"]
        assert model.intrinsics()[1][0] == pytest.approx(rec["fx_px"], rel=1e-9)


def test_paper_solver_accuracy_against_truth(small_run):
    rows = read_csv(small_run / "results" / "tables" / "accuracy_vs_truth.csv")
    assert len(rows) == 4
    for r in rows:
        if r["lens"] == "6mm":
            assert abs(float(r["fx_err_px"])) < 1.0, r
            assert abs(float(r["u0_err_px"])) < 0.3, r
        else:  # 16 mm: the narrow field constrains u0 less (measured up to ~5 px)
            assert abs(float(r["fx_err_px"])) < 2.0, r
            assert abs(float(r["u0_err_px"])) < 10.0, r


def test_second_run_has_nothing_to_do(small_run):
    r = snakemake(small_run, "-n")
    assert "Nothing to be done" in r.stdout + r.stderr


def test_the_plain_run_makes_every_figure_handover_and_drift_file_current(small_run):
    """Rule all (the plain run) leaves every session's four figures and hand-over files
    and each lens label's drift (rule drift: every label in one job), each current by
    the audit: its recorded inputs are the results and data it was made from."""
    from linecal import audit
    from linecal.plots import SESSION_FIGURES
    from linecal.tools import handover, verify

    results = small_run / "results"
    sessions = [f"synthetic/{lens}/s{i:02d}" for lens in ("06mm", "16mm") for i in (1, 2)]
    wanted = [
        results / "figures" / "sessions" / s / f"{n}.png" for s in sessions for n in SESSION_FIGURES
    ]
    wanted += [
        results / "sessions" / s / handover.EXPORT_DIR / name
        for s in sessions
        for name in handover.FILES.values()
    ]
    wanted += [
        results / "drift" / label / n
        for label in ("6mm", "16mm")
        for n in verify.DRIFT_FILES.values()
    ]
    findings = {f.path.resolve(): f for f in audit.audit(results, root=small_run)}
    for path in wanted:
        assert path.is_file(), f"{path} not made by the plain run"
        found = findings.get(path.resolve())
        assert found is not None and found.verdict == "ok", (path, found and found.reason)
    for label, lens in (("6mm", "06mm"), ("16mm", "16mm")):  # each label its own sessions
        doc = json.loads((results / "drift" / label / "drift.json").read_text())
        named = [entry["session"] for entry in doc["history"]["sessions"]]
        assert named == [f"synthetic/{lens}/s01", f"synthetic/{lens}/s02"], (label, named)


def test_other_data_root_without_simulation_is_identical(small_run, tmp_path):
    data = tmp_path / "lab"
    shutil.copytree(small_run / "data" / "synthetic" / "06mm" / "s02", data / "bench" / "s02")
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL))
    snakemake(tmp_path, "--config", f"data_dir={data}", "simulate=false")
    for name in ("edges.vnl", "observations.vnl.gz", "paper.yaml", "mrcal.yaml"):
        a = small_run / "results" / "sessions" / "synthetic" / "06mm" / "s02" / name
        b = tmp_path / "results" / "sessions" / "bench" / "s02" / name
        # the same numbers; only the comments naming the source folder differ
        assert data_lines(a) == data_lines(b), name
    t1 = read_csv(tmp_path / "results" / "tables" / "table1.csv")
    assert [(r["lens"], r["session"]) for r in t1] == [("6mm", "s02")] or len(t1) == 1


def test_broken_session_fails_alone_and_leaves_nothing(small_run, tmp_path):
    data = tmp_path / "lab"
    good = data / "bench" / "good"
    bad = data / "bench" / "bad"
    shutil.copytree(small_run / "data" / "synthetic" / "06mm" / "s01", good)
    shutil.copytree(small_run / "data" / "synthetic" / "06mm" / "s02", bad)
    meta = yaml.safe_load((bad / "session.yaml").read_text())
    meta["sensor"]["pixels"] = 2048
    (bad / "session.yaml").write_text(yaml.safe_dump(meta))
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL))
    r = snakemake(
        tmp_path, "--config", f"data_dir={data}", "simulate=false", "--keep-going", check=False
    )
    assert r.returncode != 0
    log = (tmp_path / "results" / "logs" / "extract_edges" / "bench" / "bad.log").read_text()
    assert "captures.png: width is 1436 px but session.yaml says sensor.pixels: 2048" in log
    assert "Fix:" in log
    assert_only_failure_results(tmp_path / "results" / "sessions" / "bench" / "bad")
    assert (tmp_path / "results" / "sessions" / "bench" / "good" / "calibration.yaml").exists()
    # the tables are built from the session that succeeded; the failure is listed with its fix
    t1 = read_csv(tmp_path / "results" / "tables" / "table1.csv")
    assert [r["session"] for r in t1] == ["s01"]
    failed = read_csv(tmp_path / "results" / "tables" / "failed_sessions.csv")
    assert [(r["session_path"], r["stage"]) for r in failed] == [("bench/bad", "extract_edges")]
    assert "sensor.pixels: 2048" in failed[0]["problem"] and failed[0]["fix"]


def test_killed_run_resumes_to_identical_results(small_run, tmp_path):
    """SIGKILL in the middle of a stage, --unlock, rerun: byte-identical to an unbroken run.

    From a copy of the small run with one session's results removed (so that only it,
    and what is made from it, is recomputed): killed inside its edge extraction."""
    work = copy_workflow(small_run, tmp_path / "killed")
    session = "synthetic/06mm/s01"
    shutil.rmtree(work / "results" / "sessions" / session)
    shutil.rmtree(work / "results" / "tables")
    log = work / "results" / "logs" / "extract_edges" / f"{session}.log"
    log.unlink()
    proc = subprocess.Popen(
        snakemake_cmd(work),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    try:
        while not log.exists():  # its edge job has started
            assert proc.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(1.0)  # well inside extract_edges (it takes seconds)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (work / "results" / "tables" / "table1.csv").exists()
    snakemake(work, "--unlock")
    snakemake(work, "--rerun-incomplete")
    assert_same_results(work, small_run)


def assert_same_results(work: Path, reference: Path) -> None:
    """The sessions' and tables' result files of two runs: the same files, byte for byte."""
    for sub in ("sessions", "tables"):
        ours = sorted(
            p.relative_to(work) for p in (work / "results" / sub).rglob("*") if p.is_file()
        )
        theirs = sorted(
            p.relative_to(reference)
            for p in (reference / "results" / sub).rglob("*")
            if p.is_file()
        )
        assert ours == theirs
        for rel in ours:
            assert (work / rel).read_bytes() == (reference / rel).read_bytes(), rel


def copy_run(small_run, tmp_path) -> Path:
    """The small run's folder (data, results, Snakemake's metadata) copied: reruns start
    from a calibrated state without recomputing it."""
    return copy_workflow(small_run, tmp_path / "run")


def made_from(path: Path) -> list[str]:
    """The input paths a table's or figure's provenance sidecar lists."""
    side = yaml.safe_load(Path(f"{path}.provenance.yaml").read_text())
    return [i["path"] for i in side["inputs"]]


BROKEN = "synthetic/06mm/s02"


def assert_only_failure_results(folder: Path, stage: str = "extract_edges") -> None:
    """A failed session's results folder: every result a failure result naming the stage
    that failed (linecal.workflow.failure.read; its reader refuses it), none other."""
    from linecal.tools import handover
    from linecal.workflow import failure, stages

    def failures(where: Path) -> dict:
        return {
            p.name: failure.read(p)
            for p in where.iterdir()
            if p.is_file() and not p.name.endswith(".provenance.yaml")
        }

    found = failures(folder)
    assert sorted(found) == sorted(stages.result_files().values()), sorted(found)
    exported = failures(folder / handover.EXPORT_DIR)  # the hand-over files carry it too
    assert sorted(exported) == sorted(handover.FILES.values()), sorted(exported)
    found |= {f"handover/{k}": v for k, v in exported.items()}
    assert all(f is not None and f.stage == stage for f in found.values()), found


def assert_nothing_of_broken(work: Path):
    res = work / "results"
    assert_only_failure_results(res / "sessions" / BROKEN)
    pngs = sorted((res / "figures" / "sessions" / BROKEN).glob("*.png"))
    assert len(pngs) == 4, pngs  # each says the session failed: no plot
    for png in pngs:
        side = yaml.safe_load(Path(f"{png}.provenance.yaml").read_text())
        assert side["failed"]["stage"] == "extract_edges", png
    tables = res / "tables"
    assert ("6mm", "s02") not in [
        (r["lens"], r["session"]) for r in read_csv(tables / "table1.csv")
    ]
    for name in ("crosscheck", "accuracy_vs_truth"):
        assert BROKEN not in [r["path"] for r in read_csv(tables / f"{name}.csv")], name
    failed = read_csv(tables / "failed_sessions.csv")
    assert [(r["session_path"], r["stage"]) for r in failed] == [(BROKEN, "extract_edges")]
    assert "Left out: 6mm: one session only" in (tables / "table4.md").read_text()
    made = [*tables.glob("*.csv"), *tables.glob("*.md"), *(res / "figures").glob("*.png")]
    assert len(made) >= 17
    for path in made:  # every table and figure across sessions, from its provenance
        assert not [p for p in made_from(path) if f"/{BROKEN}/" in p], path


def test_a_broken_calibrated_session_keeps_no_result(small_run, tmp_path):
    work = copy_run(small_run, tmp_path)
    captures = work / "data" / BROKEN / "captures.png"
    assert (work / "results" / "sessions" / BROKEN / "calibration.yaml").exists()
    captures.write_bytes(captures.read_bytes()[: captures.stat().st_size // 2])
    r = snakemake(work, check=False)
    assert r.returncode != 0
    assert "tables and figures describe the 3 of 4 sessions" in r.stdout + r.stderr
    assert_nothing_of_broken(work)
    r = snakemake(work, "--keep-going", check=False)
    assert r.returncode != 0
    assert_nothing_of_broken(work)


def test_selected_sessions_run_alone(small_run, tmp_path):
    work = copy_run(small_run, tmp_path)
    lab = work / "data" / "lab" / "6mm-bench" / "s01"
    shutil.copytree(work / "data" / "synthetic" / "06mm" / "s01", lab)
    (lab / "truth.yaml").unlink()
    meta = yaml.safe_load((lab / "session.yaml").read_text())
    (lab / "session.yaml").write_text(yaml.safe_dump({**meta, "lens": "6mm-bench"}))
    others = {
        p: p.stat().st_mtime_ns
        for p in (work / "results").rglob("*")
        if p.is_file() and "/sessions/" in str(p)
    }
    r = snakemake(work, "--config", "sessions=lab/*")
    assert (
        work / "results" / "sessions" / "lab" / "6mm-bench" / "s01" / "calibration.yaml"
    ).exists()
    assert (
        work / "results" / "sessions" / "lab" / "6mm-bench" / "s01" / "certificate.html"
    ).is_file()
    # the session figures are drawn for `make report` / the target figures, not by a run
    assert not (work / "results" / "figures" / "sessions" / "lab").exists()
    assert {p: p.stat().st_mtime_ns for p in others} == others  # no other session rewritten
    assert sorted(p.name for p in (work / "results" / "sessions").iterdir()) == ["lab", "synthetic"]
    assert "describe the 5 of 5 sessions" in r.stdout + r.stderr
    tables = work / "results" / "tables"
    t1 = [(row["lens"], row["session"]) for row in read_csv(tables / "table1.csv")]
    assert ("6mm-bench", "s01") in t1 and len(t1) == 5
    assert len(read_csv(tables / "crosscheck.csv")) == 5
    assert read_csv(tables / "failed_sessions.csv") == []
    # adding a session of one's own does not move Tables 2-3 (lab/ sorts first)
    assert "session synthetic/06mm/s01" in (tables / "table2.md").read_text().splitlines()[0]
    # the same results folder for another data root: refused, with the way to do it
    r = snakemake(work, "-n", "--config", "data_dir=data/lab", "simulate=false", check=False)
    out = r.stdout + r.stderr
    assert r.returncode != 0 and "sessions=lab/*" in out and "holds the results" in out, out[-2000:]


def test_selected_sessions_get_their_handover_and_their_labels_drift(small_run, tmp_path):
    work = copy_run(small_run, tmp_path)
    res = work / "results"
    lab = work / "data" / "lab" / "6mm-again" / "s01"  # another session of label 6mm
    shutil.copytree(work / "data" / "synthetic" / "06mm" / "s02", lab)
    (lab / "truth.yaml").unlink()
    meta = yaml.safe_load((lab / "session.yaml").read_text())
    assert meta["lens"] == "6mm"
    again = {**meta, "session": "s07", "captured": "2026-03-01"}  # its own name and date
    (lab / "session.yaml").write_text(yaml.safe_dump(again))
    before = {p: p.stat().st_mtime_ns for p in res.rglob("*") if p.is_file()}
    snakemake(work, "--config", "sessions=lab/*")
    handover = res / "sessions" / "lab" / "6mm-again" / "s01" / "handover"
    assert sorted(p.name for p in handover.glob("*") if ".provenance" not in p.name) == sorted(
        ["pixel_to_angle.vnl", "resample_lut.vnl", "opencv.yaml", "covariance.json"]
    )
    table = [ln.split() for ln in (handover / "pixel_to_angle.vnl").read_text().splitlines()]
    rows = [r for r in table if r and not r[0].startswith("#")]
    assert len(rows) == int(meta["sensor"]["pixels"])
    drift = res / "drift" / "6mm" / "drift.json"
    history = json.loads(drift.read_text())["history"]["sessions"]
    assert [h["session"] for h in history] == [
        "synthetic/06mm/s01",
        "synthetic/06mm/s02",
        "lab/6mm-again/s01",
    ]  # by captured date; the same data as s02: the same fx
    assert history[2]["fx_px"] == pytest.approx(history[1]["fx_px"], abs=1e-9)
    assert "/lab/6mm-again/s01/" in " ".join(made_from(drift))
    rewritten = [p for p, t in before.items() if p.stat().st_mtime_ns != t]
    kept = [res / "sessions", res / "mounts", *(d for d in (res / "drift").iterdir())]
    kept.remove(res / "drift" / "6mm")  # no other session's or label's file rewritten
    assert not [p for p in rewritten if any(p.is_relative_to(k) for k in kept)], rewritten
    # another session of the label out of date (its data edited): left out, drift redrawn
    yml = work / "data" / "synthetic" / "06mm" / "s01" / "session.yaml"
    yml.write_text(yml.read_text() + "# edited\n")
    snakemake(work, "--config", "sessions=lab/*")
    history = json.loads(drift.read_text())["history"]["sessions"]
    assert [h["session"] for h in history] == ["synthetic/06mm/s02", "lab/6mm-again/s01"]


def test_one_job_per_stage_gives_the_same_results_and_failures(small_run, tmp_path):
    """config session_jobs: stages (rules extract_edges ... certificate) on the small run's
    data gives byte-identical session results and tables to the default (one job per
    session), and a broken session keeps none of its results there too."""
    work = tmp_path / "stages"
    work.mkdir()
    shutil.copytree(small_run / "data", work / "data")
    shutil.copy(small_run / "small.yaml", work / "small.yaml")
    r = snakemake(work, "--config", "session_jobs=stages")
    plan = next(ln for ln in (r.stdout + r.stderr).splitlines() if "jobs to run" in ln)
    assert "extract_edges" in plan and not re.search(r"\d+ session\b", plan), plan
    assert (work / "results" / "logs" / "fit_mrcal" / "synthetic" / "16mm" / "s02.log").is_file()
    assert_same_results(work, small_run)
    captures = work / "data" / BROKEN / "captures.png"
    captures.write_bytes(captures.read_bytes()[: captures.stat().st_size // 2])
    r = snakemake(work, "--config", "session_jobs=stages", "--keep-going", check=False)
    assert r.returncode != 0
    assert_nothing_of_broken(work)


def test_a_session_run_again_leaves_no_figure_of_its_old_results(small_run, tmp_path):
    """The session figures (`snakemake figures`) of a session whose job runs again are
    removed with the results they were drawn from; the others stay, and the audit
    finds nothing stale."""
    work = copy_run(small_run, tmp_path)
    snakemake(work, "figures")
    figures = work / "results" / "figures" / "sessions" / "synthetic"
    assert len(list(figures.rglob("*.png"))) == 4 * 4
    snakemake(work, "--force", f"results/sessions/{BROKEN}/calibration.yaml")  # its job again
    assert not (figures / "06mm" / "s02").exists()
    assert len(list((figures / "16mm").rglob("*.png"))) == 2 * 4
    assert (
        "removed the older figures"
        in (work / "results" / "logs" / "session" / f"{BROKEN}.log").read_text()
    )
    audit = Path(workflow_cmd(work)[0]).parent / "linecal-audit"
    r = subprocess.run(
        [audit, "results", "--report", "a.md", "--table", "a.csv", "--data-dir", "data"],
        cwd=work,
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
