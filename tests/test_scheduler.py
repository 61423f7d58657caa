"""linecal.workflow.scheduler: the run's end cancels Snakemake's own re-evaluation timers
(made by Snakemake's code, not a stand-in), and no other timer."""

import threading
import types

from snakemake.scheduling.job_scheduler import JobScheduler

from linecal.workflow import scheduler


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
