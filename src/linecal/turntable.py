"""turntable.vnl, the turntable log of a session: one record per capture row.

    table = read_turntable("data/6mm/s01/turntable.vnl", captures=3000)
    table["pan_deg"], table["stripe"], table["reference"]   # arrays sorted by row
    text = format_turntable(table, ["pan readings in degrees"])

The columns are declared once, in COLUMNS (name, kind, unit, required, the fix for a
bad value); the reader checks each field against its column and then the records
against each other: every row once, one reference capture per stripe.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal import vnlog
from linecal.errors import LinecalError

MAX_VNL_BYTES = 200_000_000
_INTEGER = re.compile(r"[-+]?[0-9]+")  # ASCII digits only (int() takes '1_0' and other scripts)
_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?")
_NON_FINITE = re.compile(r"[-+]?(?:inf|infinity|nan)", re.IGNORECASE)


@dataclass(frozen=True)
class Column:
    """One column of turntable.vnl (docs/session-format.md's column table)."""

    name: str
    kind: str  # "integer", "number" (finite float) or "flag" (one of `values`)
    unit: str = ""  # "deg" for angles
    required: bool = True
    fix: str = ""  # the fix for a value that is not of its kind
    nonfinite_fix: str = ""  # kind "number": the fix for nan / inf
    values: tuple[str, ...] = ()  # kind "flag": the allowed words
    write_format: str | None = None  # printf format `format_turntable` writes it with

    @property
    def dtype(self):
        return {"integer": np.int64, "number": float, "flag": bool}[self.kind]


# The columns linecal knows; a record's other columns are carried along as text. A new
# column is one entry (required=False keeps every session without it valid).
COLUMNS = (
    Column("row", "integer", fix="write whole numbers in the row column"),
    Column("stripe", "integer", fix="write whole numbers in the stripe column"),
    Column(
        "pan_deg",
        "number",
        unit="deg",
        fix="write the turntable's pan reading in degrees",
        nonfinite_fix="write the turntable's actual pan reading; drop the capture "
        "(and its PNG row) if the reading was lost",
        write_format="%.7f",
    ),
    Column(
        "reference",
        "flag",
        fix="mark the aligned reference capture of each stripe with 1, all others with 0",
        values=("0", "1"),
    ),
    Column(  # revision 3 (linecal.head)
        "tilt_deg",
        "number",
        unit="deg",
        required=False,
        fix="write the tilt axis's reading in degrees (positive when the line of sight "
        "rises), or drop the column",
        nonfinite_fix="write the tilt axis's actual reading at every capture",
        write_format="%.5f",
    ),
)
TURNTABLE_COLUMNS = tuple(c.name for c in COLUMNS if c.required)


def _parse(column: Column, text: str, lineno: int, path):
    """One field of `column` as its value, or the contract's LinecalError."""
    name = column.name
    if column.kind == "integer":
        if _INTEGER.fullmatch(text):
            return int(text)
        problem = f"line {lineno}: {name} {text!r} is not an integer"
    elif column.kind == "flag":
        if text in column.values:
            return text == column.values[-1]
        problem = f"line {lineno}: {name} {text!r} is not {' or '.join(column.values)}"
    elif _NUMBER.fullmatch(text) or _NON_FINITE.fullmatch(text):
        value = float(text)
        if np.isfinite(value):
            return value
        raise LinecalError(
            path, f"line {lineno}: {name} is {text} (not finite)", column.nonfinite_fix
        )
    else:
        problem = f"line {lineno}: {name} {text!r} is not a number"
    raise LinecalError(path, problem, column.fix)


def _read_columns(path, columns: list[str], rows) -> dict[str, np.ndarray]:
    """The declared columns present in the legend, parsed per COLUMNS, in file order;
    the first bad field in file order (then column order) is the error. A file whose
    every field is good is parsed a column at a time (`_parse_valid`: the same values)."""
    present = [(c, columns.index(c.name)) for c in COLUMNS if c.name in columns]
    valid = _parse_valid(present, rows)
    if valid is not None:
        return valid
    out = {c.name: np.empty(len(rows), c.dtype) for c, _ in present}
    for i, (lineno, fields) in enumerate(rows):
        for column, at in present:
            try:
                out[column.name][i] = _parse(column, fields[at], lineno, path)
            except OverflowError:  # beyond int64
                raise LinecalError(
                    path,
                    f"line {lineno}: {column.name} {fields[at]!r} is not an integer",
                    column.fix,
                ) from None
    return out


def _parse_valid(present, rows) -> dict[str, np.ndarray] | None:
    """`_read_columns`' arrays a column at a time, each field read as `_parse` reads it
    (int(), the flag's word, float()); None where any field is not of its kind, not
    finite or beyond int64: `_read_columns` then finds the first bad field in order."""
    out = {}
    for column, at in present:
        texts = [fields[at] for _, fields in rows]
        if column.kind == "integer":
            if not all(map(_INTEGER.fullmatch, texts)):
                return None
            try:
                out[column.name] = np.fromiter(map(int, texts), np.int64, len(texts))
            except OverflowError:
                return None
        elif column.kind == "flag":
            if not set(texts) <= set(column.values):
                return None
            out[column.name] = np.array(texts) == column.values[-1]
        else:
            if not all(map(_NUMBER.fullmatch, texts)):
                return None
            values = np.fromiter(map(float, texts), float, len(texts))
            if not np.all(np.isfinite(values)):
                return None
            out[column.name] = values
    return out


def read_turntable(path: str | Path, captures: int | None = None) -> dict[str, np.ndarray]:
    """turntable.vnl as arrays sorted by row; validates the columns (COLUMNS) and their
    consistency with each other and with the `captures` rows of captures.png."""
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
            f"start the file with '# {' '.join(TURNTABLE_COLUMNS)}'",
        )
    if not rows:
        raise LinecalError(path, "no records", "write one record per capture")
    parsed = _read_columns(path, columns, rows)
    n = len(rows)
    order = np.argsort(parsed["row"], kind="stable")
    parsed = {c: v[order] for c, v in parsed.items()}
    row, stripe, ref = parsed["row"], parsed["stripe"], parsed["reference"]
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
    out = {c: parsed[c] for c in TURNTABLE_COLUMNS}
    out.update({c: parsed[c] for c in parsed if c not in out})
    for c in columns:
        if c not in out:
            at = columns.index(c)
            out[c] = np.array([rows[k][1][at] for k in order])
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
    formats = {c.name: c.write_format for c in COLUMNS if c.write_format}
    ordered = {c: turntable[c] for c in TURNTABLE_COLUMNS}
    ordered.update({c: v for c, v in turntable.items() if c not in TURNTABLE_COLUMNS})
    return vnlog.format_table(ordered, formats, comments)
