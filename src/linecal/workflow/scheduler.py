"""Snakemake's scheduler at the end of a run: its re-evaluation timers stopped.

    stopped = end_rescheduling_timers()   # onsuccess / onerror (rules/common.smk)

Snakemake's job scheduler (snakemake.scheduling.job_scheduler), whenever it limits
the jobs started per timespan (the command line's `--max-jobs-per-timespan`,
100 per second unless set, which no value turns off), starts a `threading.Timer`
of that timespan (1 s) after each scheduling round, to look again once the span has
passed. The timer thread is not a daemon: when the run is over, the interpreter
waits for the last one before the process exits, up to a second of a finished run's
wall time doing nothing. Once the run's jobs are done (its onsuccess or onerror
hook), nothing waits for a round any more: `end_rescheduling_timers` cancels the
timers still pending (each then ends without its call), the scheduler's alone.
"""

from __future__ import annotations

import threading

# where Snakemake's timers' function is defined (JobScheduler._schedule_reevalutation,
# Snakemake's spelling)
SCHEDULER_MODULE = "snakemake.scheduling.job_scheduler"
SCHEDULER_FUNCTION = "JobScheduler._schedule_reevalutation."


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
