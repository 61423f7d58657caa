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
import hashlib
import io
import math
import re
import warnings
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from linecal.errors import LinecalError

GZIP_LEVEL = 4
_FORMAT_BLOCK = 1 << 15  # records formatted at a time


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
    a LinecalError naming the file and the line. A file of plain decimal
    numbers is parsed in one pass by numpy (`_numeric_fast`); anything else,
    and every error, goes through `read`, which names the offending line.

    The file is read every time; its parse is kept for the last few files of
    this process by a digest of their bytes (`_PARSED`): a second stage of the
    same process reading the same bytes (rule session: solve_paper, then
    fit_mrcal, each reading observations.vnl.gz) gets the same arrays without
    parsing them again.
    """
    raw = _read_bytes(path)
    key = None if raw is None else (hashlib.blake2b(raw).digest(), Path(path).suffix)
    table = _PARSED.get(key) if key is not None else None
    if table is None:
        table = _numeric_fast(_decoded(raw, path))
        if table is not None and key is not None:
            _PARSED[key] = table
            while len(_PARSED) > _PARSED_FILES:
                _PARSED.pop(next(iter(_PARSED)))
    if table is not None and set(columns) <= set(table):
        return {c: table[c].copy() for c in columns}
    return _numeric_slow(path, columns)


# the parsed columns of the last files read_numeric parsed, by a digest of their bytes
_PARSED: dict = {}
_PARSED_FILES = 4


def _read_bytes(path: str | Path) -> bytes | None:
    try:
        return Path(path).read_bytes()
    except OSError:
        return None


def _decoded(raw: bytes | None, path: str | Path) -> str | None:
    """The text of a vnlog file's bytes, or None when it cannot be read (`read` then
    says why)."""
    if raw is None:
        return None
    try:
        if Path(path).suffix == ".gz":
            raw = gzip.decompress(raw)
        return raw.decode("utf-8")
    except (EOFError, zlib.error, UnicodeDecodeError, OSError):
        return None


# characters of a record that numpy and Python parse alike (plain decimal numbers)
_NOT_PLAIN = re.compile(r"[^0-9eE.+\- \t\n]")
_EMPTY_FIELD = re.compile(r"(?<![^ \t\n])-(?![^ \t\n])")  # vnlog's '-' alone


def _numeric_fast(text: str | None) -> dict[str, np.ndarray] | None:
    """Every column of well-formed text in one numpy pass; None: use the checking reader.

    Taken only when the legend comes before every record and names each column
    once, every record holds plain decimal numbers ('-' for empty) and as many
    fields as the legend: then the values are those `_numeric_slow` gives
    (both parse with correct rounding).
    """
    if text is None:
        return None
    lines = text.splitlines()
    names = None
    for line in lines:
        if line[:1] == "#":
            if line[:2] not in ("##", "#!"):
                names = line[1:].split()
                break
        elif line.strip():
            return None  # a record before the legend
    if not names or len(set(names)) != len(names):
        return None
    body = "\n".join([line for line in lines if line[:1] != "#"])
    if not body.strip() or _NOT_PLAIN.search(body):
        return None
    # a number never ends in '-': only a '-' before a space, tab, newline or the end
    # can be an empty field (a cheap test first: the substitution is slow)
    if body.endswith("-") or any(f"-{ws}" in body for ws in " \t\n"):
        body = _EMPTY_FIELD.sub("nan", body)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # e.g. "input contained no data"
            values = np.loadtxt(io.StringIO(body), dtype=float, comments=None, ndmin=2)
    except (ValueError, UserWarning):
        return None
    if values.shape[1] != len(names):
        return None
    return {c: values[:, i].copy() for i, c in enumerate(names)}


def _numeric_slow(path: str | Path, columns: Sequence[str]) -> dict[str, np.ndarray]:
    """`read_numeric` through `read`: checks every record, names the line of a bad field."""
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
    arrays, `%.10g` otherwise). NaN is written as `-`. Each record is one
    `%` of a whole-row format (the values formatted as by each column's own
    format); records holding a non-finite value are formatted field by field.
    Records are formatted in blocks, so the Python objects of a block at a time
    are alive, not those of a 240k-record table.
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
    fmts, floats = [], []
    for name, a in zip(names, arrays, strict=True):
        fmt = formats.get(name)
        if fmt is None:
            fmt = "%d" if np.issubdtype(a.dtype, np.integer) or a.dtype == bool else "%.10g"
        fmts.append(fmt if a.dtype.kind in "fiub" else "%s")
        floats.append(a.dtype.kind == "f")
    row = " ".join(fmts) if all(_one_field(f) for f in fmts) else None
    n_rows = n.pop() if n else 0
    for start in range(0, n_rows, _FORMAT_BLOCK):
        block = [a[start : start + _FORMAT_BLOCK] for a in arrays]
        finite = np.ones(len(block[0]), bool)
        cols = []
        for a in block:
            if a.dtype.kind == "f":
                cols.append(a.tolist())
                finite &= np.isfinite(a)
            elif a.dtype.kind in "iub":
                cols.append(a.astype(np.int64).tolist())
            else:
                cols.append([str(v) for v in a.tolist()])
        records = zip(*cols, strict=True)
        if row is None:
            lines += [_format_fields(r, fmts, floats) for r in records]
        elif finite.all():
            lines += map(row.__mod__, records)
        else:
            lines += [
                row % r if ok else _format_fields(r, fmts, floats)
                for r, ok in zip(records, finite.tolist(), strict=True)
            ]
    return "\n".join(lines) + "\n"


def _one_field(fmt: str) -> bool:
    """Whether a printf format converts exactly one value (so formats can be joined)."""
    return fmt.replace("%%", "").count("%") == 1 and "*" not in fmt


def _format_fields(record, fmts, floats) -> str:
    return " ".join(
        "-" if is_float and not math.isfinite(v) else fmt % v
        for v, fmt, is_float in zip(record, fmts, floats, strict=True)
    )


def encode(text: str, path: str | Path) -> bytes:
    """The bytes of a vnlog file: gzip-compressed (deterministically, mtime 0) for *.gz.

    Level 4: on observation and residual tables it measured 3 times faster than
    level 6 for files 7 % larger (level 1: 6 times faster, 20 % larger).
    """
    data = text.encode("utf-8")
    if Path(path).suffix == ".gz":
        data = gzip.compress(data, compresslevel=GZIP_LEVEL, mtime=0)
    return data
