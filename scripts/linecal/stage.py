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


def main_guard(func: Callable[[], object], name: str = "linecal") -> int:
    """Run `func`; a LinecalError becomes one 'error:' line (file, problem, fix) and exit 1.

    The line goes to the stage's logger (its log file and stderr) when `start`
    has set one up, else to stderr.
    """
    try:
        func()
    except LinecalError as e:
        log = logging.getLogger(f"linecal.{name}")
        if log.handlers:
            log.error("error: %s", e)
        else:
            print(f"{name}: error: {e}", file=sys.stderr)
        return 1
    return 0


def snakemake_log(snakemake) -> str | None:
    """The first log file of a Snakemake job, or None."""
    return str(snakemake.log[0]) if len(snakemake.log) else None
