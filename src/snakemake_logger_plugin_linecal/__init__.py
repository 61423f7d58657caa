"""linecal's console for Snakemake 9 (`--logger linecal`; profiles/default sets it).

A run fits on a screen: one line naming the jobs to run, one progress line
(rewritten in place on a terminal; on a pipe or in CI, one line per tenth of
the run) with the count done in Snakemake's words ("45 of 112 steps (40%)
done", which tools parse), the time taken and an estimate of the time left,
each failed job once (its session, stage and the `error:` line of its log:
file, problem, fix; also a job that wrote its stage's failure as its
results, linecal.workflow.failure, whose log holds the line), and a closing
line. Snakemake's own job blocks,
shell commands, "Select jobs to execute..." and the RuleException /
CalledProcessError / WorkflowError repetitions of a job failure are left
out; every other message (a workflow error, a warning, a dry run's job
table, `--summary`) is passed on as Snakemake wrote it.

`--verbose` gives Snakemake's own console back (every job, every reason).
"""

from __future__ import annotations

import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from snakemake_interface_logger_plugins.base import LogHandlerBase
from snakemake_interface_logger_plugins.common import LogEvent

# messages of a job failure that the failed job's one line replaces
FAILURE_ECHOES = (
    "Exiting because a job execution failed",
    "Shutting down, this might take some time",
    "At least one job did not complete successfully",
)
# Snakemake's chatter that a user does not act on
CHATTER = re.compile(
    r"^(Building DAG of jobs|Using shell:|Provided (cores|resources)|Rules claiming more threads"
    r"|Conda environments: ignored|Singularity containers: ignored|Select jobs to execute"
    r"|Execute \d+ jobs|Assuming unrestricted shared filesystem|Complete log\(s\):"
    r"|Elapsed time:|Loading script code for rule|Adding .* \(.*\)\.$|Job stats:"
    r"|Downloading and installing remote packages|Using workflow specific profile)"
)
ERROR_LINE = re.compile(r"(?:^|: )(error: .*)$")
LOG_PREFIX = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d+ \S+: ")  # linecal's log lines


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {seconds:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def job_label(rule: str, wildcards: dict | None) -> str:
    """'extract_edges synthetic/06mm/s01': the rule and what it ran on."""
    wildcards = wildcards or {}
    what = (
        wildcards.get("session")
        or wildcards.get("mount")
        or "/".join(str(v) for v in wildcards.values())
    )
    return f"{rule} {what}".strip()


def log_errors(logs) -> list[str]:
    """The `error: ...` lines of a failed job's logs (linecal's file, problem, fix); without
    one, the log's last line."""
    found, last = [], []
    for log in logs or ():
        try:
            lines = Path(log).read_text(errors="replace").splitlines()
        except OSError:
            continue
        found += [m.group(1) for m in map(ERROR_LINE.search, lines) if m]
        last += [LOG_PREFIX.sub("", line.strip()) for line in lines if line.strip()][-1:]
    return found or last


def stage_of(label: str, logs, wildcards: dict | None) -> tuple[str, list]:
    """(label, logs) of a failed job of several stages, each with its own log
    (logs/<stage>/<session>.log: rule session): the stage whose log holds the error
    line, and that log alone; else (label, logs) as they are."""
    logs = list(logs or [])
    session = (wildcards or {}).get("session")
    failed = [log for log in logs if any(map(ERROR_LINE.search, _lines(log)))]
    if len(logs) < 2 or len(failed) != 1 or not session:
        return label, logs
    path = Path(failed[0]).as_posix()
    tail = f"/{session}.log"
    if not path.endswith(tail):
        return label, failed
    return job_label(Path(path[: -len(tail)]).name, wildcards), failed


def _lines(log) -> list[str]:
    try:
        return Path(log).read_text(errors="replace").splitlines()
    except OSError:
        return []


@dataclass
class Progress:
    """Counts and timing of one run; the estimate assumes the jobs left take as long."""

    total: int = 0
    done: int = 0
    started: float = field(default_factory=time.monotonic)
    failed: list = field(default_factory=list)

    def steps(self) -> str:
        """Snakemake's own words ('45 of 112 steps (40%) done'): tools that parse them work."""
        pct = 100 * self.done // self.total if self.total else 100
        return f"{self.done} of {self.total} steps ({pct}%) done"

    def elapsed(self, now: float | None = None) -> float:
        return (time.monotonic() if now is None else now) - self.started

    def line(self, now: float | None = None) -> str:
        elapsed = self.elapsed(now)
        text = f"{self.steps()}, {_duration(elapsed)}"
        if 0 < self.done < self.total:
            text += f", about {_duration(elapsed / self.done * (self.total - self.done))} left"
        if self.failed:
            text += f", {len(self.failed)} failed"
        return text


class LogHandler(LogHandlerBase):
    def __post_init__(self) -> None:
        self.stream = sys.stdout if getattr(self.common_settings, "stdout", False) else sys.stderr
        self.tty = self.stream.isatty()
        self.progress = Progress()
        self.jobs: dict = {}  # jobid -> label
        self.wildcards: dict = {}  # jobid -> its wildcards
        self.logs: dict = {}  # jobid -> its log files
        self.shown_decile = -1
        self.line_open = False  # a progress line waits to be rewritten (terminal)
        self.fallback = None
        self.closed = False
        self.dry_run_table = None
        self.missing_metadata = 0  # files Snakemake has no record of (a report run)
        if not self.common_settings.verbose:
            # the jobs (local ones inherit it) print warnings only; their errors and
            # progress stay in their logs, and each error is printed here once
            os.environ["LINECAL_QUIET_STAGES"] = "1"
        if self.common_settings.verbose:
            from snakemake.logging import DefaultFilter, DefaultFormatter

            s = self.common_settings
            self.fallback = (
                DefaultFilter(s.quiet, s.debug_dag, s.verbose, s.dryrun, s.printshellcmds),
                DefaultFormatter(s.quiet, s.show_failed_logs),
            )

    @property
    def writes_to_stream(self) -> bool:
        return True

    @property
    def writes_to_file(self) -> bool:
        return False

    @property
    def has_filter(self) -> bool:
        return True

    @property
    def has_formatter(self) -> bool:
        return True

    @property
    def needs_rulegraph(self) -> bool:
        return False

    def write(self, text: str) -> None:
        if self.line_open:
            self.stream.write("\r\033[K")
            self.line_open = False
        self.stream.write(text.rstrip("\n") + "\n")
        self.stream.flush()

    def show_progress(self) -> None:
        p = self.progress
        if self.tty:
            self.stream.write(("\r\033[K" if self.line_open else "") + p.line())
            self.stream.flush()
            self.line_open = True
            return
        decile = 10 * p.done // p.total if p.total else 10
        if decile != self.shown_decile and p.done < p.total:  # the closing line says 100 %
            self.shown_decile = decile
            self.write(p.line())

    def emit(self, record) -> None:
        try:
            if self.fallback is not None:
                if self.fallback[0].filter(record):
                    self.write(self.fallback[1].format(record))
                return
            self.route(record)
        except Exception:  # a console must never stop the run
            self.handleError(record)

    def route(self, record) -> None:
        event = getattr(record, "event", None)
        if event == LogEvent.RUN_INFO:
            self.run_info(getattr(record, "stats", {}) or {}, record.getMessage())
        elif event == LogEvent.JOB_INFO:
            self.jobs[record.jobid] = job_label(record.rule_name, record.wildcards)
            self.wildcards[record.jobid] = dict(record.wildcards or {})
            self.logs[record.jobid] = list(getattr(record, "log", None) or [])
        elif event == LogEvent.JOB_FINISHED:
            self.job_finished(record)
        elif event == LogEvent.PROGRESS:
            self.progress.done, self.progress.total = record.done, record.total
            self.show_progress()
        elif event in (LogEvent.JOB_ERROR, LogEvent.GROUP_ERROR):
            self.job_error(record)
        elif event == LogEvent.ERROR:
            if not self.is_job_command_failure(record):
                self.message(record)
        elif event is None:
            self.message(record)

    @staticmethod
    def is_job_command_failure(record) -> bool:
        """A job's script or shell command exited non-zero: its JOB_ERROR says it better."""
        text = record.getMessage()
        return getattr(record, "exception", "") == "RuleException" and (
            "CalledProcessError" in text and "non-zero exit status" in text
        )

    def run_info(self, stats: dict, text: str) -> None:
        if self.common_settings.dryrun:
            if text != self.dry_run_table:  # a dry run logs it twice
                self.dry_run_table = text
                self.write(text)
            return
        total = int(stats.get("total", 0))
        self.progress = Progress(total=total)
        rules = ", ".join(f"{n} {r}" for r, n in stats.items() if r not in ("total", "all"))
        self.write(f"linecal: {total} jobs to run ({rules})")

    def job_error(self, record) -> None:
        label = self.jobs.get(getattr(record, "jobid", None), getattr(record, "rule_name", "?"))
        logs = getattr(record, "log", None) or []
        self.failed(label, logs, log_errors(logs), getattr(record, "jobid", None))

    def job_finished(self, record) -> None:
        """A job that succeeded with an `error:` line in its log: a stage that wrote its
        failure as its results (the run goes on; the session failed)."""
        jobid = getattr(record, "job_id", None)
        logs = self.logs.get(jobid) or []
        errors = [m.group(1) for log in logs for m in map(ERROR_LINE.search, _lines(log)) if m]
        if errors:
            self.failed(self.jobs.get(jobid, "?"), logs, errors, jobid)

    def failed(self, label: str, logs, errors: list, jobid) -> None:
        wildcards = self.wildcards.get(jobid)
        label, logs = stage_of(label, logs, wildcards)
        self.progress.failed.append(label)
        where = f" (log: {', '.join(logs)})" if logs else ""
        if errors:
            self.write(f"FAILED {label}: " + "\n    ".join(errors) + where)
        else:
            self.write(f"FAILED {label}: its log is empty{where}; rerun with --verbose")

    def message(self, record) -> None:
        text = record.getMessage() if record.msg is not None else ""
        if not text.strip():
            return
        if text.startswith("Missing metadata for file "):  # one per file not made by a job
            self.missing_metadata += 1
            return
        if self.progress.failed and any(e in text for e in FAILURE_ECHOES):
            return
        if record.levelno < 30 and CHATTER.match(text.strip()):
            return
        self.write(text)

    def close(self) -> None:
        if self.closed:  # Snakemake closes it, and logging.shutdown again at exit
            return
        self.closed = True
        p = self.progress
        if self.fallback is not None:
            pass
        elif p.total and not self.common_settings.dryrun:
            took = _duration(p.elapsed())
            if p.failed:
                self.write(
                    f"linecal: {len(p.failed)} of {p.total} jobs failed: "
                    f"{', '.join(p.failed)}; {p.steps()} in {took}"
                )
            elif p.done >= p.total:
                self.write(f"linecal: {p.steps()} in {took}")
        elif self.line_open:
            self.write("")
        if self.missing_metadata:
            self.write(
                f"linecal: {self.missing_metadata} files have no Snakemake metadata "
                "(not made yet, or written outside a job, such as the tables after a "
                "failure); `--verbose` lists them"
            )
        super().close()
