"""turntable.vnl, the turntable log of a session: one record per capture row.

table = read_turntable("data/6mm/s01/turntable.vnl", captures=3000)
table["pan_deg"], table["stripe"], table["reference"]   # arrays sorted by row
text = format_turntable(table, ["pan readings in degrees"])
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from linecal import vnlog
from linecal.errors import LinecalError

TURNTABLE_COLUMNS = ("row", "stripe", "pan_deg", "reference")
MAX_VNL_BYTES = 200_000_000


def read_turntable(path: str | Path, captures: int | None = None) -> dict[str, np.ndarray]:
    """turntable.vnl as arrays sorted by row; validates the columns and their consistency."""
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise LinecalError(
            path, "turntable.vnl is missing", "write the turntable log (one record per capture)"
        ) from None
    if size > MAX_VNL_BYTES:
        raise LinecalError(
            path, f"{size} bytes exceeds the limit of {MAX_VNL_BYTES}", "split the session"
        )
    columns, rows, _ = vnlog.read(path)
    missing = [c for c in TURNTABLE_COLUMNS if c not in columns]
    if missing:
        raise LinecalError(
            path,
            f"missing column(s) {', '.join(missing)} (the legend is '# {' '.join(columns)}')",
            "start the file with '# row stripe pan_deg reference'",
        )
    if not rows:
        raise LinecalError(path, "no records", "write one record per capture")
    idx = {c: columns.index(c) for c in columns}
    n = len(rows)
    row = np.empty(n, np.int64)
    stripe = np.empty(n, np.int64)
    pan = np.empty(n, float)
    ref = np.empty(n, bool)
    for i, (lineno, fields) in enumerate(rows):
        for name, out in (("row", row), ("stripe", stripe)):
            text = fields[idx[name]]
            try:
                out[i] = int(text)
            except (ValueError, OverflowError):
                raise LinecalError(
                    path,
                    f"line {lineno}: {name} {text!r} is not an integer",
                    f"write whole numbers in the {name} column",
                ) from None
        text = fields[idx["pan_deg"]]
        try:
            pan[i] = float(text)
        except ValueError:
            raise LinecalError(
                path,
                f"line {lineno}: pan_deg {text!r} is not a number",
                "write the turntable's pan reading in degrees",
            ) from None
        if not np.isfinite(pan[i]):
            raise LinecalError(
                path,
                f"line {lineno}: pan_deg is {text} (not finite)",
                "write the turntable's actual pan reading; drop the capture "
                "(and its PNG row) if the reading was lost",
            )
        text = fields[idx["reference"]]
        if text not in ("0", "1"):
            raise LinecalError(
                path,
                f"line {lineno}: reference {text!r} is not 0 or 1",
                "mark the aligned reference capture of each stripe with 1, all others with 0",
            )
        ref[i] = text == "1"
    order = np.argsort(row, kind="stable")
    row, stripe, pan, ref = row[order], stripe[order], pan[order], ref[order]
    dup = row[1:][row[1:] == row[:-1]]
    if dup.size:
        raise LinecalError(
            path,
            f"row {dup[0]} is listed more than once",
            "give every capture row exactly one record",
        )
    expected_n = captures if captures is not None else n
    if captures is not None and n != captures:
        raise LinecalError(
            path,
            f"{n} records but captures.png has {captures} rows",
            "write exactly one record per PNG row",
        )
    missing_rows = np.setdiff1d(np.arange(expected_n), row)
    if missing_rows.size:
        raise LinecalError(
            path,
            f"row {missing_rows[0]} has no record (rows must be 0 .. {expected_n - 1}, each once)",
            "write one record for every PNG row",
        )
    extra = [c for c in columns if c not in TURNTABLE_COLUMNS]
    out = {"row": row, "stripe": stripe, "pan_deg": pan, "reference": ref}
    for c in extra:
        out[c] = np.array([rows[k][1][idx[c]] for k in order])
    for s in np.unique(stripe):
        nref = int(np.count_nonzero(ref[stripe == s]))
        if nref != 1:
            raise LinecalError(
                path,
                f"stripe {s} has {nref} reference captures",
                "mark exactly one capture per stripe (the aligned pose of step 3 "
                "of the procedure) with reference 1",
            )
    return out


def format_turntable(turntable: dict[str, np.ndarray], comments=()) -> str:
    """turntable.vnl text: the four contract columns first, extra columns after."""
    formats = {"pan_deg": "%.7f", "tilt_deg": "%.5f"}
    ordered = {c: turntable[c] for c in TURNTABLE_COLUMNS}
    ordered.update({c: v for c, v in turntable.items() if c not in TURNTABLE_COLUMNS})
    return vnlog.format_table(ordered, formats, comments)
