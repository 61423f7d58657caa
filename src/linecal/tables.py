"""Tables 4 and 5 of the paper (eq. 17 and Section 4.2), and table output.

    rsd_pct([1654.0, 1654.1, ...])                  # eq. 17, percent, sign of the mean kept
    t4 = table4(rows)               # rows: dicts with lens, session, fx_px, u0_px, k1, k2
    t5 = table5(rows, {"6mm": (3.2, 1436), ...})    # lens: (pixel_pitch_um, pixels)
    write_tables(out_dir, [Table("table4", "Table 4 ...", TABLE4_COLUMNS, t4, TABLE4_FORMATS)])

A table is a list of row dicts plus a column order. CSV keeps ~10 significant
digits (`%.10g`); Markdown rounds for reading (`formats`, per column). Output
is deterministic and written atomically.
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

from linecal.errors import LinecalError
from linecal.fileio import atomic_open

TABLE1_COLUMNS = ["lens", "session", "fx_px", "u0_px", "k1", "k2"]
TABLE4_COLUMNS = ["lens", "fx_rsd_pct", "u0_rsd_pct", "k1_rsd_pct", "k2_rsd_pct"]
TABLE5_COLUMNS = ["lens", "focal_um", "principal_point_um", "distortion_um"]

TABLE1_FORMATS = {"fx_px": "%.1f", "u0_px": "%.1f", "k1": "%.4f", "k2": "%.4f"}
TABLE4_FORMATS = {c: "sig3" for c in TABLE4_COLUMNS[1:]}
TABLE5_FORMATS = {c: "%.2f" for c in TABLE5_COLUMNS[1:]}

_PARAMS = ["fx_px", "u0_px", "k1", "k2"]


def rsd_pct(values) -> float:
    """Eq. 17: RSD = S / mean x 100, S the sample (n - 1) standard deviation.

    The sign of the mean is kept (the paper prints k1's RSD as -2.29).
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        raise LinecalError(
            None,
            f"eq. 17 needs at least 2 values, got {v.size}",
            "calibrate at least 2 sessions per lens",
        )
    mean = float(np.mean(v))
    if mean == 0.0:
        raise LinecalError(
            None, "the mean is 0: the relative standard deviation is undefined", "check the values"
        )
    return float(np.std(v, ddof=1) / mean * 100.0)


def _by_lens(rows: Sequence[Mapping]) -> dict[str, list[Mapping]]:
    """Rows grouped by lens, in order of first appearance; >= 2 sessions each."""
    groups: dict[str, list[Mapping]] = {}
    for i, row in enumerate(rows):
        missing = [c for c in TABLE1_COLUMNS if c not in row]
        if missing:
            raise LinecalError(
                None,
                f"row {i + 1} lacks {', '.join(missing)}",
                f"give every row {', '.join(TABLE1_COLUMNS)}",
            )
        groups.setdefault(str(row["lens"]), []).append(row)
    if not groups:
        raise LinecalError(None, "no sessions", "give Table 1 rows (one per session)")
    for lens, g in groups.items():
        if len(g) < 2:
            raise LinecalError(
                None,
                f"lens {lens} has only {len(g)} session: the relative "
                "standard deviation (eq. 17) needs at least 2",
                f"calibrate lens {lens} in at least 2 sessions, or leave it out",
            )
    return groups


def table4(rows: Sequence[Mapping]) -> list[dict]:
    """Table 4: per lens, RSD (eq. 17, %) of fx, u0, k1, k2 over its sessions."""
    out = []
    for lens, g in _by_lens(rows).items():
        row = {"lens": lens}
        for p in _PARAMS:
            row[p.removesuffix("_px") + "_rsd_pct"] = rsd_pct([float(r[p]) for r in g])
        out.append(row)
    return out


def table5(rows: Sequence[Mapping], sensor_by_lens: Mapping[str, tuple[float, int]]) -> list[dict]:
    """Table 5: calibration precision in um per lens.

    focal_um, principal_point_um: RSD x mean x pixel pitch (Section 4.2), i.e.
    the sample standard deviation of fx, u0 in um.

    distortion_um: the paper's "largest deviation caused by the distortion
    parameters within their RSD range", read as: k1 and k2 each moved
    independently by +-1 sample standard deviation (RSD x mean); the
    displacement change fx (dk1 x^3 + dk2 x^5) at its largest over the sign
    combinations and over the sensor's field x in [(-0.5 - u0)/fx,
    (pixels - 0.5 - u0)/fx] (mean fx, u0), times the pitch. With matched
    signs that is fx (s_k1 |x|^3 + s_k2 |x|^5) at the field end farther from
    u0. On the paper's Table 1 this gives 4.17, 5.79, 0.68 um where the paper
    prints 1.9, 2.4, 1.8. No reading we tried reproduces all three: k1 alone
    1.36/2.61/0.43; root-sum-square over a field +-N/2 about u0 1.89/2.19/0.17;
    the spread of the sessions' actual curves 1.56/0.83/0.54. Only the focal
    and principal-point rows are checked against the paper.
    """
    out = []
    for lens, g in _by_lens(rows).items():
        if lens not in sensor_by_lens:
            raise LinecalError(
                None,
                f"no sensor (pixel pitch, pixels) for lens {lens}",
                "give the pixel pitch and pixel count of every lens's sensor",
            )
        pitch_um, pixels = sensor_by_lens[lens]
        v = {p: np.array([float(r[p]) for r in g]) for p in _PARAMS}
        sd = {p: float(np.std(a, ddof=1)) for p, a in v.items()}
        fx, u0 = float(np.mean(v["fx_px"])), float(np.mean(v["u0_px"]))
        x_far = max(abs((-0.5 - u0) / fx), abs((pixels - 0.5 - u0) / fx))
        dist_px = fx * (sd["k1"] * x_far**3 + sd["k2"] * x_far**5)
        out.append(
            {
                "lens": lens,
                "focal_um": sd["fx_px"] * pitch_um,
                "principal_point_um": sd["u0_px"] * pitch_um,
                "distortion_um": dist_px * pitch_um,
            }
        )
    return out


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
) -> str:
    """A Markdown pipe table under a `### title` line.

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

    def texts(self) -> dict[str, str]:
        return {
            f"{self.name}.csv": format_csv(self.columns, self.rows),
            f"{self.name}.md": format_markdown(self.title, self.columns, self.rows, self.formats),
        }


def write_csv(path: str | Path, columns: Sequence[str], rows: Sequence[Mapping]) -> None:
    write_texts({Path(path): format_csv(columns, rows)})


def write_markdown(
    path: str | Path,
    title: str,
    columns: Sequence[str],
    rows: Sequence[Mapping],
    formats: Mapping[str, str] | None = None,
) -> None:
    write_texts({Path(path): format_markdown(title, columns, rows, formats)})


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
