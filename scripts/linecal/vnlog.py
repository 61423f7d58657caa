"""Plain-text vnlog tables: a `# col col ...` legend, `##` comments, one record a line.

    columns, rows, comments = read_text(text, path="turntable.vnl")
    text = format_table({"row": rows, "pan_deg": pan}, formats={"pan_deg": "%.6f"},
                        comments=["made by linecal"])

The legend is the first line that starts with a single `#` (vnlog's rule);
`##` and `#!` lines are comments. Values are whitespace-separated; `-` is vnlog's
empty field. Reading returns strings: callers convert and validate, because only
they know which file a bad value came from and what it should have been.
"""

from __future__ import annotations

import gzip
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from linecal.errors import LinecalError


def read_text(text: str, path: str | Path | None = None):
    """Parse vnlog text into (columns, rows, comments).

    Returns
    - columns: list of column names from the legend
    - rows: list of (line_number, [field strings]) for each data record
    - comments: the text of `##` comment lines (without the `## `)
    """
    columns: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    comments: list[str] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            if line.startswith("##") or line.startswith("#!"):
                comments.append(line[2:].strip())
            elif columns is None:
                columns = line[1:].split()
                if not columns:
                    raise LinecalError(
                        path,
                        f"line {lineno}: the legend line '#' names no columns",
                        "write the column names after '# ', e.g. '# row stripe pan_deg reference'",
                    )
                if len(set(columns)) != len(columns):
                    raise LinecalError(
                        path,
                        f"line {lineno}: the legend repeats a column name ({raw.strip()!r})",
                        "give every column a unique name",
                    )
            else:
                comments.append(line[1:].strip())
            continue
        if columns is None:
            raise LinecalError(
                path,
                f"line {lineno}: data before the legend line",
                "start the file with a legend line '# ' followed by the column names",
            )
        fields = line.split()
        if len(fields) != len(columns):
            raise LinecalError(
                path,
                f"line {lineno}: {len(fields)} fields but the legend names {len(columns)} columns",
                "give every record one value per column (vnlog writes '-' for an empty field)",
            )
        rows.append((lineno, fields))
    if columns is None:
        raise LinecalError(
            path,
            "no legend line (a line '# col col ...') was found",
            "start the file with '# ' followed by the column names",
        )
    return columns, rows, comments


def read(path: str | Path):
    """Read a vnlog file (gzip-compressed when its name ends in .gz); see `read_text`."""
    path = Path(path)
    try:
        raw = path.read_bytes()
        if path.suffix == ".gz":
            raw = gzip.decompress(raw)
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise LinecalError(path, "file not found", "check the path") from None
    except (OSError, EOFError, zlib.error) as e:
        raise LinecalError(path, f"cannot read the file ({e})", "regenerate or copy it") from None
    except UnicodeDecodeError as e:
        raise LinecalError(
            path, f"not UTF-8 text ({e.reason} at byte {e.start})", "write the table as plain text"
        ) from None
    return read_text(text, path)


def read_numeric(path: str | Path, columns: Sequence[str]) -> dict[str, np.ndarray]:
    """Read the named columns of a vnlog as float arrays ('-' becomes NaN).

    Other columns may hold anything; a missing or non-numeric named column is
    a LinecalError naming the file and the line.
    """
    names, rows, _ = read(path)
    missing = [c for c in columns if c not in names]
    if missing:
        raise LinecalError(
            path,
            f"missing column(s) {', '.join(missing)}",
            "regenerate the file with the stage that writes it",
        )
    idx = [names.index(c) for c in columns]
    if rows:
        fields = np.array([f for _, f in rows], dtype=str)[:, idx]
        fields[fields == "-"] = "nan"
        try:
            return {c: fields[:, j].astype(float) for j, c in enumerate(columns)}
        except ValueError:
            pass  # find the offending field below, to name its line
    out = np.full((len(rows), len(columns)), np.nan)
    for i, (lineno, fields) in enumerate(rows):
        for j, k in enumerate(idx):
            field = fields[k]
            if field == "-":
                continue
            try:
                out[i, j] = float(field)
            except ValueError:
                raise LinecalError(
                    path,
                    f"line {lineno}: column {columns[j]} is not a number ({field!r})",
                    "regenerate the file with the stage that writes it",
                ) from None
    return {c: out[:, j] for j, c in enumerate(columns)}


def format_table(
    table: Mapping[str, Sequence],
    formats: Mapping[str, str] | None = None,
    comments: Sequence[str] = (),
) -> str:
    """vnlog text: `## comment` lines, the legend, then one line per record.

    `formats` maps a column to a printf format (default `%d` for integer
    arrays, `%.10g` otherwise). NaN is written as `-`.
    """
    formats = dict(formats or {})
    names = list(table)
    arrays = [np.asarray(table[n]) for n in names]
    n = {len(a) for a in arrays}
    if len(n) > 1:
        raise ValueError(
            f"columns of unequal length: {dict(zip(names, map(len, arrays), strict=True))}"
        )
    lines = [f"## {c}" if c else "##" for c in comments]
    lines.append("# " + " ".join(names))
    cols = []
    for name, a in zip(names, arrays, strict=True):
        fmt = formats.get(name)
        if fmt is None:
            fmt = "%d" if np.issubdtype(a.dtype, np.integer) or a.dtype == bool else "%.10g"
        if a.dtype.kind == "f":
            cols.append(["-" if not np.isfinite(v) else fmt % v for v in a.tolist()])
        elif a.dtype.kind in "iub":
            cols.append([fmt % v for v in a.astype(np.int64).tolist()])
        else:
            cols.append([str(v) for v in a.tolist()])
    for rec in zip(*cols, strict=True):
        lines.append(" ".join(rec))
    return "\n".join(lines) + "\n"


def encode(text: str, path: str | Path) -> bytes:
    """The bytes of a vnlog file: gzip-compressed (deterministically, mtime 0) for *.gz."""
    data = text.encode("utf-8")
    if Path(path).suffix == ".gz":
        data = gzip.compress(data, compresslevel=6, mtime=0)
    return data
