"""Audit every result against its provenance: are its inputs and its own bytes unchanged?

    linecal-audit results --report audit.md --table audit.csv [--data-dir data] [--root DIR]
    make audit        # the same through Snakemake: results/audit/audit.{md,csv}

Read-only on RESULTS_DIR. One verdict per result file: ok, stale (an input
changed), orphaned (an input is gone), altered (the file was edited after it
was written), unknown (no provenance); see linecal.audit. Relative input paths
are resolved against --root (default: the current directory, where Snakemake
runs). With --data-dir the report also lists the data sessions that no result
was made from. Writes a Markdown report and a CSV (path,verdict,reason), both
atomically; exits 0 when every result is ok, 1 otherwise (printing the next step:
`make run`, `make report` for the report's pages, or both), 2 on a usage error.
"""

from __future__ import annotations

import sys
from pathlib import Path

from linecal.audit import all_ok, next_step, write_audit
from linecal.cli import parser, run
from linecal.workflow.stage import start


def main(argv=None) -> int:
    p = parser("linecal-audit", __doc__, verbose=True)
    p.add_argument("results_dir", type=Path, help="the results folder to audit (read-only)")
    p.add_argument("--report", type=Path, required=True, help="Markdown report to write")
    p.add_argument("--table", type=Path, required=True, help="CSV (path,verdict,reason) to write")
    p.add_argument("--data-dir", type=Path, help="data root: list sessions no result used")
    p.add_argument(
        "--root", type=Path, default=Path("."), help="folder relative input paths start from"
    )
    try:
        a = p.parse_args(argv)
    except SystemExit as e:
        return 0 if e.code in (0, None) else 2
    for what, d in (("RESULTS_DIR", a.results_dir), ("--data-dir", a.data_dir)):
        if d is not None and not d.is_dir():
            print(f"{p.prog}: {what} {d} is not a folder", file=sys.stderr)
            return 2
    start(p.prog)

    def audit() -> int:
        findings = write_audit(a.results_dir, a.report, a.table, a.data_dir, a.root)
        if all_ok(findings):
            return 0
        print(next_step(findings), file=sys.stderr)
        return 1

    return run(audit, p.prog, a.verbose)
