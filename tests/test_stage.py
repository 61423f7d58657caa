"""The stage runner of the rule adapters (linecal.workflow.stage.run_rule).

Proves, with a stand-in for Snakemake's `snakemake` object:
- the work's log lines and its LinecalError (file, problem, fix) go to the
  rule's log file, and the exit status is 0, the work's own status, or 1;
- a stage's LinecalError goes to its `on_failure` (its failure written as its
  results) and the job's status is 0; a crash is raised;
- rule session's emptying of the figure folder (`remove_stale`) keeps other
  jobs' temporaries;
- rule session's job runs every stage in order, a failed stage's error to its
  `on_failure` and the stages after it still run; a status that is not 0 (a
  full disk) stops it.
"""

import logging
from types import SimpleNamespace

import pytest

from linecal import LinecalError
from linecal.workflow import stage


class Params(SimpleNamespace):
    def get(self, key, default=None):  # as Snakemake's Params
        return getattr(self, key, default)


def job(tmp_path, rule="extract_edges", session="lens/s01"):
    return SimpleNamespace(
        rule=rule,
        log=[str(tmp_path / "logs" / rule / f"{session}.log")],
        params=Params(),
    )


def run(sm, func, on_failure=None) -> int:
    with pytest.raises(SystemExit) as e:
        stage.run_rule(sm, func, on_failure)
    return e.value.code


def test_success_logs_and_exits_0(tmp_path, linecal_log):
    sm = job(tmp_path)

    def work():
        logging.getLogger("linecal.workflow.steps").info("found %d edges", 42)

    assert run(sm, work) == 0
    assert "linecal.workflow.steps: found 42 edges" in open(sm.log[0]).read()
    assert run(sm, lambda: 3) == 3  # the work's own status
    assert run(sm, lambda: ["a", "list"]) == 0  # a result that is not a status


def test_a_stage_failure_goes_to_on_failure_and_exits_0(tmp_path, linecal_log):
    sm = job(tmp_path)

    def bad():
        raise LinecalError("data/lens/s01/captures.png", "width is 1400 px", "re-export it")

    assert run(sm, bad) == 1  # a rule without on_failure: the job fails
    written = []
    assert run(sm, bad, written.append) == 0
    text = open(sm.log[0]).read()
    assert "error: data/lens/s01/captures.png: width is 1400 px. Fix: re-export it" in text
    assert [(e.path, e.problem, e.fix) for e in written] == [
        ("data/lens/s01/captures.png", "width is 1400 px", "re-export it")
    ]

    def crash():
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):  # a bug is no failure result: the job fails
        stage.guard(crash, "fit_mrcal", written.append)
    assert len(written) == 1


def test_guard_without_a_logger_prints_one_line(capsys):
    def bad():
        raise LinecalError(None, "no sessions", "add one")

    assert stage.guard(bad, "linecal-x") == 1
    assert capsys.readouterr().err == "linecal-x: error: no sessions. Fix: add one\n"


def test_the_figure_folder_is_emptied_but_for_temporaries(tmp_path):
    figs = tmp_path / "figures" / "lens/s01"
    (figs / "sub").mkdir(parents=True)
    for n in ("sweep.png", "sweep.png.provenance.yaml", "sub/residuals.png", ".x.png.tmp"):
        (figs / n).write_text(n)
    removed = stage.remove_stale([figs, tmp_path / "absent"])
    assert sorted(p.name for p in removed) == [
        "residuals.png",
        "sweep.png",
        "sweep.png.provenance.yaml",
    ]
    assert [p.name for p in figs.iterdir()] == [".x.png.tmp"]


def test_a_session_job_runs_every_stage_and_stops_only_on_a_status(tmp_path, linecal_log):
    """linecal.workflow.chain.run_stages (rule session's job): each stage logs to its own
    log and writes its timing; a failed stage's error goes to its on_failure and the
    stages after it run (they write that failure as theirs); a status that is not 0 (a
    full disk) stops the job and no later stage runs or keeps a log from before."""
    from linecal.workflow import chain

    res = tmp_path / "results" / "sessions" / "lens/s01"
    res.mkdir(parents=True)
    names = ("a", "b", "c")
    logs = {n: tmp_path / "logs" / n / "lens/s01.log" for n in names}
    timings = {n: tmp_path / "benchmarks" / n / "lens/s01.tsv" for n in names}
    ran = []

    def write(n):
        ran.append(n)
        logging.getLogger("linecal.workflow.steps").info("stage %s writes", n)
        (res / f"{n}.out").write_text(n)

    work = {n: (lambda n=n: write(n)) for n in names}
    session_log = tmp_path / "logs" / "session" / "lens/s01.log"
    assert chain.run_stages(work, logs, timings=timings, session_log=session_log) == 0
    assert ran == ["a", "b", "c"]
    assert "stage b writes" in logs["b"].read_text()
    assert all(t.read_text().startswith("s\th:m:s\tmax_rss\tcpu_time\n") for t in timings.values())
    assert "c done in" in session_log.read_text()

    def bad():
        raise LinecalError("data/lens/s01/captures.png", "truncated PNG", "copy it again")

    ran.clear()
    written = {}
    on_failure = {n: (lambda e, n=n: written.setdefault(n, e.problem)) for n in names}
    assert chain.run_stages({**work, "b": bad}, logs, on_failure, timings, session_log) == 0
    assert ran == ["a", "c"] and written == {"b": "truncated PNG"}
    assert "error: data/lens/s01/captures.png: truncated PNG" in logs["b"].read_text()
    text = session_log.read_text()
    assert "b failed" in text and "b done" not in text and "c done in" in text
    assert "error:" not in text  # the error line is in b's log alone

    for t in timings.values():
        t.unlink()
    ran.clear()
    assert chain.run_stages({**work, "b": lambda: 1}, logs, on_failure, timings, session_log) == 1
    assert ran == ["a"]  # c never ran ...
    assert not logs["c"].exists()  # ... and keeps no log of the run before
    assert timings["a"].exists() and not timings["b"].exists() and not timings["c"].exists()
    assert "b stopped the job" in session_log.read_text()


def test_a_rule_job_collects_less_often_exits_frozen_and_keeps_its_log(tmp_path):
    """run_rule's process collects garbage less often (stage.GC_THRESHOLD) and ends
    without the collector's teardown (stage.freeze_at_exit: gc.freeze runs before the
    exit handlers registered earlier, once however often it is asked for), with the
    work's status and every log line written."""
    import subprocess
    import sys

    log = tmp_path / "logs" / "fit_mrcal" / "s01.log"
    code = f"""
import atexit, gc, logging
from types import SimpleNamespace
from linecal.workflow import stage
atexit.register(lambda: print(gc.get_freeze_count() - before))
stage.freeze_at_exit()  # asked twice: one freeze
sm = SimpleNamespace(rule="fit_mrcal", log=[{str(log)!r}])
def work():
    for i in range(3):
        logging.getLogger("linecal.workflow.steps").info("line %d", i)
    print(gc.get_threshold() == stage.GC_THRESHOLD)
    return 3
before = gc.get_freeze_count()
stage.run_rule(sm, work)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 3, out.stderr
    threshold, frozen = out.stdout.split()
    assert threshold == "True"  # the job's collector settings, while it works
    assert int(frozen) > 1000  # the objects alive at the exit, frozen before it
    assert [line.split(": ", 1)[1] for line in log.read_text().splitlines()] == [
        "line 0",
        "line 1",
        "line 2",
    ]


def test_a_rule_with_a_timing_output_gets_its_jobs_whole_cost(tmp_path):
    """run_rule writes a rule's output `timing` (stage.TIMING_OUTPUT) when the work
    succeeds: the job's wall seconds and CPU seconds since its process started (the
    start-up before the work included) and its peak memory, in the columns of
    Snakemake's benchmark files; a failed work writes none."""
    import csv
    import subprocess
    import sys

    timing = tmp_path / "benchmarks" / "rules" / "tables.tsv"
    code = f"""
import time
from types import SimpleNamespace
from linecal.workflow import stage
t0 = time.process_time()
while time.process_time() - t0 < 0.3:  # CPU before the work: the job's start-up
    pass
blob = bytearray(200 << 20)  # 200 MB touched: the peak
sm = SimpleNamespace(rule="tables", log=[], output={{"csv": "t.csv", "timing": {str(timing)!r}}})
def work():
    t1 = time.process_time()
    while time.process_time() - t1 < 0.3:
        pass
    return int(sys.argv[1])
import sys
stage.run_rule(sm, work)
"""
    failed = subprocess.run([sys.executable, "-c", code, "1"], capture_output=True, text=True)
    assert failed.returncode == 1, failed.stderr
    assert not timing.exists()
    done = subprocess.run([sys.executable, "-c", code, "0"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    (row,) = list(csv.DictReader(timing.open(), delimiter="\t"))
    assert tuple(row) == stage.TIMING_COLUMNS
    assert float(row["cpu_time"]) >= 0.6  # both busy loops, the one before the work too
    assert float(row["s"]) >= float(row["cpu_time"]) - 0.05  # one thread: wall >= CPU
    assert float(row["max_rss"]) >= 200  # MB: the 200 MB block
