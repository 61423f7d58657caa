"""The one stage runner of the rule adapters in scripts/, and its plumbing.

    # scripts/<rule>.py, run by Snakemake's `script:` directive
    run_rule(snakemake, lambda: steps.extract_edges(snakemake.input.session_yaml, ...))

`run_rule` routes linecal's log (every module's `logging.getLogger(__name__)`)
to the rule's log file and stderr (only warnings on stderr under linecal's
console, which shows a failed job's error line from its log), runs the work,
turns a LinecalError into one `error:` line (file, problem, fix), writes or
clears the session's failure record (the rule's `params.failure`,
results/failed/<session>/<rule>.yaml, read back by `read_failures` for
failed_sessions.csv), and exits with the work's status. A stage that fails
also removes the session's results made after it (the rule's `params.stale`:
`remove_stale`), so that no table, figure or report finds an older result of
a session whose current inputs failed. The
command-line tools (linecal.cli) use `start` and `guard` the same way. The
library modules never import this.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import NoReturn

from linecal import fileio, safeyaml
from linecal.errors import LinecalError
from linecal.provenance import SIDECAR_SUFFIX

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


def remove_stale(folders: Iterable[str | Path], keep: Iterable[str | Path] = ()) -> list[Path]:
    """Remove every result file in `folders` (recursively) except `keep` and their
    provenance sidecars; the removed paths. Files whose name starts with '.' (a
    writer's temporary, another job's) are left; emptied folders are removed."""
    kept = {os.path.abspath(k) for k in keep}
    kept |= {k + SIDECAR_SUFFIX for k in kept}
    removed = []
    for folder in map(Path, folders):
        if not folder.is_dir():
            continue
        for path in sorted(p for p in folder.rglob("*") if p.is_file() or p.is_symlink()):
            if path.name.startswith(".") or os.path.abspath(path) in kept:
                continue
            path.unlink(missing_ok=True)
            removed.append(path)
        for sub in [*sorted((p for p in folder.rglob("*") if p.is_dir()), reverse=True), folder]:
            with contextlib.suppress(OSError):
                sub.rmdir()  # only when empty
    return removed


def _remove_stale(stale: Mapping | None) -> None:
    if not stale:
        return
    removed = remove_stale(stale.get("folders", ()), stale.get("keep", ()))
    if removed:
        logging.getLogger(LOGGER).info(
            "removed %d older result(s) of this session made after this stage: %s",
            len(removed),
            ", ".join(p.name for p in removed),
        )


# errors of the machine, not of the input, that a user can fix: one message, no traceback
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def disk_full_error(e: OSError) -> LinecalError:
    """A LinecalError of a write that found no space (ENOSPC, EDQUOT)."""
    return LinecalError(
        e.filename,
        f"no space left to write it ({e.strerror})",
        "free space on the device that holds the results (df -h shows it), then run again",
    )


def _report(e: LinecalError, name: str, failure) -> None:
    log = logging.getLogger(LOGGER)
    if log.handlers:
        log.error("error: %s", e)
    else:
        print(f"{name}: error: {e}", file=sys.stderr)
    if failure is not None:
        record = {"stage": name, "file": e.path, "problem": e.problem, "fix": e.fix}
        with contextlib.suppress(OSError):  # a full disk may refuse the record too
            fileio.write_yaml_atomic(failure, record)


def guard(
    func: Callable[[], object],
    name: str = "linecal",
    failure: str | Path | None = None,
    stale: Mapping | None = None,
) -> int:
    """Run `func`; its status (an int it returns, else 0), or 1 after a LinecalError.

    The error is one 'error:' line (file, problem, fix) on linecal's logger
    when `start` has set one up, else on
    stderr. With `failure` (a session's failure record) the error is written
    there as {stage: name, file, problem, fix}, and a stale record is removed
    on success. A full disk (`DISK_FULL`) is reported the same way. With `stale`
    ({folders, keep}: `remove_stale`), a failure of any kind (a LinecalError, or
    another exception, which is re-raised) removes the session's results made
    after this stage.
    """
    try:
        status = func()
    except LinecalError as e:
        _remove_stale(stale)
        _report(e, name, failure)
        return 1
    except OSError as e:
        _remove_stale(stale)
        if e.errno not in DISK_FULL:
            raise
        _report(disk_full_error(e), name, failure)
        return 1
    except Exception:
        _remove_stale(stale)
        raise
    if failure is not None:
        Path(failure).unlink(missing_ok=True)
    return status if isinstance(status, int) else 0


def run_rule(snakemake, func: Callable[[], object]) -> NoReturn:
    """Run one rule's work under Snakemake: log, failure record, exit status.

    The stage is the rule's name; its log the rule's first `log:` file; its
    failure record `params.failure` and the results it invalidates when it fails
    `params.stale` ({folders, keep}), when the rule names them.
    """
    log_path = str(snakemake.log[0]) if len(snakemake.log) else None
    start(snakemake.rule, log_path)
    params = snakemake.params
    sys.exit(guard(func, snakemake.rule, params.get("failure"), params.get("stale")))


NOT_RUN = "not attempted (an earlier failure stopped the run; use --keep-going)"
# a session neither done nor failed although the run went on past failures (--keep-going)
NOT_FINISHED = (
    "not finished (its job stopped without a failure record: out of disk space or "
    "memory, or killed; its log in results/logs/ says where)"
)


def read_failures(
    failed_dir: str | Path,
    sessions: Iterable[str],
    done: Iterable[str] | None = None,
    not_run: Mapping[str, str] | None = None,
) -> list[dict]:
    """Failure records of `sessions` under failed_dir, sorted by session and stage.

    With `done` (the sessions that finished), every session neither done nor
    failed is listed too, as stage "not run", with its reason from `not_run`
    (default NOT_RUN).
    """
    sessions = list(sessions)
    out = []
    for session in sorted(sessions):
        folder = Path(failed_dir) / session
        for rec in sorted(folder.glob("*.yaml")) if folder.is_dir() else []:
            data = safeyaml.load(rec, result=True) or {}
            out.append(
                {
                    "session_path": session,
                    **{k: data.get(k) for k in ("stage", "file", "problem", "fix")},
                }
            )
    if done is not None:
        settled = set(done) | {f["session_path"] for f in out}
        reasons = not_run or {}
        out += [
            {
                "session_path": s,
                "stage": "not run",
                "file": None,
                "problem": reasons.get(s, NOT_RUN),
                "fix": None,
            }
            for s in sorted(sessions)
            if s not in settled
        ]
    return out
