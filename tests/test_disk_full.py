"""A full disk is a message, not a traceback (issue 23 item 8).

Proves, with the write that fails raising the OSError a full disk raises (ENOSPC):
- inside a stage (`stage.guard`, as every rule's and rule session's stages run):
  one `error:` line naming the file, the problem and the fix, status 1, the
  session's later results removed; a failure record the disk refuses too is
  skipped, not a second error; an OSError of another kind is not hidden;
- in the hook that writes the tables after a failed run (`partial.write_partial`):
  one line naming the file and the fix;
- a session that neither finished nor failed in a run with --keep-going is not
  told to "use --keep-going".
"""

import errno
import logging
from pathlib import Path

import pytest
import yaml

from linecal import fileio, tables
from linecal.workflow import partial, stage


def disk_full(path="results/sessions/lab/a/observations.vnl.gz"):
    def write():
        raise OSError(errno.ENOSPC, "No space left on device", path)

    return write


def test_a_stage_on_a_full_disk_reports_one_line(tmp_path, capsys, linecal_log):
    log = tmp_path / "extract_edges.log"
    stage.start("extract_edges", log)
    later = tmp_path / "results" / "calibration.yaml"
    later.parent.mkdir(parents=True)
    later.write_text("older\n")
    failure = tmp_path / "failed" / "extract_edges.yaml"
    stale = {"folders": [later.parent], "keep": []}
    assert stage.guard(disk_full(), "extract_edges", failure, stale) == 1
    text = log.read_text()
    assert "error: results/sessions/lab/a/observations.vnl.gz: no space left" in text
    assert "Fix: free space on the device" in text and "Traceback" not in text
    assert not later.exists()
    assert "no space left" in yaml.safe_load(failure.read_text())["problem"]


def test_a_failure_record_the_full_disk_refuses_is_skipped(tmp_path, monkeypatch, linecal_log):
    stage.start("fit_mrcal", tmp_path / "fit_mrcal.log")

    def refuse(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(fileio, "write_yaml_atomic", refuse)
    assert stage.guard(disk_full(), "fit_mrcal", tmp_path / "failed.yaml") == 1
    assert "no space left" in (tmp_path / "fit_mrcal.log").read_text()


def test_other_os_errors_are_not_hidden(linecal_log):
    def denied():
        raise PermissionError(errno.EACCES, "Permission denied", "results/x")

    logging.getLogger(stage.LOGGER).handlers.clear()
    with pytest.raises(PermissionError):
        stage.guard(denied, "calibration")


def test_the_tables_hook_on_a_full_disk_says_so(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(
        tables, "write_workflow_tables", lambda *a, **k: disk_full("results/tables/table1.csv")()
    )
    run = partial.PartialRun(results_dir="results", data_dir="data", sessions=["lab/a"])
    message = partial.write_partial(run)
    assert message.startswith("linecal: the tables and figures across sessions: ")
    assert "results/tables/table1.csv: no space left" in message and "Fix:" in message


def test_not_finished_with_keep_going_is_not_told_to_keep_going(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("results").mkdir()
    for keep_going, reason in ((False, stage.NOT_RUN), (True, stage.NOT_FINISHED)):
        run = partial.PartialRun(
            results_dir="results", data_dir="data", sessions=["lab/a"], keep_going=keep_going
        )
        assert partial.current_sessions(run) == ([], {"lab/a": reason})
    assert "--keep-going" not in stage.NOT_FINISHED
