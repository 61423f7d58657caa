"""The stage runner of the rule adapters (linecal.workflow.stage.run_rule).

Proves, with a stand-in for Snakemake's `snakemake` object:
- the work's log lines and its LinecalError (file, problem, fix) go to the
  rule's log file, and the exit status is 0, the work's own status, or 1;
- a failure writes the session's failure record (stage = the rule), a later
  success removes it, and `read_failures` reads the records back, sorted,
  with the sessions neither done nor failed listed as not run (and why);
- a failure (a LinecalError or a crash) removes the session's results made
  after the stage (`params.stale`), keeping what it was made from and other
  jobs' temporaries.
"""

import logging
from types import SimpleNamespace

import pytest
import yaml

from linecal import LinecalError
from linecal.workflow import stage


class Params(SimpleNamespace):
    def get(self, key, default=None):  # as Snakemake's Params
        return getattr(self, key, default)


def job(tmp_path, rule="extract_edges", session="lens/s01"):
    return SimpleNamespace(
        rule=rule,
        log=[str(tmp_path / "logs" / rule / f"{session}.log")],
        params=Params(failure=str(tmp_path / "failed" / session / f"{rule}.yaml")),
    )


def run(sm, func) -> int:
    with pytest.raises(SystemExit) as e:
        stage.run_rule(sm, func)
    return e.value.code


def test_success_logs_and_exits_0(tmp_path, linecal_log):
    sm = job(tmp_path)

    def work():
        logging.getLogger("linecal.workflow.steps").info("found %d edges", 42)

    assert run(sm, work) == 0
    assert "linecal.workflow.steps: found 42 edges" in open(sm.log[0]).read()
    assert run(sm, lambda: 3) == 3  # the work's own status
    assert run(sm, lambda: ["a", "list"]) == 0  # a result that is not a status


def test_failure_is_recorded_and_cleared(tmp_path, linecal_log):
    sm = job(tmp_path)

    def bad():
        raise LinecalError("data/lens/s01/captures.png", "width is 1400 px", "re-export it")

    assert run(sm, bad) == 1
    text = open(sm.log[0]).read()
    assert "error: data/lens/s01/captures.png: width is 1400 px. Fix: re-export it" in text
    record = yaml.safe_load(open(sm.params.failure).read())
    assert record == {
        "stage": "extract_edges",
        "file": "data/lens/s01/captures.png",
        "problem": "width is 1400 px",
        "fix": "re-export it",
    }
    other = job(tmp_path, "fit_mrcal", "lens/s03")
    assert run(other, bad) == 1
    sessions = ["lens/s03", "lens/s01", "lens/s02", "lens/s04"]
    found = stage.read_failures(tmp_path / "failed", sessions)
    assert [(f["session_path"], f["stage"]) for f in found] == [
        ("lens/s01", "extract_edges"),
        ("lens/s03", "fit_mrcal"),
    ]
    found = stage.read_failures(tmp_path / "failed", sessions, done=["lens/s04"])
    assert [(f["session_path"], f["stage"]) for f in found][2:] == [("lens/s02", "not run")]
    assert found[2]["problem"] == stage.NOT_RUN
    assert run(sm, lambda: None) == 0  # the session succeeds on a rerun
    assert not (tmp_path / "failed" / "lens" / "s01" / "extract_edges.yaml").exists()
    assert [f["session_path"] for f in stage.read_failures(tmp_path / "failed", sessions)] == [
        "lens/s03"
    ]


def test_guard_without_a_logger_prints_one_line(capsys):
    def bad():
        raise LinecalError(None, "no sessions", "add one")

    assert stage.guard(bad, "linecal-x") == 1
    assert capsys.readouterr().err == "linecal-x: error: no sessions. Fix: add one\n"


def test_a_failed_stage_removes_the_sessions_later_results(tmp_path, linecal_log):
    """The session's results made after the failed stage go, what it was made from stays,
    and so do other jobs' temporaries; a success removes nothing."""
    res, figs = tmp_path / "results" / "sessions" / "lens/s01", tmp_path / "figures" / "lens/s01"
    names = ["edges.vnl", "paper.yaml", "paper.yaml.provenance.yaml", "calibration.yaml"]
    names += ["camera.cameramodel", "camera.cameramodel.provenance.yaml", ".mrcal.yaml.x.tmp"]
    for folder, files in ((res, names), (figs / "sub", ["sweep.png", "sweep.png.provenance.yaml"])):
        folder.mkdir(parents=True)
        for n in files:
            (folder / n).write_text(n)
    sm = job(tmp_path, "fit_mrcal")
    sm.params.stale = {
        "folders": [str(res), str(figs)],
        "keep": [str(res / "edges.vnl"), str(res / "paper.yaml")],
    }
    assert run(sm, lambda: None) == 0
    assert len(list(res.iterdir())) == len(names)  # a success removes nothing

    def bad():
        raise LinecalError(None, "no observation", "rerun the edge stage")

    assert run(sm, bad) == 1
    left = ["edges.vnl", "paper.yaml", "paper.yaml.provenance.yaml", ".mrcal.yaml.x.tmp"]
    assert sorted(p.name for p in res.iterdir()) == sorted(left)
    assert not figs.exists()  # emptied folders go too
    assert "removed 5 older result(s)" in open(sm.log[0]).read()
    (res / "calibration.yaml").write_text("old")

    def crash():
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):  # a crash is re-raised, after the same cleanup
        stage.guard(crash, "fit_mrcal", stale=sm.params.stale)
    assert not (res / "calibration.yaml").exists()


def test_not_run_sessions_say_why(tmp_path):
    found = stage.read_failures(
        tmp_path / "failed", ["a/s1", "a/s2", "a/s3"], ["a/s1"], {"a/s3": "not selected"}
    )
    assert [(f["session_path"], f["problem"]) for f in found] == [
        ("a/s2", stage.NOT_RUN),
        ("a/s3", "not selected"),
    ]


def test_a_session_job_runs_its_stages_in_order_and_stops_at_the_first_failure(
    tmp_path, linecal_log
):
    """linecal.workflow.chain.run_stages (rule session's job): each stage logs to its own
    log, writes its timing and clears its old failure record; the first that fails
    writes its record, removes the session's later results, and no later stage runs or
    keeps a log from before."""
    from linecal.workflow import chain

    res = tmp_path / "results" / "sessions" / "lens/s01"
    res.mkdir(parents=True)
    names = ("a", "b", "c")
    logs = {n: tmp_path / "logs" / n / "lens/s01.log" for n in names}
    failures = {n: tmp_path / "failed" / "lens/s01" / f"{n}.yaml" for n in names}
    timings = {n: tmp_path / "benchmarks" / n / "lens/s01.tsv" for n in names}
    ran = []

    def write(n):
        ran.append(n)
        logging.getLogger("linecal.workflow.steps").info("stage %s writes", n)
        (res / f"{n}.out").write_text(n)

    work = {n: (lambda n=n: write(n)) for n in names}
    failures["a"].parent.mkdir(parents=True)
    failures["a"].write_text("stage: a\n")  # from an earlier run
    session_log = tmp_path / "logs" / "session" / "lens/s01.log"
    assert chain.run_stages(work, logs, failures, {}, timings, session_log) == 0
    assert ran == ["a", "b", "c"] and not failures["a"].exists()
    assert "stage b writes" in logs["b"].read_text()
    assert all(t.read_text().startswith("s\th:m:s\tmax_rss\tcpu_time\n") for t in timings.values())
    assert "c done in" in session_log.read_text()

    def bad():
        raise LinecalError("data/lens/s01/captures.png", "truncated PNG", "copy it again")

    ran.clear()
    for t in timings.values():
        t.unlink()
    stale = {"b": {"folders": [str(res)], "keep": [str(res / "a.out")]}}
    assert chain.run_stages({**work, "b": bad}, logs, failures, stale, timings, session_log) == 1
    assert ran == ["a"]  # c never ran ...
    assert not logs["c"].exists()  # ... and keeps no log of the run before
    assert sorted(p.name for p in res.iterdir()) == ["a.out"]  # b's and c's results gone
    record = yaml.safe_load(failures["b"].read_text())
    assert record["stage"] == "b" and record["problem"] == "truncated PNG"
    assert "error: data/lens/s01/captures.png: truncated PNG" in logs["b"].read_text()
    assert "error:" not in session_log.read_text()  # the console prints it once, from b's log
    assert timings["a"].exists() and not timings["b"].exists() and not timings["c"].exists()
