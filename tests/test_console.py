"""linecal's console (src/snakemake_logger_plugin_linecal), fed the records Snakemake 9 logs.

- the plan is one line, the progress one line per tenth of the run on a pipe
  (rewritten in place on a terminal), with the count and an estimate;
- a failed job is reported once: its session, stage and the `error:` line of
  its log (file, problem, fix); the RuleException / CalledProcessError and
  "Exiting because a job execution failed" echoes of the same failure are left
  out, a workflow error of another kind is not;
- Snakemake's chatter ("Select jobs to execute...", job blocks, shell commands)
  is left out, "Nothing to be done" is not; the closing line comes once;
- Snakemake finds the plugin by its name (`--logger linecal`).

The whole-run figures (lines and bytes of a first run) are measured in
tests/test_report.py on a real run.
"""

import io
import logging
import types

import pytest
from snakemake_interface_logger_plugins.common import LogEvent

import snakemake_logger_plugin_linecal as console


def settings(**kw):
    base = dict(
        verbose=False,
        dryrun=False,
        quiet=set(),
        debug_dag=False,
        printshellcmds=False,
        show_failed_logs=True,
        nocolor=True,
        stdout=False,
    )
    return types.SimpleNamespace(**{**base, **kw})


class Tty(io.StringIO):
    def isatty(self):
        return True


def handler(stream=None, **kw):
    h = console.LogHandler(settings(**kw), None)
    h.stream = stream if stream is not None else io.StringIO()
    h.tty = h.stream.isatty()
    return h


def record(msg=None, level=logging.INFO, **extra):
    r = logging.LogRecord("snakemake", level, __file__, 1, msg, None, None)
    r.__dict__.update(extra)
    return r


def job_error(jobid, rule, log):
    return record(
        f"Error in rule {rule}, jobid: {jobid}",
        logging.ERROR,
        event=LogEvent.JOB_ERROR,
        jobid=jobid,
        rule_name=rule,
        log=[str(log)],
    )


def run_info(total=10):
    return record(
        "Job stats: ...",
        event=LogEvent.RUN_INFO,
        stats={"extract_edges": total - 1, "all": 1, "total": total},
    )


def test_plan_progress_and_closing_line_on_a_pipe():
    h = handler()
    h.emit(run_info(10))
    for done in range(1, 11):
        h.emit(record(event=LogEvent.PROGRESS, done=done, total=10))
    h.close()
    h.close()  # Snakemake closes it, logging.shutdown again: the closing line comes once
    lines = h.stream.getvalue().splitlines()
    assert lines[0] == "linecal: 10 jobs to run (9 extract_edges)"
    progress = [line for line in lines if " steps (" in line and not line.startswith("linecal")]
    assert len(progress) == 9 and progress[0].startswith("1 of 10 steps (10%) done, ")
    assert all("left" in line for line in progress)
    assert lines[-1].startswith("linecal: 10 of 10 steps (100%) done in ")
    assert len(lines) == 11


def test_progress_rewrites_one_line_on_a_terminal():
    h = handler(Tty())
    h.emit(run_info(200))
    for done in range(1, 201):
        h.emit(record(event=LogEvent.PROGRESS, done=done, total=200))
    h.close()
    out = h.stream.getvalue()
    assert out.count("\n") == 2  # the plan and the closing line
    assert out.count("\r\033[K") == 200  # each update rewrites the progress line


def test_a_failed_job_is_reported_once_with_its_error_line(tmp_path):
    log = tmp_path / "s01.log"
    log.write_text(
        "2026-12-16 04:50:14,792 linecal: error: data/lab/s01/captures.png: truncated PNG "
        "('IDAT' chunk needs 8237 bytes, file has 5000). Fix: copy the file again\n"
    )
    h = handler()
    h.emit(run_info(4))
    h.emit(
        record(
            " Rule: extract_edges, Jobid: 4",
            event=LogEvent.JOB_INFO,
            jobid=4,
            rule_name="extract_edges",
            wildcards={"session": "lab/s01"},
        )
    )
    h.emit(record("Shell command: None", event=LogEvent.SHELLCMD, shellcmd=None))
    h.emit(
        record(
            'RuleException:\nCalledProcessError in file "rules/edges.smk", line 22:\n'
            "Command 'python x.py' returned non-zero exit status 1.",
            logging.ERROR,
            event=LogEvent.ERROR,
            exception="RuleException",
        )
    )
    h.emit(job_error(4, "extract_edges", log))
    h.emit(
        record(
            "Exiting because a job execution failed. Look above for error messages", logging.ERROR
        )
    )
    h.emit(
        record(
            "At least one job did not complete successfully.",
            logging.ERROR,
            event=LogEvent.ERROR,
            exception="WorkflowError",
        )
    )
    h.close()
    out = h.stream.getvalue()
    assert out.count("truncated PNG") == 1
    assert "FAILED extract_edges lab/s01: error: data/lab/s01/captures.png: truncated PNG" in out
    assert f"(log: {log})" in out
    for noise in (
        "RuleException",
        "CalledProcessError",
        "Exiting because",
        "Shell command",
        "did not complete",
    ):
        assert noise not in out, noise
    assert out.splitlines()[-1].startswith(
        "linecal: 1 of 4 jobs failed: extract_edges lab/s01; 0 of 4 steps (0%) done in "
    )


def test_a_failed_session_job_is_reported_by_the_stage_that_failed(tmp_path):
    """Rule session: one log per stage (logs/<stage>/<session>.log); the error is named by
    the stage whose log holds it, with that log alone."""
    logs = {
        stage: tmp_path / "logs" / stage / "lab" / "s01.log"
        for stage in ("session", "extract_edges", "solve_paper")
    }
    for path in logs.values():
        path.parent.mkdir(parents=True)
    logs["session"].write_text("2026-12-16 04:50:14,792 linecal: extract_edges failed, see it\n")
    logs["extract_edges"].write_text(
        "2026-12-16 04:50:14,792 linecal: error: data/lab/s01/captures.png: truncated PNG. "
        "Fix: copy the file again\n"
    )  # solve_paper never ran: no log
    h = handler()
    h.emit(run_info(4))
    h.emit(
        record(
            " Rule: session, Jobid: 4",
            event=LogEvent.JOB_INFO,
            jobid=4,
            rule_name="session",
            wildcards={"session": "lab/s01"},
        )
    )
    error = job_error(4, "session", logs["session"])
    error.log = [str(p) for p in logs.values()]
    h.emit(error)
    h.close()
    out = h.stream.getvalue()
    assert out.count("truncated PNG") == 1
    assert (
        "FAILED extract_edges lab/s01: error: data/lab/s01/captures.png: truncated PNG. "
        f"Fix: copy the file again (log: {logs['extract_edges']})"
    ) in out
    assert "failed: extract_edges lab/s01;" in out.splitlines()[-1]


def test_other_errors_and_useful_messages_pass_chatter_does_not():
    h = handler()
    for chatter in (
        "Building DAG of jobs...",
        "Select jobs to execute...",
        "Execute 2 jobs...",
        "Using shell: /usr/bin/bash",
        "Provided cores: 2",
        "Complete log(s): /x.log",
        "Elapsed time: 0:00:03",
    ):
        h.emit(record(chatter))
    h.emit(record("Nothing to be done (all requested files are present and up to date)."))
    h.emit(
        record(
            "MissingInputException in rule tables:\nMissing input files: x.yaml",
            logging.ERROR,
            event=LogEvent.ERROR,
            exception="MissingInputException",
        )
    )
    h.emit(
        record(
            'RuleException:\nNameError in file "rules/x.smk", line 3: name "y"',
            logging.ERROR,
            event=LogEvent.ERROR,
            exception="RuleException",
        )
    )
    out = h.stream.getvalue()
    assert out.splitlines() == [
        "Nothing to be done (all requested files are present and up to date).",
        "MissingInputException in rule tables:",
        "Missing input files: x.yaml",
        "RuleException:",
        'NameError in file "rules/x.smk", line 3: name "y"',
    ]


def test_a_failed_job_without_an_error_line_shows_its_logs_last_line(tmp_path):
    log = tmp_path / "audit.log"
    log.write_text("2026-12-16 05:00:00,000 linecal.audit: 36 of 64 results ok (report: a.md)\n")
    h = handler()
    h.emit(job_error(1, "audit", log))
    assert f"FAILED audit: 36 of 64 results ok (report: a.md) (log: {log})" in h.stream.getvalue()


def test_verbose_gives_snakemakes_own_console_back():
    h = handler(verbose=True)
    h.emit(record("Select jobs to execute..."))
    assert "Select jobs to execute..." in h.stream.getvalue()


def test_snakemake_finds_the_plugin_by_name():
    registry = pytest.importorskip("snakemake_interface_logger_plugins.registry")
    plugin = registry.LoggerPluginRegistry().get_plugin("linecal")
    assert plugin.log_handler is console.LogHandler


def test_a_dry_run_shows_its_job_table_once():
    h = handler(dryrun=True)
    h.emit(run_info(10))
    h.emit(record("Select jobs to execute..."))
    h.emit(run_info(10))  # Snakemake logs the table again at the end of a dry run
    h.close()
    assert h.stream.getvalue() == "Job stats: ...\n"


def test_a_report_run_counts_files_without_metadata_in_one_line():
    h = handler()
    for name in ("a.csv", "b.md", "c.yaml"):
        h.emit(
            record(
                f"Missing metadata for file results/{name}. Maybe metadata was deleted "
                "or it was created using an older version of Snakemake. This is a non "
                "critical warning.",
                logging.WARNING,
            )
        )
    h.emit(record("Report created."))
    h.close()
    lines = h.stream.getvalue().splitlines()
    assert lines[0] == "Report created."
    assert lines[1].startswith("linecal: 3 files have no Snakemake metadata") and len(lines) == 2


def test_a_stage_that_wrote_its_failure_as_its_result_is_reported_once(tmp_path):
    """A job that succeeds with an `error:` line in its log (a stage's failure written as
    its results, linecal.workflow.failure) is shown as a failed job would be; a job
    whose log holds none is not."""
    logs = {n: tmp_path / n / "lab/s01.log" for n in ("extract_edges", "solve_paper")}
    for log in logs.values():
        log.parent.mkdir(parents=True)
        log.write_text("2026-12-16 04:50:14,792 linecal.workflow.steps: 12 edges\n")
    logs["extract_edges"].write_text(
        "2026-12-16 04:50:14,792 linecal: error: data/lab/s01/captures.png: truncated PNG. "
        "Fix: copy the file again\n"
    )
    h = handler()
    h.emit(run_info(4))
    for jobid, wildcards in ((4, {"session": "lab/s01"}), (5, {"session": "lab/s02"})):
        h.emit(
            record(
                f" Rule: session, Jobid: {jobid}",
                event=LogEvent.JOB_INFO,
                jobid=jobid,
                rule_name="session",
                wildcards=wildcards,
                log=[str(p) for p in logs.values()] if jobid == 4 else [],
            )
        )
        h.emit(record(f"Finished jobid: {jobid}", event=LogEvent.JOB_FINISHED, job_id=jobid))
    h.emit(record(event=LogEvent.PROGRESS, done=4, total=4))
    h.close()
    lines = h.stream.getvalue().splitlines()
    failed = [line for line in lines if line.startswith("FAILED")]
    assert failed == [
        "FAILED extract_edges lab/s01: error: data/lab/s01/captures.png: truncated PNG. "
        f"Fix: copy the file again (log: {logs['extract_edges'].as_posix()})"
    ]
    assert lines[-1].startswith("linecal: 1 of 4 jobs failed: extract_edges lab/s01; ")
