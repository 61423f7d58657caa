"""linecal's command-line tools (console scripts of the package, `make check`/`make audit`):

- `linecal-check`   check one session directory before a run (linecal.check)
- `linecal-import`  a rig's own images and CSV log as a session directory (linecal.importer)
- `linecal-audit`   audit every result against its provenance (linecal.audit)
- `linecal-tables`  the paper's Tables 4-5 from a CSV with Table 1's columns (linecal.tables)
- `linecal-plan`, `linecal-align`, `linecal-verify`, `linecal-diff`, `linecal-drift`,
  `linecal-export`  the tools beside the workflow (linecal.tools, docs/tools.md)

Each parses its arguments (its docstring is the --help text), makes a few
library calls and prints; a LinecalError is one line (file, problem, fix) and
exit status 1. Any other error too is one line (`run`): an operating-system
error (disk full, permission denied) names its file and a fix, anything else is
reported as a bug; `--verbose` shows its traceback instead.
"""

import argparse
import errno
import sys
from collections.abc import Callable

from linecal.workflow.stage import guard

# a full disk or quota never reaches these: stage.guard reports it (stage.DISK_FULL)
_OS_FIXES = {
    errno.EACCES: "check the permissions of the file and its folder",
    errno.EPERM: "check the permissions of the file and its folder",
    errno.EROFS: "write to a folder on a writable disk",
    errno.ENOENT: "check the path",
    errno.EISDIR: "give a file, not a folder",
    errno.ENOTDIR: "check the path: a part of it is a file, not a folder",
}


def parser(prog: str, doc: str, verbose: bool = False) -> argparse.ArgumentParser:
    """An argument parser whose --help is the tool's docstring `doc` (with `verbose`, a
    --verbose option: a traceback for an unexpected error, `run`)."""
    summary, _, rest = doc.partition("\n\n")
    p = argparse.ArgumentParser(
        prog=prog,
        description=summary,
        epilog=rest,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    if verbose:
        p.add_argument(
            "--verbose", action="store_true", help="show the traceback of an unexpected error"
        )
    return p


def run(func: Callable[[], object], prog: str, verbose: bool = False) -> int:
    """`stage.guard(func, prog)`: its status, a LinecalError as one line; any other
    error also one line on stderr (file, problem, fix) and status 1, or, `verbose`,
    raised with its traceback. Ctrl-C is status 130, without a traceback."""
    try:
        return guard(func, prog)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if verbose:
            raise
        print(f"{prog}: error: {one_line(e)}", file=sys.stderr)
        return 1


def one_line(e: Exception) -> str:
    """An unexpected error as LinecalError's `file: problem. Fix: fix`."""
    if isinstance(e, OSError):
        where = f"{e.filename}: " if e.filename else ""
        problem = e.strerror or str(e) or type(e).__name__
        fix = _OS_FIXES.get(e.errno, "check the file and the disk, then run again")
        return f"{where}{problem}. Fix: {fix}"
    if isinstance(e, MemoryError):
        return "out of memory. Fix: close other programs or run on a machine with more memory"
    return (
        f"unexpected {type(e).__name__} ({e}). Fix: this is a bug in linecal: run again "
        "with --verbose and report the traceback"
    )
