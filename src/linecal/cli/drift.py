"""Drift: each lens's history over its sessions' `captured` dates, with k = 2 bands.

    linecal-drift results                       # every lens label under results/sessions
    linecal-drift results --lens 16mm --figures results/drift --json results/drift/drift.json

Reads every results/sessions/**/calibration.yaml with a recommended result and its
session.yaml (for `captured`; session order where none is stated), and prints per
lens the verdict: stable, drifted (the newest session outside k = 2 of the earlier
ones' weighted mean, in fx or u0) or trend (a weighted line's slope beyond k = 2).
Exit status 0, or 3 when a lens drifted.
"""

from __future__ import annotations

import json
from pathlib import Path

from linecal.cli import parser
from linecal.workflow.stage import guard, start

DRIFT_STATUS = 3


def main(argv=None) -> int:
    p = parser("linecal-drift", __doc__)
    p.add_argument("results", type=Path, help="the results folder (results/)")
    p.add_argument("--lens", help="only this lens label")
    p.add_argument("--figures", type=Path, help="folder for one <lens>.png per lens")
    p.add_argument("--json", type=Path, help="write every lens's history here")
    a = p.parse_args(argv)

    def go():
        from linecal import fileio
        from linecal.tools import verify

        histories = verify.results_histories(a.results, a.lens)
        for h in histories:
            print(f"{h.lens}: {h.verdict} ({len(h.sessions)} sessions)")
            for r in h.reasons:
                print(f"  {r}")
            if a.figures:
                verify.draw_history(h, a.figures / f"{h.lens}.png")
        if a.json:
            doc = fileio.to_plain([h.to_dict() for h in histories], nan_as_none=True)
            fileio.write_text_atomic(a.json, json.dumps(doc, indent=1) + "\n")
        return DRIFT_STATUS if any(h.verdict == "drifted" for h in histories) else 0

    start(p.prog)
    return guard(go, p.prog)
