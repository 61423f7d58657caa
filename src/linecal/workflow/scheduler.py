"""Snakemake's scheduler: its rate limit on a local run, its timers at the run's end.

    dropped = drop_default_rate_limit(workflow)   # onstart (rules/common.smk)
    stopped = end_rescheduling_timers()           # onsuccess / onerror

Snakemake's job scheduler (snakemake.scheduling.job_scheduler) limits the jobs it
starts per timespan (the command line's `--max-jobs-per-timespan`, DEFAULT_RATE
unless set, which no value turns off) and, to look again once the span has passed,
starts a `threading.Timer` of that timespan after every scheduling round: while jobs
run, a round every second (each one resetting every ready job's params and
resources), and at the end a timer the interpreter waits for before the process
exits (the thread is not a daemon), up to a second of a finished run doing nothing.
A local run at the default limit cannot start 100 jobs a second on its cores:
`drop_default_rate_limit` takes the limiter away there, as Snakemake itself runs a
dry run (a round when a job ends, no timer); a limit set to another value, or a
cluster executor's run, keeps it. Once the run's jobs are done (its onsuccess or
onerror hook), `end_rescheduling_timers` cancels the scheduler's timers still
pending (each then ends without its call).
"""

from __future__ import annotations

import threading

# where Snakemake's timers' function is defined (JobScheduler._schedule_reevalutation,
# Snakemake's spelling)
SCHEDULER_MODULE = "snakemake.scheduling.job_scheduler"
SCHEDULER_FUNCTION = "JobScheduler._schedule_reevalutation."


# Snakemake's own default of --max-jobs-per-timespan ("100/1s"): jobs, seconds
DEFAULT_RATE = (100, 1.0)


def drop_default_rate_limit(workflow) -> bool:
    """On a local run at Snakemake's default rate limit (DEFAULT_RATE), the scheduler
    without its rate limiter (`workflow.scheduler.job_rate_limiter` None, its state in a
    dry run): True when dropped. For the run's onstart hook, when the scheduler exists
    and has not scheduled yet."""
    scheduler = getattr(workflow, "scheduler", None)
    limit = workflow.scheduling_settings.max_jobs_per_timespan
    if scheduler is None or scheduler.job_rate_limiter is None or not workflow.local_exec:
        return False
    if limit is None or (limit.max_jobs, float(limit.timespan)) != DEFAULT_RATE:
        return False  # the user's own limit
    scheduler.job_rate_limiter = None
    return True


def rescheduling_timers() -> list[threading.Timer]:
    """The pending timers of Snakemake's scheduler in this process."""
    return [
        t
        for t in threading.enumerate()
        if isinstance(t, threading.Timer)
        and getattr(t.function, "__module__", None) == SCHEDULER_MODULE
        and getattr(t.function, "__qualname__", "").startswith(SCHEDULER_FUNCTION)
    ]


def end_rescheduling_timers() -> int:
    """Cancel the pending timers of Snakemake's scheduler (`rescheduling_timers`): the
    process then exits when its run is done, not up to a timespan later. Only for a
    run whose scheduling is over (an onsuccess or onerror hook); the number cancelled."""
    timers = rescheduling_timers()
    for t in timers:
        t.cancel()
    return len(timers)
