"""Make the paper's tables from calibration results.

By hand, from any CSV with Table 1's columns (lens, session, fx_px, u0_px, k1, k2),
one sensor for all lenses:

    python scripts/make_tables.py --table1 reference/zhou2017_table1.csv --out DIR \\
        --pixel-pitch-um 3.2 --pixels 1436
    # writes DIR/table4.{csv,md} and DIR/table5.{csv,md}

Workflow mode, from per-session calibration.yaml files (the solve stage's output):

    python scripts/make_tables.py --calibration results/*/calibration.yaml --out DIR \\
        [--iteration-session synthetic/06mm/s01]
    # writes DIR/table1..table5.{csv,md}, and accuracy_vs_truth.{csv,md} when any
    # session carries a `truth:` block

Table 1 rows are sorted by nominal focal length, lens, session; Tables 2 and 3
are the iteration histories of one session (`--iteration-session`, default the
first session_path in sorted order); Table 5 takes pitch and pixel count per
lens from the files' `sensor` blocks. Nothing is written unless every table
was computed; then all files are renamed into place together.

Under Snakemake (a `script:` rule): input `calibrations` (list) or `table1`;
params `iteration_session`, `pixel_pitch_um`, `pixels` (all optional); every
output in one folder, which is taken from the first output.
"""

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from linecal import provenance, session
from linecal.errors import LinecalError
from linecal.paper import displacement_px
from linecal.tables import (
    TABLE1_COLUMNS,
    TABLE1_FORMATS,
    TABLE4_COLUMNS,
    TABLE4_FORMATS,
    TABLE5_COLUMNS,
    TABLE5_FORMATS,
    Table,
    table4,
    table5,
    write_tables,
)
from linecal.workflow import stage

TABLE2_COLUMNS = ["iteration", "fx_px", "tan_theta0", "u0_px"]
TABLE3_COLUMNS = ["iteration", "fx_px", "u0_px", "k1", "k2"]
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
ACCURACY_FORMATS = {c: "sig3" for c in ACCURACY_COLUMNS[3:]}

T4_TITLE = "Table 4. Relative standard deviation (eq. 17), % of the mean"
T5_TITLE = "Table 5. Calibration precision, um (RSD x mean x pixel pitch)"


def _number(path, where: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x):
        raise LinecalError(
            path, f"{where}: {value!r} is not a finite number", "write a plain decimal number there"
        )
    return x


def read_table1_csv(path: str | Path) -> list[dict]:
    """Rows of a CSV with Table 1's columns (extra columns are ignored)."""
    path = Path(path)
    fix = f"give the CSV a header row with {', '.join(TABLE1_COLUMNS)} and one row per session"
    try:
        text = path.read_text()
    except OSError as e:
        raise LinecalError(path, f"cannot read the file ({e.strerror})", fix) from e
    reader = csv.DictReader(text.splitlines())
    header = reader.fieldnames or []
    missing = [c for c in TABLE1_COLUMNS if c not in header]
    if missing:
        raise LinecalError(
            path,
            f"missing column(s) {', '.join(missing)} (header: {', '.join(header) or 'none'})",
            fix,
        )
    rows = []
    for lineno, rec in enumerate(reader, start=2):
        if None in rec or any(rec[c] is None for c in TABLE1_COLUMNS):
            raise LinecalError(path, f"line {lineno}: {len(header)} columns expected", fix)
        row = {"lens": rec["lens"].strip(), "session": rec["session"].strip()}
        if not row["lens"] or not row["session"]:
            raise LinecalError(path, f"line {lineno}: empty lens or session", fix)
        for c in TABLE1_COLUMNS[2:]:
            row[c] = _number(path, f"line {lineno}, column {c}", rec[c])
        rows.append(row)
    if not rows:
        raise LinecalError(path, "no data rows", fix)
    return rows


def _get(path, block: dict, key: str, where: str):
    if not isinstance(block, dict) or key not in block:
        raise LinecalError(
            path,
            f"no {where}{key}",
            "regenerate the file with the solve stage (calibration.yaml format 1)",
        )
    return block[key]


def read_calibration(path: str | Path) -> dict:
    """The fields of one calibration.yaml that the tables use, validated."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as e:
        raise LinecalError(path, f"cannot read the file ({e.strerror})", "check the path") from e
    except yaml.YAMLError as e:
        raise LinecalError(
            path, f"not valid YAML ({e})", "regenerate it with the solve stage"
        ) from e
    if not isinstance(doc, dict) or doc.get("format") != 1:
        raise LinecalError(
            path,
            "not a calibration.yaml of format 1",
            "pass the solve stage's calibration.yaml files",
        )
    sensor = _get(path, doc, "sensor", "")
    paper = _get(path, doc, "paper", "")
    hist = _get(path, paper, "history", "paper.")
    cal = {
        "file": str(path),
        "session_path": str(_get(path, doc, "session_path", "")),
        "lens": str(_get(path, doc, "lens", "")),
        "session": str(_get(path, doc, "session", "")),
        "nominal_focal_length_mm": _number(
            path, "nominal_focal_length_mm", _get(path, doc, "nominal_focal_length_mm", "")
        ),
        "pixel_pitch_um": _number(
            path, "sensor.pixel_pitch_um", _get(path, sensor, "pixel_pitch_um", "sensor.")
        ),
        "pixels": int(_number(path, "sensor.pixels", _get(path, sensor, "pixels", "sensor."))),
    }
    for k in ["fx_px", "u0_px", "k1", "k2", "tan_theta0"]:
        cal[k] = _number(path, f"paper.{k}", _get(path, paper, k, "paper."))
    cal["converged"] = bool(paper.get("converged", True))
    m = doc.get("mrcal")
    if isinstance(m, dict):
        cal["mrcal"] = {
            k: _number(path, f"mrcal.{k}", _get(path, m, k, "mrcal."))
            for k in ["fx_px", "u0_px", "k1", "k2", "fx_sigma_px", "u0_sigma_px"]
        }
        cal["mrcal"]["lensmodel"] = str(m.get("lensmodel"))
    for name, cols in [("intrinsics", TABLE2_COLUMNS), ("joint", TABLE3_COLUMNS)]:
        rows = _get(path, hist, name, "paper.history.")
        if not isinstance(rows, list) or not rows:
            raise LinecalError(
                path,
                f"paper.history.{name} is not a non-empty list",
                "regenerate the file with the solve stage",
            )
        cal[name] = [
            {
                c: (int if c == "iteration" else float)(
                    _number(
                        path, f"paper.history.{name}[{i}].{c}", _get(path, r, c, f"{name}[{i}].")
                    )
                )
                for c in cols
            }
            for i, r in enumerate(rows)
        ]
    return cal


def _sensor_by_lens(cals: Sequence[dict]) -> dict[str, tuple[float, int]]:
    out: dict[str, tuple[float, int]] = {}
    first: dict[str, str] = {}
    for c in cals:
        s = (c["pixel_pitch_um"], c["pixels"])
        if c["lens"] in out and out[c["lens"]] != s:
            raise LinecalError(
                c["file"],
                f"lens {c['lens']} has sensor {s[1]} px x {s[0]} um "
                f"here but {out[c['lens']][1]} px x {out[c['lens']][0]} um in "
                f"{first[c['lens']]}",
                "give sessions on different sensors different lens names",
            )
        out.setdefault(c["lens"], s)
        first.setdefault(c["lens"], c["file"])
    return out


def _paper_tables(rows: list[dict], sensors: dict, where) -> list[Table]:
    """Tables 4 and 5 over the lenses with at least two sessions (eq. 17 needs two)."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["lens"]] = counts.get(r["lens"], 0) + 1
    single = [lens for lens, n in counts.items() if n < 2]
    if single:
        print(
            f"make_tables: Tables 4-5 leave out {', '.join(single)}: one session only "
            "(a relative standard deviation needs two)",
            file=sys.stderr,
        )
    rows = [r for r in rows if counts[r["lens"]] >= 2]
    try:
        t4, t5 = (table4(rows), table5(rows, sensors)) if rows else ([], [])
    except LinecalError as e:
        raise LinecalError(where, e.problem, e.fix) from e
    return [
        Table("table4", T4_TITLE, TABLE4_COLUMNS, t4, TABLE4_FORMATS),
        Table("table5", T5_TITLE, TABLE5_COLUMNS, t5, TABLE5_FORMATS),
    ]


def read_truth(path: str | Path) -> dict:
    """The generating intrinsics of a synthetic session (its truth.yaml)."""
    path = Path(path)
    doc = session.read_truth(path)
    intr = _get(path, doc, "intrinsics", "")
    out = {
        k: _number(path, f"intrinsics.{k}", _get(path, intr, k, "intrinsics."))
        for k in ["fx_px", "u0_px", "k1", "k2"]
    }
    out["tan_theta0"] = _number(path, "tan_theta0", _get(path, doc, "tan_theta0", ""))
    return out


def workflow_tables(
    calibrations: Sequence[str | Path],
    iteration_session: str | None = None,
    truths: dict[str, str | Path] | None = None,
) -> list[Table]:
    """Tables 1-5 (and accuracy_vs_truth) from calibration.yaml files.

    `truths` maps a session path to its truth.yaml (synthetic sessions only):
    the calibration files never carry the truth, only this report reads it.
    """
    cals = [read_calibration(p) for p in calibrations]
    for c in cals:
        if truths and c["session_path"] in truths:
            c["truth"] = read_truth(truths[c["session_path"]])
    if not cals:
        raise LinecalError(None, "no calibration files", "pass --calibration FILE [FILE ...]")
    seen: dict[tuple[str, str], str] = {}
    for c in cals:
        key = (c["lens"], c["session"])
        if key in seen:
            raise LinecalError(
                c["file"],
                f"lens {key[0]} session {key[1]} is also {seen[key]}",
                "give every session of a lens its own session name",
            )
        seen[key] = c["file"]
    cals.sort(key=lambda c: (c["nominal_focal_length_mm"], c["lens"], c["session"]))
    all_cals = cals
    # a paper solve that did not converge (allowed only outside Section 3.3's range)
    # is no result: Tables 1-5 leave it out; accuracy_vs_truth shows the fit alone
    cals = [c for c in cals if c["converged"]]
    if not cals:
        raise LinecalError(
            None,
            "no session's paper solve converged",
            "see each session's paper.yaml message; Tables 1-5 need at least one",
        )
    rows = [{k: c[k] for k in TABLE1_COLUMNS} for c in cals]
    tables = [
        Table(
            "table1",
            "Table 1. Calibration results per session",
            TABLE1_COLUMNS,
            rows,
            TABLE1_FORMATS,
        )
    ]
    by_path = {c["session_path"]: c for c in cals}
    chosen = iteration_session if iteration_session is not None else sorted(by_path)[0]
    if chosen not in by_path:
        raise LinecalError(
            None,
            f"--iteration-session {chosen} is none of the sessions",
            f"choose one of {', '.join(sorted(by_path))}",
        )
    it = by_path[chosen]
    tables.append(
        Table(
            "table2",
            f"Table 2. Section 2.2 iterations (no distortion), {chosen}",
            TABLE2_COLUMNS,
            it["intrinsics"],
            TABLE2_FORMATS,
        )
    )
    tables.append(
        Table(
            "table3",
            f"Table 3. Section 2.4 iterations (with distortion), {chosen}",
            TABLE3_COLUMNS,
            it["joint"],
            TABLE3_FORMATS,
        )
    )
    tables[0].sources = [[c["session_path"]] for c in cals]
    for t in tables[1:]:
        t.sources = [[chosen]] * len(t.rows)
    by_lens: dict[str, list[str]] = {}
    for c in cals:
        by_lens.setdefault(c["lens"], []).append(c["session_path"])
    for t in _paper_tables(rows, _sensor_by_lens(cals), None):
        t.sources = [by_lens[r["lens"]] for r in t.rows]
        tables.append(t)
    acc = []
    for c in all_cals:
        if "truth" not in c:
            continue
        t, pitch = c["truth"], c["pixel_pitch_um"]
        nan = float("nan")  # a paper solve that did not converge has no estimate
        e = {
            k: (c[k] - t[k]) if c["converged"] else nan
            for k in ["fx_px", "u0_px", "k1", "k2", "tan_theta0"]
        }
        u_field = np.linspace(0, c["pixels"] - 1, 201)
        d_true = displacement_px(u_field, t["fx_px"], t["u0_px"], t["k1"], t["k2"])

        def distortion_err(fx, u0, k1, k2, u=u_field, truth=d_true):
            """Largest error of the distortion displacement over the sensor, px."""
            return float(np.max(np.abs(displacement_px(u, fx, u0, k1, k2) - truth)))

        m = c.get("mrcal")
        mrcal_err = {}
        if m is not None and m["lensmodel"] == "LENSMODEL_OPENCV4":
            mrcal_err = {
                "mrcal_fx_err_px": m["fx_px"] - t["fx_px"],
                "mrcal_u0_err_px": m["u0_px"] - t["u0_px"],
                "mrcal_fx_err_sigma": (m["fx_px"] - t["fx_px"]) / m["fx_sigma_px"],
                "mrcal_u0_err_sigma": (m["u0_px"] - t["u0_px"]) / m["u0_sigma_px"],
                "mrcal_distortion_err_px": distortion_err(m["fx_px"], m["u0_px"], m["k1"], m["k2"]),
            }
        acc.append(
            {
                "lens": c["lens"],
                "session": c["session"],
                "path": c["session_path"],
                "fx_err_px": e["fx_px"],
                "u0_err_px": e["u0_px"],
                "k1_err": e["k1"],
                "k2_err": e["k2"],
                "tan_theta0_err": e["tan_theta0"],
                "fx_err_um": e["fx_px"] * pitch,
                "u0_err_um": e["u0_px"] * pitch,
                "distortion_err_px": (
                    distortion_err(c["fx_px"], c["u0_px"], c["k1"], c["k2"])
                    if c["converged"]
                    else nan
                ),
                **mrcal_err,
            }
        )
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


def run(
    out_dir: str | Path,
    table1_csv: str | Path | None = None,
    calibrations: Sequence[str | Path] = (),
    iteration_session: str | None = None,
    pixel_pitch_um: float | None = None,
    pixels: int | None = None,
    truths: dict[str, str | Path] | None = None,
    failures: Sequence[dict] | None = None,
) -> list[Path]:
    """Compute every table, then write them all into `out_dir`; returns the paths written.

    With `failures` (workflow mode: the failure records of the sessions that did
    not make it, possibly none) `failed_sessions.{csv,md}` lists them.
    """
    if (table1_csv is None) == (not calibrations):
        raise LinecalError(
            None,
            "give either a Table 1 CSV or calibration files, not both",
            "use --table1 CSV or --calibration FILE [FILE ...]",
        )
    if table1_csv is not None:
        if pixel_pitch_um is None or pixels is None:
            raise LinecalError(
                table1_csv,
                "Table 5 needs the sensor, which a CSV does not carry",
                "pass --pixel-pitch-um and --pixels",
            )
        rows = read_table1_csv(table1_csv)
        sensors = {r["lens"]: (float(pixel_pitch_um), int(pixels)) for r in rows}
        tables = _paper_tables(rows, sensors, table1_csv)
    else:
        tables = workflow_tables(calibrations, iteration_session, truths)
    if failures is not None:
        tables.append(
            Table(
                "failed_sessions",
                f"Sessions that failed ({len(failures)}); the tables above leave them out",
                FAILED_COLUMNS,
                list(failures),
                {},
                [[f["session_path"]] for f in failures],
            )
        )
    if table1_csv is not None:
        inputs = {"table1_csv": table1_csv}
        config = {"pixel_pitch_um": pixel_pitch_um, "pixels": pixels}
    else:
        inputs = {
            "calibrations": list(calibrations),
            "truths": sorted(map(str, (truths or {}).values())),
        }
        config = {"iteration_session": iteration_session}
    prov = provenance.record("tables", inputs, config)
    written = write_tables(out_dir, tables)
    sources = {t.name: t.sources for t in tables}
    for path in written:
        rows = [{"row": i, "sessions": list(src)} for i, src in enumerate(sources[path.stem])]
        provenance.write_sidecar(path, prov, extra={"rows": rows})
    return written


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--table1", type=Path, help="CSV with lens, session, fx_px, u0_px, k1, k2")
    src.add_argument("--calibration", type=Path, nargs="+", help="per-session calibration.yaml")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--iteration-session", help="session_path for Tables 2 and 3")
    p.add_argument("--pixel-pitch-um", type=float, help="pixel pitch (with --table1)")
    p.add_argument("--pixels", type=int, help="sensor pixel count (with --table1)")
    p.add_argument(
        "--truth-dir",
        type=Path,
        help="data root: DIR/<session_path>/truth.yaml, where present, gives accuracy_vs_truth",
    )
    a = p.parse_args(argv)
    truths = None
    if a.truth_dir is not None and a.calibration:
        paths = {}
        for c in a.calibration:
            sp = read_calibration(c)["session_path"]
            if (a.truth_dir / sp / "truth.yaml").is_file():
                paths[sp] = a.truth_dir / sp / "truth.yaml"
        truths = paths
    try:
        paths = run(
            a.out,
            a.table1,
            a.calibration or (),
            a.iteration_session,
            a.pixel_pitch_um,
            a.pixels,
            truths,
        )
    except LinecalError as e:
        print(f"make_tables: {e}", file=sys.stderr)
        return 1
    for path in paths:
        print(path)
    return 0


def snakemake_main(smk) -> int:
    truths = dict(zip(smk.params.truth_sessions, smk.input.truths, strict=True))
    stage.start("tables", stage.snakemake_log(smk))
    return stage.main_guard(
        lambda: run(
            Path(smk.output[0]).parent,
            calibrations=list(smk.input.calibrations),
            iteration_session=smk.params.iteration_session,
            truths=truths,
            failures=stage.read_failures(smk.params.failed_dir, smk.params.sessions),
        ),
        "tables",
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
