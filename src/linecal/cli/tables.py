"""The paper's Tables 4 and 5 from a CSV with Table 1's columns.

    linecal-tables --table1 reference/zhou2017_table1.csv --out DIR \
        --pixel-pitch-um 3.2 --pixels 1436

The CSV has a header row with the columns Tables 4-5 need (lens, session,
fx_px, u0_px, k1, k2: `linecal.tables.table1_inputs`; extra columns are
ignored) and one row per session; every lens is on the one sensor
given. Writes DIR/table4.{csv,md} (eq. 17, relative standard deviations) and
DIR/table5.{csv,md} (calibration precision, um), each with a provenance
sidecar, and prints their paths; nothing is written unless both were
computed. The workflow makes every table itself (rule tables).
"""

from __future__ import annotations

from pathlib import Path

from linecal.cli import parser
from linecal.tables import table1_inputs, write_table1_tables
from linecal.workflow.stage import guard, start


def main(argv=None) -> int:
    p = parser("linecal-tables", __doc__)
    p.add_argument("--table1", type=Path, required=True, help=f"CSV: {', '.join(table1_inputs())}")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--pixel-pitch-um", type=float, required=True, help="pixel pitch, um")
    p.add_argument("--pixels", type=int, required=True, help="sensor pixel count")
    a = p.parse_args(argv)

    def go():
        for path in write_table1_tables(a.out, a.table1, a.pixel_pitch_um, a.pixels):
            print(path)

    start(p.prog)
    return guard(go, p.prog)
