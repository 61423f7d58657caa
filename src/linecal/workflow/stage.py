"""Plumbing shared by the stage scripts in scripts/: logging and error reporting.

    log = stage.start("extract_edges", log_path)   # logs to the rule's log file and stderr
    stage.main_guard(lambda: run(...))           # LinecalError -> one clear line, exit 1

The math modules never import this: it is for the thin tools on top.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable
from pathlib import Path

from linecal.errors import LinecalError


def start(name: str, log_path: str | Path | None = None) -> logging.Logger:
    """A logger writing to stderr and, when given, to `log_path` (truncated)."""
    log = logging.getLogger(f"linecal.{name}")
    log.setLevel(logging.INFO)
    log.handlers.clear()
    log.propagate = False
    fmt = logging.Formatter(f"{name}: %(message)s")
    err = logging.StreamHandler(sys.stderr)
    err.setFormatter(fmt)
    log.addHandler(err)
    if log_path:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_path, mode="w", encoding="utf-8")
        fh.setFormatter(logging.Formatter("%(asctime)s %(name)s: %(message)s"))
        log.addHandler(fh)
    return log


def main_guard(
    func: Callable[[], object], name: str = "linecal", failure: str | Path | None = None
) -> int:
    """Run `func`; a LinecalError becomes one 'error:' line (file, problem, fix) and exit 1.

    The line goes to the stage's logger (its log file and stderr) when `start`
    has set one up, else to stderr. With `failure` (a per-session failure
    record, results/failed/<session>/<stage>.yaml) the error is also written
    there for failed_sessions.csv, and a stale record is removed on success.
    """
    try:
        func()
    except LinecalError as e:
        log = logging.getLogger(f"linecal.{name}")
        if log.handlers:
            log.error("error: %s", e)
        else:
            print(f"{name}: error: {e}", file=sys.stderr)
        if failure is not None:
            from linecal import fileio

            record = {"stage": name, "file": e.path, "problem": e.problem, "fix": e.fix}
            fileio.write_yaml_atomic(failure, record)
        return 1
    if failure is not None:
        Path(failure).unlink(missing_ok=True)
    return 0


def read_failures(failed_dir: str | Path, sessions) -> list[dict]:
    """Failure records of `sessions` (paths) under failed_dir, sorted by session and stage."""
    import yaml

    out = []
    for session in sorted(sessions):
        folder = Path(failed_dir) / session
        for rec in sorted(folder.glob("*.yaml")) if folder.is_dir() else []:
            data = yaml.safe_load(rec.read_text()) or {}
            out.append(
                {
                    "session_path": session,
                    **{k: data.get(k) for k in ("stage", "file", "problem", "fix")},
                }
            )
    return out


def snakemake_log(snakemake) -> str | None:
    """The first log file of a Snakemake job, or None."""
    return str(snakemake.log[0]) if len(snakemake.log) else None
