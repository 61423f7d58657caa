"""A full disk is a message, not a traceback (issue 23 item 8).

Proves, with the write that fails raising the OSError a full disk raises (ENOSPC):
- inside a stage (`stage.guard`, as every rule's and rule session's stages run):
  one `error:` line naming the file, the problem and the fix, status 1 (the job
  fails, not written as a failure result); failure results the disk refuses
  too are one more such line, status 1; an OSError of another kind is not hidden;
- in the job that writes the tables after a run of selected sessions
  (`partial.write_selected`): one error naming the file and the fix, no record.
"""

import errno
import logging
from pathlib import Path

import pytest

from linecal import LinecalError, tables
from linecal.workflow import partial, stage


def disk_full(path="results/sessions/lab/a/observations.vnl.gz"):
    def write():
        raise OSError(errno.ENOSPC, "No space left on device", path)

    return write


def test_a_stage_on_a_full_disk_reports_one_line(tmp_path, capsys, linecal_log):
    log = tmp_path / "extract_edges.log"
    stage.start("extract_edges", log)
    written = []
    assert stage.guard(disk_full(), "extract_edges", written.append) == 1
    text = log.read_text()
    assert "error: results/sessions/lab/a/observations.vnl.gz: no space left" in text
    assert "Fix: free space on the device" in text and "Traceback" not in text
    assert written == []  # no failure result: Snakemake removes the job's outputs


def test_failure_results_the_full_disk_refuses_are_one_line(tmp_path, linecal_log):
    stage.start("fit_mrcal", tmp_path / "fit_mrcal.log")

    def bad():
        raise LinecalError("data/lab/a/session.yaml", "no lens", "state the lens")

    def refuse(error):
        raise OSError(errno.ENOSPC, "No space left on device", "results/sessions/lab/a/x.yaml")

    assert stage.guard(bad, "fit_mrcal", refuse) == 1
    text = (tmp_path / "fit_mrcal.log").read_text()
    assert "error: data/lab/a/session.yaml: no lens" in text
    assert "error: results/sessions/lab/a/x.yaml: no space left" in text


def test_other_os_errors_are_not_hidden(linecal_log):
    def denied():
        raise PermissionError(errno.EACCES, "Permission denied", "results/x")

    logging.getLogger(stage.LOGGER).handlers.clear()
    with pytest.raises(PermissionError):
        stage.guard(denied, "calibration")


def test_the_tables_of_selected_sessions_on_a_full_disk_say_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(
        tables, "write_workflow_tables", lambda *a, **k: disk_full("results/tables/table1.csv")()
    )
    run = partial.PartialRun(results_dir="results", data_dir="data", sessions=["lab/a"])
    done = Path("results/logs/tables_of_selected.done")
    with pytest.raises(LinecalError, match=r"results/tables/table1\.csv: no space left") as e:
        partial.write_selected(run, done)
    assert "Fix: free space" in str(e.value) and not done.exists()
