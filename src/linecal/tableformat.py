"""The table file format: a Table (rows and a column order) written as CSV and Markdown.

    t = Table("table1", "Table 1. ...", columns, rows, {"fx_px": "%.1f"}, sources)
    t.texts()                                   # {"table1.csv": ..., "table1.md": ...}
    write_with_provenance("results/tables", [t, ...], prov)   # all or nothing, sidecars

CSV keeps ~10 significant digits (`%.10g`); Markdown rounds for reading
(`formats`, per column: a %-format or "sigN", N significant digits). Output is
deterministic; all the files of a call are written together (temporary names,
then renamed), each with a provenance sidecar that lists the sessions behind
every row.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from linecal import provenance
from linecal.fileio import atomic_open


def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.10g}"
    return str(v)


def _sig(v: float, digits: int) -> str:
    """v to `digits` significant digits, trailing zeros kept (-6.10, 0.0438)."""
    if v == 0 or not math.isfinite(v):
        return f"{v:g}"
    s = f"{v:#.{digits}g}"
    return s.rstrip(".") if "e" not in s else s


def _md_cell(v, fmt: str | None) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if fmt is None:
            return f"{v:.6g}"
        if fmt.startswith("sig"):
            return _sig(v, int(fmt[3:]))
        return fmt % v
    return _csv_cell(v).replace("|", "\\|")


def format_csv(columns: Sequence[str], rows: Sequence[Mapping]) -> str:
    """CSV text: header row, then one line per row; floats as %.10g."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_csv_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def format_markdown(
    title: str,
    columns: Sequence[str],
    rows: Sequence[Mapping],
    formats: Mapping[str, str] | None = None,
    notes: Sequence[str] = (),
) -> str:
    """A Markdown pipe table under a `### title` line, `notes` below it (one paragraph each).

    `formats[col]` is a %-format ("%.2f") or "sigN" (N significant digits);
    other floats get %.6g. Numeric columns are right-aligned.
    """
    formats = formats or {}
    cells = [[_md_cell(row.get(c), formats.get(c)) for c in columns] for row in rows]
    numeric = [
        all(
            isinstance(r.get(c), (int, float, np.number)) and not isinstance(r.get(c), bool)
            for r in rows
        )
        and bool(rows)
        for c in columns
    ]
    lines = [
        f"### {title}",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---:" if n else "---" for n in numeric) + "|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    for note in notes:
        lines += ["", note]
    return "\n".join(lines) + "\n"


@dataclass
class Table:
    """One output table: files `<name>.csv` and `<name>.md`."""

    name: str
    title: str
    columns: list[str]
    rows: list[dict]
    formats: dict[str, str] = field(default_factory=dict)
    sources: list[list[str]] = field(default_factory=list)  # per row: the sessions that fed it
    notes: list[str] = field(default_factory=list)  # below the Markdown table: what is left out

    def texts(self) -> dict[str, str]:
        md = format_markdown(self.title, self.columns, self.rows, self.formats, self.notes)
        return {f"{self.name}.csv": format_csv(self.columns, self.rows), f"{self.name}.md": md}


def write_csv(path: str | Path, columns: Sequence[str], rows: Sequence[Mapping]) -> None:
    write_texts({Path(path): format_csv(columns, rows)})


def write_texts(files: Mapping[Path, str]) -> None:
    """Write several files together: all to temporary names first, then all renamed.

    A failure while writing any of them leaves none of them changed.
    """
    with contextlib.ExitStack() as stack:
        handles = [(stack.enter_context(atomic_open(p, "w")), text) for p, text in files.items()]
        for f, text in handles:
            f.write(text)


def write_tables(out_dir: str | Path, tables: Sequence[Table]) -> list[Path]:
    """Write every table as CSV and Markdown into `out_dir`; returns the paths."""
    out_dir = Path(out_dir)
    files = {out_dir / name: text for t in tables for name, text in t.texts().items()}
    write_texts(files)
    return list(files)


def write_with_provenance(
    out_dir: str | Path, tables: Sequence[Table], prov: Mapping
) -> list[Path]:
    """write_tables, then each file's provenance sidecar with the sessions of every row."""
    written = write_tables(out_dir, tables)
    sources = {t.name: t.sources for t in tables}
    for path in written:
        rows = [{"row": i, "sessions": list(src)} for i, src in enumerate(sources[path.stem])]
        provenance.write_sidecar(path, prov, extra={"rows": rows})
    return written
