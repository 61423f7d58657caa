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

import hashlib
import io
import math
import re
import sys
import warnings
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from isal import igzip, isal_zlib

from linecal import failresult, fileio
from linecal.errors import LinecalError

# gzip by ISA-L (python-isal): standard gzip streams, faster to write and to read than
# zlib at about the same size (level 3 of its 0-3; measured: docs/benchmarks/history.md)
GZIP_LEVEL = 3
_GZIP_ERRORS = (OSError, EOFError, zlib.error, isal_zlib.error)
_FORMAT_BLOCK = 1 << 15  # records formatted at a time
# Tables from this size on are written and read by linecal._vnlog_kernels (faster;
# measured: docs/benchmarks/history.md) where numba is loaded already (edge extraction
# loads it: rule session's later stages then pay nothing), or where the table is so
# large that loading numba pays for itself; else by Python and numpy.
_COMPILED_MIN_ROWS = 4096
_COMPILED_MIN_CHARS = 1 << 18
_COMPILED_LOAD_ROWS = 1_000_000  # records from which loading numba pays
_COMPILED_LOAD_CHARS = 60 * _COMPILED_LOAD_ROWS  # the same in text (~60 chars a record)
_FIXED_FORMAT = re.compile(r"%\.(\d{1,2})f\Z")
_GENERAL_FORMAT = re.compile(r"%\.(\d{1,2})g\Z")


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
    if text.startswith("\ufeff"):
        raise LinecalError(
            path,
            "the file starts with a byte-order mark (U+FEFF), which hides its legend line",
            "save it as UTF-8 without a BOM (a spreadsheet's 'CSV UTF-8' adds one)",
        )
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
        failure = failresult.from_comments(comments)  # a stage's failure as its result
        if failure is not None:
            raise failresult.refusal(path, failure)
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
        with fileio.open_regular(path) as f:  # a FIFO or a device refused unopened
            text = _text_of(f.read(), path)
    except FileNotFoundError:
        raise LinecalError(path, "file not found", "check the path") from None
    except _GZIP_ERRORS as e:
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
        with fileio.open_regular(path) as f:
            return f.read()
    except (OSError, LinecalError):  # `read` names the problem
        return None


def _text_of(raw: bytes, path: str | Path) -> str:
    """The text of a vnlog file's bytes (gunzipped for *.gz); raises _GZIP_ERRORS or
    UnicodeDecodeError."""
    if Path(path).suffix == ".gz":
        raw = igzip.decompress(raw)
    return raw.decode("utf-8")


def _decoded(raw: bytes | None, path: str | Path) -> str | None:
    """`_text_of`, or None when the file cannot be read (`read` then says why)."""
    if raw is None:
        return None
    try:
        return _text_of(raw, path)
    except (*_GZIP_ERRORS, UnicodeDecodeError):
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
    if _compiled_pays(len(text) >= _COMPILED_MIN_CHARS, len(text) >= _COMPILED_LOAD_CHARS):
        table = _numeric_compiled(text)
        if table is not None:
            return table
    lines = text.splitlines()
    names = _legend_names(lines)
    if names is None:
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


def _legend_names(lines) -> list[str] | None:
    """The column names of the legend, the first '#' line that is not '##' or '#!';
    None without one, with a record before it, or with a name repeated."""
    for line in lines:
        if line[:1] == "#":
            if line[:2] not in ("##", "#!"):
                names = line[1:].split()
                return names if names and len(set(names)) == len(names) else None
        elif line.strip():
            return None  # a record before the legend
    return None


# the line breaks of str.splitlines besides "\n"
_OTHER_BREAKS = re.compile("[\r\x0b\x0c\x1c-\x1e\x85\u2028\u2029]")


def _lines_at_newlines(text: str):
    """text's lines split at '\\n' alone, lazily (the legend is near the start); a line
    holding another of splitlines' breaks comes as "\\0", which no legend or blank
    line is: the caller then takes the reader that splits as splitlines does."""
    start = 0
    while start < len(text):
        end = text.find("\n", start)
        end = len(text) if end < 0 else end
        line = text[start:end]
        yield "\0" if _OTHER_BREAKS.search(line) else line
        start = end + 1


def _numeric_compiled(text: str) -> dict[str, np.ndarray] | None:
    """`_numeric_fast`'s table by linecal._vnlog_kernels.parse_records (the same values:
    both round correctly), or None where the kernel cannot say (then numpy's reader)."""
    names = _legend_names(_lines_at_newlines(text))
    if names is None:
        return None
    from linecal import _vnlog_kernels

    buf = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    guess = max(text.count("\n", 0, 1 << 16) * max(len(text) >> 16, 1), 1024)
    values, rows, ok = _vnlog_kernels.parse_records(buf, len(names), np.empty((guess, len(names))))
    if not ok or rows == 0:
        return None
    return {c: values[:rows, i].copy() for i, c in enumerate(names)}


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
    compiled = _compiled_pays(n_rows >= _COMPILED_MIN_ROWS, n_rows >= _COMPILED_LOAD_ROWS)
    plan = _compiled_plan(fmts, arrays) if compiled else None
    if plan is not None:
        head = "\n".join(lines) + "\n"
        return head + "".join(_compiled_records(arrays, fmts, floats, plan, n_rows))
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


def _compiled_pays(large: bool, huge: bool) -> bool:
    """Whether a table goes through linecal._vnlog_kernels: large enough, and numba
    loaded already or the table huge (the same text and values either way)."""
    return large and ("numba" in sys.modules or huge)


def _compiled_plan(fmts, arrays):
    """(kind, index, decimals) of linecal._vnlog_kernels.format_block for columns all
    `%d` of integers, `%.Nf` or `%.Ng` of floats (N <= 15); None otherwise."""
    kind, index, decimals = [], [], []
    n_int = n_float = 0
    for fmt, a in zip(fmts, arrays, strict=True):
        fixed = _FIXED_FORMAT.match(fmt)
        general = _GENERAL_FORMAT.match(fmt)
        if fmt == "%d" and a.dtype.kind in "iub":
            k, d = 0, 0
        elif fixed and a.dtype.kind == "f" and int(fixed[1]) <= 15:
            k, d = 1, int(fixed[1])
        elif general and a.dtype.kind == "f" and 1 <= int(general[1]) <= 15:
            k, d = 2, int(general[1])  # whole numbers only (others: Python, record by record)
        else:
            return None
        kind.append(k)
        decimals.append(d)
        index.append(n_int if k == 0 else n_float)
        n_int, n_float = (n_int + 1, n_float) if k == 0 else (n_int, n_float + 1)
    return (np.array(kind, np.int64), np.array(index, np.int64), np.array(decimals, np.int64))


def _compiled_records(arrays, fmts, floats, plan, n_rows):
    """The records' text, a block at a time, by the compiled formatter; a record it
    flags (a near-tie of the rounding, a huge value) written by Python's printf."""
    from linecal import _vnlog_kernels

    kind, index, decimals = plan
    kinds = kind.tolist()
    width = _vnlog_kernels.record_width(kinds, decimals.tolist())
    int_cols = [a for a, k in zip(arrays, kinds, strict=True) if k == 0]
    float_cols = [a for a, k in zip(arrays, kinds, strict=True) if k != 0]
    for start in range(0, n_rows, _FORMAT_BLOCK):
        stop = min(start + _FORMAT_BLOCK, n_rows)
        m = stop - start
        ivals = np.empty((m, len(int_cols)), np.int64)
        for j, a in enumerate(int_cols):
            ivals[:, j] = a[start:stop]
        fvals = np.empty((m, len(float_cols)))
        for j, a in enumerate(float_cols):
            fvals[:, j] = a[start:stop]
        buf = np.empty(m * width, np.uint8)
        row_end = np.empty(m, np.int64)
        slow = np.empty(m, np.bool_)
        used = _vnlog_kernels.format_block(fvals, ivals, kind, index, decimals, buf, row_end, slow)
        data = buf[:used].tobytes()
        done = 0
        for r in np.flatnonzero(slow).tolist():
            begin = int(row_end[r - 1]) if r > 0 else 0
            yield data[done:begin].decode("ascii")
            record = [
                a[start + r].item() if a.dtype.kind == "f" else int(a[start + r]) for a in arrays
            ]
            yield _format_fields(record, fmts, floats) + "\n"
            done = int(row_end[r])
        yield data[done:used].decode("ascii")


def _one_field(fmt: str) -> bool:
    """Whether a printf format converts exactly one value (so formats can be joined)."""
    return fmt.replace("%%", "").count("%") == 1 and "*" not in fmt


def _format_fields(record, fmts, floats) -> str:
    return " ".join(
        "-" if is_float and not math.isfinite(v) else fmt % v
        for v, fmt, is_float in zip(record, fmts, floats, strict=True)
    )


def encode(text: str, path: str | Path) -> bytes:
    """The bytes of a vnlog file: gzip-compressed for *.gz (deterministically: mtime 0,
    no name; ISA-L at GZIP_LEVEL, the same bytes for the same text and isal version)."""
    data = text.encode("utf-8")
    if Path(path).suffix == ".gz":
        data = igzip.compress(data, compresslevel=GZIP_LEVEL, mtime=0)
    return data
