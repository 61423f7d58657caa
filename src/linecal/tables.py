"""Every table of the workflow: the paper's Tables 1-5, accuracy_vs_truth, failed_sessions,
mounts, crosscheck.

    rsd_pct([1654.0, 1654.1, ...])                  # eq. 17, percent, sign of the mean kept
    t4 = table4(rows)               # rows: dicts with lens, session, fx_px, u0_px, k1, k2
    t5 = table5(rows, {"6mm": (3.2, 1436), ...})    # lens: (pixel_pitch_um, pixels)
    tables = workflow_tables(calibration_yamls, None, truths, builtin="synthetic")  # [Table, ...]
    write_workflow_tables("results/tables", calibration_yamls, truths=..., failures=...)
    write_table1_tables("out", "reference/zhou2017_table1.csv", 3.2, 1436)  # Tables 4-5
    write_mounts_table("results/tables", mount_calibration_yamls)   # mounts.{csv,md}
    write_crosscheck(calibration_yamls, "results/tables")       # crosscheck.{csv,md}

Table 1 rows are sorted by nominal focal length, lens, session, and hold the
sessions whose paper solve converged (the others are named below the table);
Tables 2 and 3 are the iteration histories (Sections 2.2 and 2.4) of one
session, chosen stably (`choose_iteration_session`: the config's, else the
first built-in one) and named in the title; Tables 4 and 5 group the sessions
by lens (pitch and pixel count from each file's `sensor` block) and name the
lenses they leave out, and why.

A table is a `tableformat.Table`: row dicts plus a column order, written as
CSV and Markdown with a provenance sidecar (`tableformat.write_with_provenance`).
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal import crosscheck, lensmodel, provenance, session
from linecal.errors import LinecalError
from linecal.record import (
    INTRINSICS_HISTORY_COLUMNS,
    JOINT_HISTORY_COLUMNS,
    Calibration,
    finite,
    read_calibration,
    required,
)
from linecal.tableformat import Table, write_with_provenance

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class Column:
    """One column of Table 1, declared once: `name` (the CSV header), `unit`, the paper
    block's field it shows (`source`), its Markdown format (`fmt`) and whether Table 4
    states its relative standard deviation (eq. 17; a Table 1 CSV read in must then have
    it: `rsd`)."""

    name: str
    unit: str
    source: str
    fmt: str
    rsd: bool = False


# Table 1 (the paper's method per session, after lens and session): every place Table 1
# is written, read back (`read_table1_csv`, the reference CSV) or aggregated
# (`table4`) derives from this
TABLE1 = (
    Column("fx_px", "px", "fx_px", "%.1f", rsd=True),
    Column("u0_px", "px", "u0_px", "%.1f", rsd=True),
    *(Column(k, "1", k, "%.4f", rsd=True) for k in lensmodel.EQ15_DISTORTION),
)
TABLE1_KEYS = ("lens", "session")
# Table 5's inputs: eq. 15's parameters, the paper's Section 4.2
TABLE5_INPUTS = ("fx_px", "u0_px", *lensmodel.EQ15_DISTORTION)
TABLE2_COLUMNS = list(INTRINSICS_HISTORY_COLUMNS)
TABLE3_COLUMNS = list(JOINT_HISTORY_COLUMNS)
TABLE5_COLUMNS = ["lens", "focal_um", "principal_point_um", "distortion_um"]
FAILED_COLUMNS = ["session_path", "stage", "file", "problem", "fix"]
ACCURACY_COLUMNS = [
    "lens",
    "session",
    "path",
    "fx_err_px",
    "u0_err_px",
    "k1_err",
    "k2_err",
    "tan_theta0_err",
    "fx_err_um",
    "u0_err_um",
    "distortion_err_px",
    "mrcal_fx_err_px",
    "mrcal_u0_err_px",
    "mrcal_fx_err_sigma",
    "mrcal_u0_err_sigma",
    "mrcal_distortion_err_px",
]

TABLE2_FORMATS = {"fx_px": "%.1f", "tan_theta0": "%.4f", "u0_px": "%.1f"}
TABLE3_FORMATS = {"fx_px": "%.1f", "u0_px": "%.1f", "k1": "%.4f", "k2": "%.4f"}
TABLE5_FORMATS = {c: "%.2f" for c in TABLE5_COLUMNS[1:]}
ACCURACY_FORMATS = {c: "sig3" for c in ACCURACY_COLUMNS[3:]}

T1_TITLE = "Table 1. Calibration results per session"
T4_TITLE = "Table 4. Relative standard deviation (eq. 17), % of the mean"
T5_TITLE = "Table 5. Calibration precision, um (RSD x mean x pixel pitch)"


def table1_columns() -> list[str]:
    """Table 1's header: lens, session, then every declared column (`TABLE1`)."""
    return [*TABLE1_KEYS, *(c.name for c in TABLE1)]


def table1_inputs() -> list[str]:
    """The columns Tables 4-5 need of a Table 1 row (a CSV read in must have them)."""
    need = [c.name for c in TABLE1 if c.rsd]
    return [*TABLE1_KEYS, *need, *(c for c in TABLE5_INPUTS if c not in need)]


def table4_columns() -> list[str]:
    """lens, then `<name>_rsd_pct` of every Table 1 column with `rsd` (fx_px: fx_rsd_pct)."""
    return ["lens", *(f"{c.name.removesuffix('_px')}_rsd_pct" for c in TABLE1 if c.rsd)]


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
        missing = [c for c in table1_inputs() if c not in row]
        if missing:
            raise LinecalError(
                None,
                f"row {i + 1} lacks {', '.join(missing)}",
                f"give every row {', '.join(table1_inputs())}",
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
    """Table 4: per lens, RSD (eq. 17, %) over its sessions of every Table 1 column
    declared with `rsd` (fx, u0, k1, k2)."""
    out = []
    for lens, g in _by_lens(rows).items():
        row = {"lens": lens}
        for c in (c for c in TABLE1 if c.rsd):
            row[c.name.removesuffix("_px") + "_rsd_pct"] = rsd_pct([float(r[c.name]) for r in g])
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
        v = {p: np.array([float(r[p]) for r in g]) for p in TABLE5_INPUTS}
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


# ------------------------------------------------------------- Tables 1-5 -----


def read_table1_csv(path: str | Path) -> list[dict]:
    """Rows of a CSV with Table 1's columns: those Tables 4-5 need (`table1_inputs`), the
    other declared ones where the header has them; extra columns are ignored."""
    path = Path(path)
    units = {c.name: f" ({c.unit})" for c in TABLE1}
    named = ", ".join(f"{c}{units.get(c, '')}" for c in table1_inputs())
    fix = f"give the CSV a header row with {named} and one row per session"
    try:
        text = path.read_text()
    except OSError as e:
        raise LinecalError(path, f"cannot read the file ({e.strerror})", fix) from e
    reader = csv.DictReader(text.splitlines())
    header = reader.fieldnames or []
    missing = [c for c in table1_inputs() if c not in header]
    if missing:
        raise LinecalError(
            path,
            f"missing column(s) {', '.join(missing)} (header: {', '.join(header) or 'none'})",
            fix,
        )
    rows = []
    present = [c.name for c in TABLE1 if c.name in header]
    for lineno, rec in enumerate(reader, start=2):
        if None in rec or any(rec[c] is None for c in (*TABLE1_KEYS, *present)):
            raise LinecalError(path, f"line {lineno}: {len(header)} columns expected", fix)
        row = {"lens": rec["lens"].strip(), "session": rec["session"].strip()}
        if not row["lens"] or not row["session"]:
            raise LinecalError(path, f"line {lineno}: empty lens or session", fix)
        for c in present:
            row[c] = finite(path, f"line {lineno}, column {c}", rec[c])
        rows.append(row)
    if not rows:
        raise LinecalError(path, "no data rows", fix)
    return rows


def paper_tables(
    rows: list[dict], sensors: dict, where=None, left_out: Mapping[str, str] | None = None
) -> list[Table]:
    """Tables 4 and 5 over the lenses with at least two sessions (eq. 17 needs two).

    Their Markdown names every lens left out and why: one session only, or
    `left_out` (lens: reason, e.g. no session's paper solve converged)."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["lens"]] = counts.get(r["lens"], 0) + 1
    why = {
        lens: "one session only (a relative standard deviation needs two)"
        for lens, n in counts.items()
        if n < 2
    }
    why |= {lens: reason for lens, reason in (left_out or {}).items() if lens not in counts}
    notes = [f"Left out: {lens}: {reason}." for lens, reason in why.items()]
    for note in notes:
        LOG.warning("Tables 4-5: %s", note)
    rows = [r for r in rows if counts[r["lens"]] >= 2]
    try:
        t4, t5 = (table4(rows), table5(rows, sensors)) if rows else ([], [])
    except LinecalError as e:
        raise LinecalError(where, e.problem, e.fix) from e
    t4_cols = table4_columns()
    return [
        Table(
            "table4", T4_TITLE, t4_cols, t4, dict.fromkeys(t4_cols[1:], "sig3"), notes=list(notes)
        ),
        Table("table5", T5_TITLE, TABLE5_COLUMNS, t5, TABLE5_FORMATS, notes=list(notes)),
    ]


def sensors_by_lens(cals: Sequence[Calibration]) -> dict[str, tuple[float, int]]:
    """lens: (pixel_pitch_um, pixels); one sensor per lens name, else a LinecalError."""
    out: dict[str, tuple[float, int]] = {}
    first: dict[str, str] = {}
    for c in cals:
        s = (c.pixel_pitch_um, c.pixels)
        if c.lens in out and out[c.lens] != s:
            raise LinecalError(
                c.path,
                f"lens {c.lens} has sensor {s[1]} px x {s[0]} um here but "
                f"{out[c.lens][1]} px x {out[c.lens][0]} um in {first[c.lens]}",
                "give sessions on different sensors different lens names",
            )
        out.setdefault(c.lens, s)
        first.setdefault(c.lens, c.path)
    return out


def _check_unique(cals: Sequence[Calibration]) -> None:
    seen: dict[tuple[str, str], str] = {}
    for c in cals:
        key = (c.lens, c.session)
        if key in seen:
            raise LinecalError(
                c.path,
                f"lens {key[0]} session {key[1]} is also {seen[key]}",
                "give every session of a lens its own session name",
            )
        seen[key] = c.path


@dataclass(frozen=True)
class IterationChoice:
    """Which session's rounds Tables 2-3 show, and why (their title and note say so)."""

    session_path: str | None
    why: str


def choose_iteration_session(
    cals: Sequence[Calibration], requested: str | None = None, builtin: str | None = None
) -> IterationChoice:
    """The session of Tables 2-3: `requested` (config iteration_tables_session) if its
    paper solve converged; else the first converged built-in session (session path under
    `builtin/`, the simulator's folder) in sorted order; else the first converged one.
    Adding a session of one's own never changes the choice while a built-in one exists."""
    solved = sorted(c.session_path for c in cals if c.converged and c.joint_history)
    if requested is not None and requested in solved:
        return IterationChoice(requested, "chosen by config iteration_tables_session")
    prefix = f"{builtin.rstrip('/')}/" if builtin else None
    ours = [p for p in solved if prefix and p.startswith(prefix)]
    pick = (ours or solved or [None])[0]
    if pick is None:
        why = "no session's paper solve converged: no rounds to show"
    elif ours:
        why = "the first built-in session (" + builtin + "/) whose paper solve converged"
    else:
        why = "the first session in sorted order whose paper solve converged"
    if requested is not None:
        why = (
            f"config iteration_tables_session names {requested}, whose paper solve did not "
            f"converge; shown instead: {why}"
        )
    elif pick is not None:
        why += " (config iteration_tables_session: null)"
    return IterationChoice(pick, why)


def iteration_tables(cals: Sequence[Calibration], choice: IterationChoice) -> list[Table]:
    """Tables 2 and 3: the Section 2.2 and 2.4 rounds of the chosen session."""
    it = {c.session_path: c for c in cals}.get(choice.session_path)
    shown = f", session {choice.session_path}" if it is not None else ""
    rounds = (it.intrinsics_history, it.joint_history) if it is not None else ([], [])
    src = [[choice.session_path]] if it is not None else []
    note = [f"Session: {choice.why}."]
    return [
        Table(
            "table2",
            f"Table 2. Section 2.2 iterations (no distortion){shown}",
            TABLE2_COLUMNS,
            rounds[0],
            TABLE2_FORMATS,
            src * len(rounds[0]),
            note,
        ),
        Table(
            "table3",
            f"Table 3. Section 2.4 iterations (with distortion){shown}",
            TABLE3_COLUMNS,
            rounds[1],
            TABLE3_FORMATS,
            src * len(rounds[1]),
            note,
        ),
    ]


def table1_row(c: Calibration) -> dict:
    """One session's Table 1 row: lens, session and every declared column's source field."""
    return {
        "lens": c.lens,
        "session": c.session,
        **{col.name: c.paper[col.source] for col in TABLE1},
    }


def paper_tables_of(cals: Sequence[Calibration], choice: IterationChoice) -> list[Table]:
    """Tables 1-5 of the sessions whose paper solve converged (`cals`: every session,
    sorted as Table 1 lists them); the Markdown names the sessions and lenses left out."""
    solved = [c for c in cals if c.converged]
    left = [c for c in cals if not c.converged]
    rows = [table1_row(c) for c in solved]
    notes = [
        f"Left out: {c.session_path}: the paper's method gave no result "
        f"({c.paper.get('message') or 'did not converge'})."
        for c in left
    ]
    tables = [
        Table(
            "table1",
            T1_TITLE,
            table1_columns(),
            rows,
            {col.name: col.fmt for col in TABLE1},
            [[c.session_path] for c in solved],
            notes,
        )
    ]
    tables += iteration_tables(solved, choice)
    by_lens: dict[str, list[str]] = {}
    for c in solved:
        by_lens.setdefault(c.lens, []).append(c.session_path)
    unsolved = {
        c.lens: "no session's paper solve converged (see Table 1's notes)"
        for c in left
        if c.lens not in by_lens
    }
    for t in paper_tables(rows, sensors_by_lens(solved), left_out=unsolved):
        t.sources = [by_lens[r["lens"]] for r in t.rows]
        tables.append(t)
    return tables


# ------------------------------------------------------- against the truth -----


def read_truth(path: str | Path) -> dict:
    """The generating fx_px, u0_px, k1, k2 and tan_theta0 of a synthetic session (truth.yaml)."""
    path = Path(path)
    doc = session.read_truth(path)
    intr = required(path, doc, "intrinsics")
    out = {
        k: finite(path, f"intrinsics.{k}", required(path, intr, k, "intrinsics."))
        for k in ["fx_px", "u0_px", "k1", "k2"]
    }
    out["tan_theta0"] = finite(path, "tan_theta0", required(path, doc, "tan_theta0"))
    return out


def _intrinsics(block: Mapping) -> tuple[float, float, float, float]:
    return block["fx_px"], block["u0_px"], block["k1"], block["k2"]


def accuracy_row(c: Calibration, truth: Mapping) -> dict:
    """Estimate minus truth of one session: the paper's (NaN if its solve did not
    converge) and, for an OPENCV4 fit, mrcal's, also in units of its sigma."""
    nan = math.nan
    keys = ["fx_px", "u0_px", "k1", "k2", "tan_theta0"]
    e = {k: (c.paper[k] - truth[k]) if c.converged else nan for k in keys}
    row = {
        "lens": c.lens,
        "session": c.session,
        "path": c.session_path,
        "fx_err_px": e["fx_px"],
        "u0_err_px": e["u0_px"],
        "k1_err": e["k1"],
        "k2_err": e["k2"],
        "tan_theta0_err": e["tan_theta0"],
        "fx_err_um": e["fx_px"] * c.pixel_pitch_um,
        "u0_err_um": e["u0_px"] * c.pixel_pitch_um,
        "distortion_err_px": (
            lensmodel.displacement_error_px(c.pixels, _intrinsics(c.paper), _intrinsics(truth))
            if c.converged
            else nan
        ),
    }
    m = c.mrcal
    if m is not None and lensmodel.distortion_of(m) == lensmodel.EQ15_DISTORTION:
        row |= {
            "mrcal_fx_err_px": m["fx_px"] - truth["fx_px"],
            "mrcal_u0_err_px": m["u0_px"] - truth["u0_px"],
            "mrcal_fx_err_sigma": (m["fx_px"] - truth["fx_px"]) / m["fx_sigma_px"],
            "mrcal_u0_err_sigma": (m["u0_px"] - truth["u0_px"]) / m["u0_sigma_px"],
            "mrcal_distortion_err_px": lensmodel.displacement_error_px(
                c.pixels, _intrinsics(m), _intrinsics(truth)
            ),
        }
    return row


# ----------------------------------------------------------- the workflow's -----


def workflow_tables(
    calibrations: Sequence[str | Path],
    iteration_session_path: str | None = None,
    truths: Mapping[str, str | Path] | None = None,
    builtin: str | None = None,
) -> list[Table]:
    """Tables 1-5 (and accuracy_vs_truth) from calibration.yaml files.

    `truths` maps a session path to its truth.yaml (synthetic sessions only):
    the calibration files never carry the truth, only this report reads it.
    A paper solve without a result is none: Tables 1-5 leave the session out
    and say so below the table; accuracy_vs_truth shows the fit alone. Tables
    2-3 show `choose_iteration_session(cals, iteration_session_path, builtin)`. No
    calibration files give empty tables (after a run where every session failed).
    """
    cals = sorted(
        (read_calibration(p) for p in calibrations),
        key=lambda c: (c.nominal_focal_length_mm, c.lens, c.session),
    )
    truths = truths or {}
    truth = {
        c.session_path: read_truth(truths[c.session_path]) for c in cals if c.session_path in truths
    }
    _check_unique(cals)
    if iteration_session_path is not None and iteration_session_path not in {
        c.session_path for c in cals
    }:
        raise LinecalError(
            None,
            f"the iteration session {iteration_session_path} is none of the sessions",
            f"choose one of {', '.join(sorted(c.session_path for c in cals))} "
            "(config iteration_tables_session)",
        )
    tables = paper_tables_of(cals, choose_iteration_session(cals, iteration_session_path, builtin))
    acc = [accuracy_row(c, truth[c.session_path]) for c in cals if c.session_path in truth]
    if acc:
        tables.append(
            Table(
                "accuracy_vs_truth",
                "Estimate minus truth (synthetic sessions)",
                ACCURACY_COLUMNS,
                acc,
                ACCURACY_FORMATS,
                [[r["path"]] for r in acc],
            )
        )
    return tables


def failed_table(failures: Sequence[Mapping]) -> Table:
    """failed_sessions: one row per failed session (its session_path and the first
    failure's stage, file, problem, fix: linecal.workflow.failure.split_calibrations),
    possibly none."""
    return Table(
        "failed_sessions",
        f"Sessions that failed ({len(failures)}); the tables above leave them out",
        FAILED_COLUMNS,
        [dict(f) for f in failures],
        {},
        [[f["session_path"]] for f in failures],
    )


def write_workflow_tables(
    out_dir: str | Path,
    calibrations: Sequence[str | Path],
    iteration_session_path: str | None = None,
    truths: Mapping[str, str | Path] | None = None,
    failures: Sequence[Mapping] = (),
    builtin: str | None = None,
    data_dir: str | None = None,
) -> list[Path]:
    """Every table of the `tables` rule, then all written into `out_dir`; the paths written.

    Nothing is written unless every table was computed. `data_dir`, the data root
    the sessions are under, is recorded in the provenance (the workflow refuses to
    mix two data roots in one results folder).
    """
    tables = workflow_tables(calibrations, iteration_session_path, truths, builtin)
    tables.append(failed_table(failures))
    inputs = {
        "calibrations": list(calibrations),
        "truths": sorted(map(str, (truths or {}).values())),
    }
    settings = {"iteration_session": iteration_session_path}  # the provenance key as before
    settings |= {"data_dir": data_dir} if data_dir is not None else {}
    prov = provenance.record("tables", inputs, settings)
    return write_with_provenance(out_dir, tables, prov)


def write_table1_tables(
    out_dir: str | Path, table1_csv: str | Path, pixel_pitch_um: float, pixels: int
) -> list[Path]:
    """Tables 4 and 5 from a CSV with Table 1's columns, one sensor for every lens."""
    rows = read_table1_csv(table1_csv)
    sensors = {r["lens"]: (float(pixel_pitch_um), int(pixels)) for r in rows}
    tables = paper_tables(rows, sensors, table1_csv)
    config = {"pixel_pitch_um": pixel_pitch_um, "pixels": pixels}
    prov = provenance.record("tables", {"table1_csv": table1_csv}, config)
    return write_with_provenance(out_dir, tables, prov)


# ------------------------------------------------------------------ mounts -----

# the mounts table's columns: its distortion columns are those the mounts' lens models
# free (`mounts_columns`), eq. 15's k1, k2 at the least
MOUNTS_HEAD = ["mount", "sessions", "fx_px", "fx_sigma_px", "u0_px", "u0_sigma_px"]
MOUNTS_TAIL = ["axis_offset_x_mm", "axis_offset_z_mm"]
MOUNTS_FORMATS = {
    "fx_px": "%.3f",
    "fx_sigma_px": "sig3",
    "u0_px": "%.3f",
    "u0_sigma_px": "sig3",
    **dict.fromkeys(lensmodel.OPENCV_DISTORTION, "%.5f"),
    "axis_offset_x_mm": "%.2f",
    "axis_offset_z_mm": "%.2f",
}


def mounts_columns(blocks: Sequence[Mapping]) -> list[str]:
    """MOUNTS_HEAD, every distortion coefficient the blocks' lens models free (eq. 15's
    k1, k2 at the least, in OpenCV's order), MOUNTS_TAIL."""
    ks = {k for b in blocks for k in lensmodel.distortion_of(b)} | set(lensmodel.EQ15_DISTORTION)
    return [*MOUNTS_HEAD, *(k for k in lensmodel.OPENCV_DISTORTION if k in ks), *MOUNTS_TAIL]


def mounts_table(calibrations: Sequence[str | Path]) -> Table:
    """mounts: one row per results/mounts/<id>/calibration.yaml (the joint fit of a
    mount: `linecal.workflow.mounts.fit_mount`), sorted by mount id."""
    rows, sources, blocks = [], [], []
    for path in calibrations:
        doc = session.read_result_yaml(path, "calibration.yaml")
        m = doc.get("mrcal") or {}
        off = doc.get("axis_offset_mm") or [math.nan, math.nan]
        sessions = [str(s) for s in doc.get("sessions") or []]
        rows.append(
            {
                "mount": str((doc.get("mount") or {}).get("id", Path(path).parent.name)),
                "sessions": " ".join(sessions),
                **{k: m.get(k) for k in MOUNTS_HEAD[2:]},
                **{k: m.get(k) for k in lensmodel.distortion_of(m)},
                "axis_offset_x_mm": off[0],
                "axis_offset_z_mm": off[1],
            }
        )
        sources.append(sessions)
        blocks.append(m)
    order = sorted(range(len(rows)), key=lambda i: rows[i]["mount"])
    return Table(
        "mounts",
        "Mounts: one set of intrinsics and one projection-centre offset per mount",
        mounts_columns(blocks),
        [rows[i] for i in order],
        MOUNTS_FORMATS,
        [sources[i] for i in order],
    )


def write_mounts_table(out_dir: str | Path, calibrations: Sequence[str | Path]) -> list[Path]:
    """mounts.csv and mounts.md (with provenance) into `out_dir`; the paths written."""
    prov = provenance.record("mounts_table", {"calibrations": list(calibrations)})
    return write_with_provenance(out_dir, [mounts_table(calibrations)], prov)


# -------------------------------------------------------------- cross-check -----

CROSSCHECK_FORMATS = {c: "%.3f" for c in crosscheck.COLUMNS if c.endswith(("_px", "_sigma", "_mm"))}
CROSSCHECK_FORMATS["cv_worst_sigma"] = "%.2f"
CROSSCHECK_FORMATS.update({"fx_paper_px": "%.2f", "fx_mrcal_px": "%.2f", "edge_u_px": "%.1f"})


def crosscheck_table(rows: list[dict]) -> Table:
    """The crosscheck Table of `rows` (`crosscheck.crosscheck_row`), the flagged ones logged."""
    flagged = [r for r in rows if r["verdict"] != "agree"]
    for r in flagged:
        LOG.warning("%s: %s", r["path"], r["verdict"])
    LOG.info("%d sessions, %d flagged", len(rows), len(flagged))
    return Table(
        "crosscheck",
        f"Paper minus mrcal, in px and in combined sigmas (|diff| > {crosscheck.LIMIT_SIGMA:g} "
        "sigma flagged); the fit's split halves (odd vs even stripes) in sigmas",
        crosscheck.COLUMNS,
        rows,
        CROSSCHECK_FORMATS,
        [[r["path"]] for r in rows],
    )


def write_crosscheck(calibrations: Sequence[str | Path], out_dir: str | Path) -> list[Path]:
    """crosscheck.{csv,md} in `out_dir` from calibration.yaml files; the paths written."""
    rows = sorted(
        (crosscheck.crosscheck_row(read_calibration(c)) for c in calibrations),
        key=lambda r: r["path"],
    )
    prov = provenance.record("crosscheck", {"calibrations": list(calibrations)}, {})
    return write_with_provenance(out_dir, [crosscheck_table(rows)], prov)
