"""Check one session directory before a run: the data contract, then its edges.

    linecal-check data/lab/16mm-2026-12/s01 [--data-root data]
    make check SESSION=data/lab/16mm-2026-12/s01

Reads session.yaml, captures.png and turntable.vnl with every check the
workflow makes (with --data-root also the session path rules), extracts the
edges as the extract_edges rule does and prints, per stripe, the captures,
the pan range, the edges of the reference capture and how many of them reach
the image centre u_m, then Section 3.3's applicability estimate from the
nominal focal length. Writes nothing. Exit 0 when the session can be run; on
bad input prints the problem (file, problem, fix) and exits 1.
"""

from __future__ import annotations

from linecal.check import check_session, format_summary
from linecal.cli import parser, run
from linecal.workflow.stage import start


def main(argv=None) -> int:
    p = parser("linecal-check", __doc__, verbose=True)
    p.add_argument(
        "directory", help="session directory (session.yaml, captures.png, turntable.vnl)"
    )
    p.add_argument("--data-root", help="data root: also check the session path below it")
    a = p.parse_args(argv)
    start(p.prog)
    return run(
        lambda: print(format_summary(check_session(a.directory, a.data_root))), p.prog, a.verbose
    )
