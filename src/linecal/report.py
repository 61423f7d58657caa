"""The HTML views of `snakemake --report`: every table as a page titled as the paper's,
and the landing overview (per lens: fx and u0 with their uncertainty, the verdicts, the
failures). They are views of what exists under results/, remade each time the report is.

    write_report_pages("results", sessions, "results/report")
        -> results/report/overview.html            (a fragment: the report's landing page)
           results/report/tables/<name>.html       (one page per results/tables/<name>.md,
                                                    sessions.html, drift.html)
    lens_summary([session_row(p) for p in calibration_yamls])   # the per-lens numbers

A table page renders results/tables/<name>.md (its heading, table and notes)
under the paper's title ("Table 4: relative standard deviations, %"). The
overview reads each session's calibration.yaml (the answer of record, as the
certificates state it: linecal.certificate), and results/tables/
failed_sessions.csv; a session of the data with neither is listed as not
computed yet. Each lens label's drift (results/drift/<label>/drift.json, rule
drift) is on the landing page and its own page. Every page gets a provenance
sidecar, so the audit checks them.
"""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from linecal import crosscheck, fileio, provenance, session
from linecal.certificate import COVERAGE_K, Result, answer_of_record, expanded
from linecal.errors import LinecalError
from linecal.htmlpage import (
    STYLE,
    WIDE_TABLES,
    esc,
    markdown_html,
    page,
    table_html,
    verdict_html,
)
from linecal.record import read_calibration

# results/tables/<name>: (label, title after the paper's captions), in the report's order
TABLE_TITLES = {
    "table1": ("Table 1", "repeated calibration results"),
    "table2": ("Table 2", "iterative process of the internal parameters (Section 2.2)"),
    "table3": (
        "Table 3",
        "iterative process of the internal and distortion parameters (Section 2.4)",
    ),
    "table4": ("Table 4", "relative standard deviations, %"),
    "table5": ("Table 5", "calibration accuracy, um"),
    "crosscheck": ("Cross-check", "the paper's method against the generalised fit, per session"),
    "accuracy_vs_truth": ("Accuracy", "estimate minus truth, synthetic sessions"),
    "failed_sessions": ("Failed sessions", "file, problem and fix of each"),
    "mounts": ("Mounts", "one intrinsics set per camera mount"),
}
# the pages of the report itself (not of results/tables)
PAGE_TITLES = {
    "sessions": ("Sessions", "the answer of record of every session, k = 2"),
    "drift": ("Drift", "each lens over its sessions' captured dates, k = 2"),
}
PAGE_NAMES = [*PAGE_TITLES, *TABLE_TITLES]  # results/report/tables/<name>.html


def table_title(name: str) -> str:
    label, title = {**TABLE_TITLES, **PAGE_TITLES}[name]
    return f"{label}: {title}"


def table_page(name: str, markdown: str) -> str:
    """The page of one table: the paper's title, then the table's Markdown rendered."""
    return page(table_title(name), markdown_html(markdown), STYLE + WIDE_TABLES)


@dataclass(frozen=True)
class SessionRow:
    """One calibrated session as the overview shows it."""

    session_path: str
    lens: str
    nominal_focal_length_mm: float
    result: Result
    crosscheck: str | None  # the cross-check verdict, None without an mrcal fit
    cross_validation_ok: bool | None  # None: not run
    applicable: bool | None  # Section 3.3, None: not assessed


def session_row(calibration_yaml) -> SessionRow:
    cal = read_calibration(calibration_yaml)
    doc = session.read_result_yaml(calibration_yaml, "calibration.yaml")
    try:
        check = crosscheck.crosscheck_row(cal)["verdict"] if cal.mrcal else None
    except (LinecalError, KeyError):
        check = None
    cv = (cal.mrcal or {}).get("cross_validation")
    app = cal.applicability or {}
    return SessionRow(
        session_path=cal.session_path,
        lens=cal.lens,
        nominal_focal_length_mm=cal.nominal_focal_length_mm,
        result=answer_of_record(cal, doc),
        crosscheck=check,
        cross_validation_ok=bool(cv.get("ok")) if isinstance(cv, Mapping) else None,
        applicable=bool(app["ok"]) if "ok" in app else None,
    )


def _spread(values: list[float]) -> float:
    return statistics.stdev(values) if len(values) > 1 else math.nan


def lens_summary(rows: Sequence[SessionRow]) -> list[dict]:
    """Per lens: sessions, the mean fx and u0 of the answers of record, their spread over
    sessions (sample standard deviation, eq. 17's S) and the median expanded uncertainty
    of one session; the sessions whose checks did not all pass."""
    out = []
    for _, lens in sorted({(r.nominal_focal_length_mm, r.lens) for r in rows}):
        mine = [r for r in rows if r.lens == lens and r.result.method != "none"]
        entry = {"lens": lens, "sessions": len(mine), "flagged": []}
        for q in ("fx_px", "u0_px"):
            vals = [r.result.values[q] for r in mine]
            sig = [r.result.sigmas[q] for r in mine if math.isfinite(r.result.sigmas[q])]
            entry[q] = statistics.fmean(vals) if vals else math.nan
            entry[f"{q}_spread"] = _spread(vals)
            entry[f"{q}_U"] = COVERAGE_K * statistics.median(sig) if sig else math.nan
        entry["flagged"] = [r.session_path for r in rows if r.lens == lens and not _all_ok(r)]
        out.append(entry)
    return out


def _all_ok(r: SessionRow) -> bool:
    return (
        r.result.method != "none"
        and not r.result.flags
        and r.crosscheck in (None, "agree")
        and r.cross_validation_ok is not False
        and r.applicable is not False
    )


def _fmt(x: float, fmt: str = "{:.2f}") -> str:
    return fmt.format(x) if math.isfinite(x) else "-"


def _lens_table(summary: list[dict]) -> str:
    def cell(e, q):
        spread = e[f"{q}_spread"]
        note = f'<br><span class="note">spread {spread:.3f}</span>' if math.isfinite(spread) else ""
        return esc(expanded(e[q], e[f"{q}_U"] / COVERAGE_K)) + note

    rows = [
        [
            esc(e["lens"]),
            str(e["sessions"]),
            cell(e, "fx_px"),
            cell(e, "u0_px"),
            verdict_html(
                not e["flagged"],
                "all pass"
                if not e["flagged"]
                else f"{len(e['flagged'])} flagged: " + ", ".join(e["flagged"]),
            ),
        ]
        for e in summary
    ]
    header = ["lens", "sessions", "fx, px", "u0, px", "checks"]
    return table_html(header, rows, [False, True, True, True, False], raw=True)


def _check(ok: bool | None, yes: str, no: str, none: str = "not run") -> str:
    return verdict_html(ok, yes if ok else no) if ok is not None else esc(none)


def _session_table(rows: Sequence[SessionRow]) -> str:
    body = []
    for r in rows:
        res, k = r.result, f" (k = {COVERAGE_K:g})"
        fx = expanded(res.values.get("fx_px", math.nan), res.sigmas.get("fx_px", math.nan))
        u0 = expanded(res.values.get("u0_px", math.nan), res.sigmas.get("u0_px", math.nan))
        check = None if r.crosscheck is None else r.crosscheck == "agree"
        body.append(
            [
                _code(r.session_path),
                esc(res.method),
                esc(fx + k),
                esc(u0 + k),
                _check(r.applicable, "ok", "beyond", "not assessed"),
                _check(check, "agree", r.crosscheck or "", "no fit"),
                _check(r.cross_validation_ok, "agree", "disagree"),
                "; ".join(esc(f) for f in res.flags),
            ]
        )
    header = [
        "session",
        "method",
        "fx, px",
        "u0, px",
        "Section 3.3",
        "cross-check",
        "split halves",
        "flags",
    ]
    return table_html(
        header, body, [False, False, True, True, False, False, False, False], raw=True
    )


def drift_summaries(results_dir) -> list[dict]:
    """Every lens label's drift.json under results_dir/drift (rule drift), by label."""
    import json

    out = []
    for path in sorted(Path(results_dir, "drift").glob("*/drift.json")):
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and "verdict" in doc:
            out.append({**doc, "path": path})
    return out


def _drift_table(summaries: Sequence[Mapping]) -> str:
    """Per lens label: its sessions, their captured dates, the drift verdict and the
    newest session's projection difference against the first."""
    rows = []
    for d in summaries:
        sessions = d["history"]["sessions"]
        dates = [s.get("captured") for s in sessions if s.get("captured")]
        span = f"{dates[0]} to {dates[-1]}" if dates else "not stated (session order)"
        newest = d["diffs"][-1] if d.get("diffs") else None
        diff = (
            f"{newest['max_abs_diff_px']:.3g} px, {newest['max_sigmas']:.2f} sigma "
            f"({_code(newest['session'])} against {_code(newest['against'])})"
            if newest
            else "-"
        )
        why = "; ".join(esc(r) for r in d["history"].get("reasons", []))
        rows.append(
            [
                esc(d["lens"]),
                str(len(sessions)),
                esc(span),
                verdict_html(
                    {"stable": True, "drifted": False, "trend": False}.get(d["verdict"]),
                    d["verdict"],
                )
                + (f'<br><span class="note">{why}</span>' if why else ""),
                diff,
            ]
        )
    header = ["lens", "sessions", "captured", "drift (fx, u0)", "newest against the first"]
    return table_html(header, rows, [False, True, False, False, False], raw=True)


def drift_page(summaries: Sequence[Mapping]) -> str:
    """Every lens label's drift verdict and diff (the figures: Lenses, Drift)."""
    body = _drift_table(summaries) + DRIFT_NOTE if summaries else "<p>No drift computed yet.</p>"
    return page(table_title("drift"), body, STYLE + WIDE_TABLES)


DRIFT_NOTE = (
    "<p>Drift: the newest session's fx and u0 against the weighted mean of the earlier "
    f"ones (drifted beyond k = {COVERAGE_K:g} combined sigmas), and a weighted line over "
    "the sessions in captured order (trend where its slope is beyond k = 2 of its "
    "sigma). Newest against the first: the projection difference across the line "
    "(linecal-diff, after the one pan turn that fits best) and its largest value in "
    "combined sigmas. Figures: Lenses, Drift.</p>"
)


def read_failures_csv(path) -> list[dict]:
    """failed_sessions.csv as rows (none when it does not exist)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


LANDING_FAILURES = 5  # failures listed on the landing page (all: the failed sessions page)


def _code(text) -> str:
    """A monospace name that the report's own style leaves alone (no <code> quotes)."""
    return f'<span style="font-family: monospace">{esc(text)}</span>'


def failed_sessions(results_dir) -> set[str]:
    """The sessions results_dir/tables/failed_sessions.csv lists (their older results, if
    any are left, are not the current inputs')."""
    rows = read_failures_csv(Path(results_dir) / "tables" / "failed_sessions.csv")
    return {r.get("session_path") for r in rows}


def overview_html(
    rows: Sequence[SessionRow],
    failures: Sequence[Mapping],
    pending: Sequence[str],
    mounts_md: str | None = None,
    drift: Sequence[Mapping] = (),
) -> str:
    """The landing page's results: per lens, each mount's joint fit (the mounts table,
    `mounts_md`), each lens label's drift (`drift_summaries`), what failed, what is
    not computed yet.

    A fragment for the report's landing page, which centres it on the screen:
    it scrolls inside its own box so that nothing is cut off above."""
    if not rows and not failures and not pending:
        return "<p><b>No results yet.</b> Run <b>make run</b>, then the report again.</p>\n"
    parts = [
        '<div class="linecal-overview" style="max-height: 60vh; overflow-y: auto">',
        "<h3>Results per lens</h3>",
    ]
    parts.append(_lens_table(lens_summary(rows)) if rows else "<p>No session calibrated.</p>")
    parts.append(
        f"<p>Mean of the sessions' answers of record, ± a session's median expanded "
        f"uncertainty U (k = {COVERAGE_K:g}); spread: the sessions' standard deviation "
        "(eq. 17's S). Every session: Tables, Sessions; in full: Certificates.</p>"
    )
    if mounts_md:
        parts.append("<h3>Mounts: one joint fit of each mount's sessions</h3>")
        parts.append(markdown_html(mounts_md))
    if drift:
        parts.append("<h3>Drift per lens: its sessions over their captured dates</h3>")
        parts.append(_drift_table(drift))
        parts.append(
            "<p>Figures: Lenses, Drift (the history with k = 2 bands, each session's "
            "projection difference against the first); the numbers: Tables, Drift.</p>"
        )
    if failures:
        shown = failures[:LANDING_FAILURES]
        more = len(failures) - len(shown)
        parts.append(f"<h3>{verdict_html(False, f'Failed sessions ({len(failures)})')}</h3><ul>")
        parts += [
            f"<li>{_code(f.get('session_path'))}, {esc(f.get('stage') or '')}: "
            f"{esc(f.get('problem') or '')}. Fix: {esc(f.get('fix') or '-')}</li>"
            for f in shown
        ]
        parts.append(
            "</ul>" + (f"<p>and {more} more: Tables, Failed sessions.</p>" if more else "")
        )
    if pending:
        parts.append(f"<h3>Not computed yet ({len(pending)})</h3>")
        parts.append("<p>" + ", ".join(_code(s) for s in pending) + ": run <b>make run</b>.</p>")
    parts.append("</div>")
    return "\n".join(parts) + "\n"


def sessions_page(rows: Sequence[SessionRow]) -> str:
    """Every calibrated session's answer of record and verdicts, one row each."""
    body = _session_table(rows) if rows else "<p>No session calibrated.</p>"
    return page(table_title("sessions"), body, STYLE + WIDE_TABLES)


def write_report_pages(results_dir, sessions: Sequence[str], out_dir) -> list[Path]:
    """The overview and the table pages from what exists now; the paths written.

    sessions: the session paths of the data root (a session's results are
    results_dir/sessions/<path>/calibration.yaml). A session listed in
    failed_sessions.csv is shown as failed, not with an older result.
    """
    results_dir, out_dir = Path(results_dir), Path(out_dir)
    failures_csv = results_dir / "tables" / "failed_sessions.csv"
    failures = read_failures_csv(failures_csv)
    failed = failed_sessions(results_dir)
    cals = {s: results_dir / "sessions" / s / "calibration.yaml" for s in sessions}
    done = [s for s in sessions if s not in failed and cals[s].is_file()]
    pending = [s for s in sessions if s not in failed and not cals[s].is_file()]
    rows = []
    for s in done:
        try:
            rows.append(session_row(cals[s]))
        except LinecalError as e:  # the report shows the rest, and why not this one
            failures.append(
                {
                    "session_path": s,
                    "stage": "report",
                    "file": e.path,
                    "problem": e.problem,
                    "fix": e.fix,
                }
            )
    sources = {"calibrations": [cals[s] for s in done]}
    if failures_csv.is_file():
        sources["failed_sessions"] = failures_csv
    mounts_md = results_dir / "tables" / "mounts.md"
    if mounts_md.is_file():
        sources["mounts"] = mounts_md
    drift = drift_summaries(results_dir)
    if drift:
        sources["drift"] = [d["path"] for d in drift]
    prov = provenance.record("report_pages", sources)
    written = [out_dir / "overview.html", out_dir / "tables" / "sessions.html"]
    mounts = mounts_md.read_text() if mounts_md.is_file() else None
    overview = overview_html(rows, failures, pending, mounts, drift)
    fileio.write_text_atomic(written[0], overview)
    fileio.write_text_atomic(written[1], sessions_page(rows))
    drift_html = out_dir / "tables" / "drift.html"
    if drift:  # a page only where rule drift has run
        fileio.write_text_atomic(drift_html, drift_page(drift))
        written.append(drift_html)
    else:
        for old in (drift_html, provenance.sidecar_path(drift_html)):
            old.unlink(missing_ok=True)
    for path in written:
        provenance.write_sidecar(path, prov)
    for name in TABLE_TITLES:
        md = results_dir / "tables" / f"{name}.md"
        if md.is_file():
            out = out_dir / "tables" / f"{name}.html"
            fileio.write_text_atomic(out, table_page(name, md.read_text()))
            provenance.write_sidecar(out, provenance.record("report_pages", {"table": md}))
            written.append(out)
    return written
