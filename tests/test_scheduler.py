"""linecal.workflow.scheduler: a local run at Snakemake's default rate limit (read from
Snakemake's own command line) runs without the limiter, any other keeps it; the run's end
cancels Snakemake's own re-evaluation timers (made by Snakemake's code, not a stand-in),
and no other timer."""

import threading
import types

import pytest
from snakemake.cli import get_argument_parser
from snakemake.scheduling.job_scheduler import JobRateLimiter, JobScheduler
from snakemake.settings.types import MaxJobsPerTimespan

from linecal.workflow import scheduler

SNAKEMAKE_DEFAULT = get_argument_parser().get_default("max_jobs_per_timespan")


def _workflow(limit: str, local: bool = True):
    """A stand-in of Snakemake's workflow at onstart: its settings' limit (as Snakemake's
    command line parses it) and its scheduler's limiter made from it."""
    parsed = MaxJobsPerTimespan.parse_choice(limit)
    return types.SimpleNamespace(
        scheduling_settings=types.SimpleNamespace(max_jobs_per_timespan=parsed),
        scheduler=types.SimpleNamespace(job_rate_limiter=JobRateLimiter(parsed)),
        local_exec=local,
    )


def test_the_default_rate_is_snakemakes():
    parsed = MaxJobsPerTimespan.parse_choice(SNAKEMAKE_DEFAULT)
    assert (parsed.max_jobs, float(parsed.timespan)) == scheduler.DEFAULT_RATE


def test_a_local_run_at_the_default_rate_runs_without_the_limiter():
    wf = _workflow(SNAKEMAKE_DEFAULT)
    assert scheduler.drop_default_rate_limit(wf)
    assert wf.scheduler.job_rate_limiter is None  # Snakemake's dry-run state
    assert not scheduler.drop_default_rate_limit(wf)  # nothing left to drop


@pytest.mark.parametrize("limit", ["10/1s", "100/2s", "1/1m"])
def test_a_users_own_limit_is_kept(limit):
    wf = _workflow(limit)
    assert not scheduler.drop_default_rate_limit(wf)
    assert wf.scheduler.job_rate_limiter is not None


def test_a_cluster_run_keeps_the_limit():
    wf = _workflow(SNAKEMAKE_DEFAULT, local=False)
    assert not scheduler.drop_default_rate_limit(wf)
    assert wf.scheduler.job_rate_limiter is not None


def _snakemake_timer(delay_s: float) -> tuple[threading.Timer, threading.Semaphore]:
    """A timer started by Snakemake's JobScheduler._schedule_reevalutation, as each of
    its scheduling rounds starts one; the semaphore it would release."""
    opened = threading.Semaphore(0)
    before = set(threading.enumerate())
    JobScheduler._schedule_reevalutation(types.SimpleNamespace(_open_jobs=opened), delay_s)
    (timer,) = [t for t in threading.enumerate() if t not in before]
    return timer, opened


def test_the_schedulers_pending_timer_is_cancelled_and_ends():
    timer, opened = _snakemake_timer(60.0)
    assert isinstance(timer, threading.Timer) and not timer.daemon  # what exit waits for
    assert timer in scheduler.rescheduling_timers()
    assert scheduler.end_rescheduling_timers() >= 1
    timer.join(timeout=5.0)
    assert not timer.is_alive()  # ended well before its 60 s
    assert not opened.acquire(blocking=False)  # and without its call
    assert timer not in scheduler.rescheduling_timers()


def test_other_timers_are_left_alone():
    fired = threading.Event()
    other = threading.Timer(60.0, fired.set)
    other.start()
    try:
        timer, _ = _snakemake_timer(60.0)
        scheduler.end_rescheduling_timers()
        timer.join(timeout=5.0)
        assert not timer.is_alive()
        assert other.is_alive() and other not in scheduler.rescheduling_timers()
    finally:
        other.cancel()
    other.join(timeout=5.0)
    assert not fired.is_set()


def test_nothing_pending_nothing_cancelled():
    assert scheduler.end_rescheduling_timers() == 0
