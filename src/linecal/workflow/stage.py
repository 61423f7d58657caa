"""The one stage runner of the rule adapters in scripts/, and its plumbing.

    # scripts/<rule>.py, run by Snakemake's `script:` directive
    run_rule(snakemake, lambda: steps.extract_edges(snakemake.input.session_yaml, ...))

`run_rule` routes linecal's log (every module's `logging.getLogger(__name__)`)
to the rule's log file and stderr (only warnings on stderr under linecal's
console, which shows a failed job's error line from its log), runs the work,
turns a LinecalError into one `error:` line (file, problem, fix) and exits
with the work's status. A per-session stage passes `on_failure`
(linecal.workflow.failure.stage_job): its LinecalError is then written as
its results (failure results) and the job succeeds; any other rule's
LinecalError exits 1. The command-line tools (linecal.cli) use `start` and
`guard` the same way. The library modules never import this.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import functools
import gc
import logging
import os
import resource
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import NoReturn

from linecal import jobenv
from linecal.errors import LinecalError

LOGGER = "linecal"  # the parent of every module's logger
# set by linecal's console (snakemake_logger_plugin_linecal) for the jobs it runs: it
# prints each failed job's error line from the job's log, so the job's stderr carries
# its warnings only
QUIET_ENV = "LINECAL_QUIET_STAGES"


def _warnings_only(record: logging.LogRecord) -> bool:
    return record.levelno == logging.WARNING


def start(name: str, log_path: str | Path | None = None) -> logging.Logger:
    """linecal's logger, writing `name: message` to stderr and, when given, to `log_path`
    (with a log file under linecal's console, stderr gets the warnings only)."""
    log = logging.getLogger(LOGGER)
    log.setLevel(logging.INFO)
    for handler in log.handlers:
        handler.close()
    log.handlers.clear()
    log.propagate = False
    err = logging.StreamHandler(sys.stderr)
    err.setFormatter(logging.Formatter(f"{name}: %(message)s"))
    if log_path and os.environ.get(QUIET_ENV) == "1":
        err.addFilter(_warnings_only)
    log.addHandler(err)
    if log_path:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_path, mode="w", encoding="utf-8")
        fh.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        log.addHandler(fh)
    return log


def remove_stale(folders: Iterable[str | Path]) -> list[Path]:
    """Remove every file in `folders` (recursively); the removed paths. Files whose name
    starts with '.' (a writer's temporary, another job's) are left; emptied folders are
    removed. Rule session empties the session's figure folder with it: what Snakemake
    cannot do, as the figures are not among the outputs of a run that does not draw them
    (config session_figures: false), and would stay drawn from the results it replaces."""
    removed = []
    for folder in map(Path, folders):
        if not folder.is_dir():
            continue
        for path in sorted(p for p in folder.rglob("*") if p.is_file() or p.is_symlink()):
            if path.name.startswith("."):
                continue
            path.unlink(missing_ok=True)
            removed.append(path)
        for sub in [*sorted((p for p in folder.rglob("*") if p.is_dir()), reverse=True), folder]:
            with contextlib.suppress(OSError):
                sub.rmdir()  # only when empty
    return removed


# errors of the machine, not of the input, that a user can fix: one message, no traceback
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def disk_full_error(e: OSError) -> LinecalError:
    """A LinecalError of a write that found no space (ENOSPC, EDQUOT)."""
    return LinecalError(
        e.filename,
        f"no space left to write it ({e.strerror})",
        "free space on the device that holds the results (df -h shows it), then run again",
    )


def _report(e: LinecalError, name: str) -> None:
    log = logging.getLogger(LOGGER)
    if log.handlers:
        log.error("error: %s", e)
    else:
        print(f"{name}: error: {e}", file=sys.stderr)


def guard(
    func: Callable[[], object],
    name: str = "linecal",
    on_failure: Callable[[LinecalError], object] | None = None,
) -> int:
    """Run `func`; its status (an int it returns, else 0), or 1 after a LinecalError.

    The error is one 'error:' line (file, problem, fix) on linecal's logger
    when `start` has set one up, else on stderr. With `on_failure` (a stage's:
    linecal.workflow.failure.stage_job) the error is then written as the
    stage's results and the status is 0. A full disk (`DISK_FULL`) is reported
    the same way, status 1 (its failure results could not be written either);
    any other exception is raised.
    """
    try:
        status = func()
    except LinecalError as e:
        _report(e, name)
        return 1 if on_failure is None else guard(functools.partial(on_failure, e), name)
    except OSError as e:
        if e.errno not in DISK_FULL:
            raise
        _report(disk_full_error(e), name)
        return 1
    return status if isinstance(status, int) else 0


# a job's garbage collector: its youngest generation collected every GC_THRESHOLD[0]
# allocations of containers instead of Python's 700. A job allocates them in bursts
# (its lazy imports, its dataclasses and dicts) and frees them by reference count, so
# the frequent passes find little; peak memory is the arrays', which no pass frees
GC_THRESHOLD = (20000, 10, 10)


def run_rule(snakemake, func: Callable[[], object], on_failure: Callable | None = None) -> NoReturn:
    """Run one rule's work under Snakemake: log, exit status (`guard`, with `on_failure`
    for a stage). The stage is the rule's name; its log the rule's first `log:` file.
    The job's process collects garbage less often (GC_THRESHOLD), imports numpy's tool
    submodules only if it uses them (`linecal.jobenv.defer_numpy_tools`) and ends without
    the collector's teardown (`freeze_at_exit`). A rule with an output TIMING_OUTPUT gets
    its job's time, CPU and peak memory there when the work succeeds (`job_timing`)."""
    log_path = str(snakemake.log[0]) if len(snakemake.log) else None
    start(snakemake.rule, log_path)
    jobenv.defer_numpy_tools()
    gc.set_threshold(*GC_THRESHOLD)
    freeze_at_exit()
    status = guard(func, snakemake.rule, on_failure)
    if status == 0:
        write_job_timing(snakemake)
    sys.exit(status)


def write_job_timing(snakemake, others: Iterable[Mapping] = ()) -> None:
    """The job's `job_timing(others)` in its rule's output TIMING_OUTPUT, if it has one."""
    timing = dict(getattr(snakemake, "output", {}).items()).get(TIMING_OUTPUT)
    if timing is not None:
        write_timing(timing, *job_timing(others))


# A job's timing file: the rule's output TIMING_OUTPUT, in the columns TIMING_COLUMNS of
# Snakemake's benchmark files (what benchmarks.speed.read_rule_benchmarks reads), written
# by the job itself from what the kernel counted. Snakemake's `benchmark:` directive
# would sample the job from Snakemake's own process every half second instead (psutil:
# each sample reads every process's /proc entry and the job's memory map), a cost in
# that process that grows with the processes on the machine (docs/benchmarks/speed.md).
TIMING_OUTPUT = "timing"
TIMING_COLUMNS = ("s", "h:m:s", "max_rss", "cpu_time")
_IMPORTED_AT = time.perf_counter()  # the age's fallback where /proc cannot say


def write_timing(path, wall_s: float, cpu_s: float, peak_rss_mb: float) -> None:
    """A timing file (TIMING_COLUMNS: s, h:m:s, max_rss in MB, cpu_time)."""
    whole = int(wall_s)
    hms = f"{whole // 3600}:{whole % 3600 // 60:02d}:{whole % 60:02d}"
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(
        "\t".join(TIMING_COLUMNS) + "\n" + f"{wall_s:.4f}\t{hms}\t{peak_rss_mb:.2f}\t{cpu_s:.4f}\n"
    )


def job_timing(others: Iterable[Mapping] = ()) -> tuple[float, float, float]:
    """This process's (wall seconds since it started, CPU seconds, user and system, its
    own and those of the children it waited for, peak resident memory in MB): a job's
    whole cost, its start-up and imports included. others: the rusage of processes that
    worked for it and that it did not wait for itself (a warm server's child:
    linecal.workflow.warm), as {"utime", "stime", "maxrss_kb"}, added."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
    peak_mb = max(peak_rss_mb(), children.ru_maxrss / 1024.0)
    for other in others:
        cpu_s += other["utime"] + other["stime"]
        peak_mb = max(peak_mb, other["maxrss_kb"] / 1024.0)
    return process_age_s(), cpu_s, peak_mb


def peak_rss_mb() -> float:
    """This process's peak resident memory so far, MB (getrusage's ru_maxrss: kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def process_age_s() -> float:
    """Wall seconds since this process started (Linux: /proc/self/stat's start time,
    in clock ticks since boot; elsewhere since this module was imported)."""
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()  # after the command name
        started_s = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # field 22, starttime
        return max(time.clock_gettime(time.CLOCK_BOOTTIME) - started_s, 0.0)
    except (OSError, ValueError, IndexError, AttributeError):
        return time.perf_counter() - _IMPORTED_AT


def freeze_at_exit() -> None:
    """At the process's exit, before the exit handlers registered before this call
    (logging's among them), move every object to the garbage collector's permanent
    generation (gc.freeze): the interpreter's teardown then leaves what its collections
    would have found to the end of the process. With numba's compiled code and mrcal
    loaded, those collections and the destructors they run are a large part of a short
    job's CPU. Exit handlers still run, and logs and files close as before (by reference
    count and their handlers)."""
    atexit.unregister(gc.freeze)  # once, whoever called before
    atexit.register(gc.freeze)
