"""The report's own pages (linecal.report), from results written here with known numbers.

- a table's Markdown (heading, pipe table, notes) renders as an HTML table,
  numbers right-aligned, under the paper's title ("Table 4: relative standard
  deviations, %");
- the landing overview gives per lens the mean fx and u0 of the sessions'
  answers of record with a session's expanded uncertainty (k = 2) and their
  spread, flags a lens whose session failed a check, lists the failed sessions
  (file, problem, fix) and the sessions not computed yet; a session listed as
  failed is not shown with an older result;
- every page written has a provenance sidecar that verifies; only tables that
  exist get a page;
- the landing page shows each mount's joint fit (the mounts table) after the
  lenses; a table wider than the page scrolls inside it (not cut off);
- each lens label's drift (results/drift/<label>/drift.json) is on the landing
  page and its own page: the captured span, the verdict and its reason, the
  newest session's difference against the first; no page without one;
- the audit's next step: `make report` for the report's pages alone, `make run`
  for the workflow's results, both (run first) when both are off.
"""

import csv
import html as htmllib
import math
from pathlib import Path

import yaml

from linecal import provenance, report
from linecal.htmlpage import markdown_html

TABLE4_MD = """### Table 4. Relative standard deviation (eq. 17), % of the mean

| lens | fx_rsd_pct | u0_rsd_pct |
|---|---:|---:|
| 6mm | 0.00190 | 0.00804 |
| 16mm | 0.00214 | 0.117 |

Lenses left out: 25mm (one session).
"""


def test_markdown_table_renders_as_an_html_table():
    out = markdown_html(TABLE4_MD)
    assert "<h4>Table 4. Relative standard deviation (eq. 17), % of the mean</h4>" in out
    assert "<th>lens</th><th>fx_rsd_pct</th><th>u0_rsd_pct</th>" in out
    assert '<tr><td>6mm</td><td class="num">0.00190</td><td class="num">0.00804</td></tr>' in out
    assert '<p class="note">Lenses left out: 25mm (one session).</p>' in out


def test_table_page_is_titled_as_the_papers():
    page = report.table_page("table4", TABLE4_MD)
    assert "<h1>Table 4: relative standard deviations, %</h1>" in page
    assert page.count("<table>") == 1


def write_cal(results, path, lens, focal_mm, fx, fx_sigma, u0, u0_sigma, applicable=True):
    doc = {
        "format": 1,
        "session_path": path,
        "lens": lens,
        "session": path.rsplit("/", 1)[-1],
        "nominal_focal_length_mm": focal_mm,
        "source": "lab",
        "sensor": {"pixels": 1436, "pixel_pitch_um": 3.2},
        "paper": {
            "fx_px": fx,
            "u0_px": u0,
            "k1": -0.1,
            "k2": 0.2,
            "tan_theta0": 0.0,
            "fx_sigma_px": fx_sigma,
            "u0_sigma_px": u0_sigma,
            "history": {
                "intrinsics": [{"iteration": 0, "fx_px": fx, "tan_theta0": 0.0, "u0_px": u0}],
                "joint": [{"iteration": 0, "fx_px": fx, "u0_px": u0, "k1": 0.0, "k2": 0.0}],
            },
        },
        "applicability": {"alpha_deg": 0.0129, "beta_deg": 0.02, "ok": applicable},
    }
    out = results / "sessions" / path / "calibration.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(doc, sort_keys=False))


def results_tree(tmp_path):
    results = tmp_path / "results"
    write_cal(results, "lab/16mm/s01", "16mm", 16, 4210.0, 0.4, 985.0, 1.5)
    write_cal(results, "lab/16mm/s02", "16mm", 16, 4212.0, 0.3, 987.0, 1.7)
    write_cal(results, "lab/6mm/s01", "6mm", 6, 1653.6, 0.07, 801.0, 0.05, applicable=False)
    write_cal(results, "lab/6mm/s02", "6mm", 6, 1653.7, 0.07, 801.1, 0.05)  # failed since
    tables = results / "tables"
    tables.mkdir(parents=True)
    (tables / "table4.md").write_text(TABLE4_MD)
    with open(tables / "failed_sessions.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["session_path", "stage", "file", "problem", "fix"])
        w.writerow(
            [
                "lab/6mm/s02",
                "extract_edges",
                "data/lab/6mm/s02/captures.png",
                "truncated PNG",
                "copy the file again",
            ]
        )
    return results


SESSIONS = ["lab/16mm/s01", "lab/16mm/s02", "lab/6mm/s01", "lab/6mm/s02", "lab/6mm/s03"]


def test_overview_per_lens_failures_and_pending(tmp_path):
    results = results_tree(tmp_path)
    written = report.write_report_pages(results, SESSIONS, results / "report")
    names = sorted(p.name for p in written)
    assert names == ["overview.html", "sessions.html", "table4.html"]  # only tables that exist
    for p in written:
        assert provenance.inspect(p).ok, p
    text = htmllib.unescape((results / "report" / "overview.html").read_text())
    # 16 mm: mean 4211.0; U = 2 x median(0.4, 0.3) = 0.70; spread stdev(4210, 4212) = 1.414
    assert "4211.00 ± 0.70" in text and "spread 1.414" in text
    # u0: mean 986.0, U = 2 x 1.6 = 3.2, spread 1.414
    assert "986.0 ± 3.2" in text
    # 6 mm: only s01 counts (s02 failed since): no spread with one session
    assert "1653.60 ± 0.14" in text
    assert "1 flagged: lab/6mm/s01" in text  # Section 3.3 says beyond reach
    assert text.index("16mm") > text.index("6mm")  # by focal length, not by name
    assert "Failed sessions (1)" in text and "truncated PNG. Fix: copy the file again" in text
    assert "Not computed yet (1)" in text and "lab/6mm/s03" in text
    sessions = htmllib.unescape((results / "report" / "tables" / "sessions.html").read_text())
    assert "lab/6mm/s02" not in sessions  # failed: its older calibration.yaml is not shown
    assert "4210.00 ± 0.80 (k = 2)" in sessions


def test_lens_summary_numbers():
    rows = [
        report.SessionRow("a/s1", "8mm", 8.0, res(2107.0, 0.1), "agree", True, True),
        report.SessionRow("a/s2", "8mm", 8.0, res(2109.0, 0.3), "DIFFER (4.0 sigma)", True, True),
        report.SessionRow("a/s3", "8mm", 8.0, res(2108.0, 0.2), "agree", None, True),
    ]
    (entry,) = report.lens_summary(rows)
    assert entry["sessions"] == 3 and math.isclose(entry["fx_px"], 2108.0)
    assert math.isclose(entry["fx_px_spread"], 1.0) and math.isclose(entry["fx_px_U"], 0.4)
    assert entry["flagged"] == ["a/s2"]


def res(fx, sigma):
    return report.Result(
        "mrcal",
        "",
        "LENSMODEL_OPENCV4",
        {"fx_px": fx, "u0_px": 800.0, "k1": 0.0, "k2": 0.0},
        {"fx_px": sigma, "u0_px": 0.1, "k1": 0.0, "k2": 0.0},
    )


def test_overview_without_results_says_what_to_do(tmp_path):
    report.write_report_pages(tmp_path / "results", [], tmp_path / "results" / "report")
    text = (tmp_path / "results" / "report" / "overview.html").read_text()
    assert "No results yet" in text and "make run" in text


def test_an_unreadable_calibration_is_listed_not_fatal(tmp_path):
    results = results_tree(tmp_path)
    (results / "sessions" / "lab/16mm/s02" / "calibration.yaml").write_text("format: 1\n")
    report.write_report_pages(results, SESSIONS, results / "report")
    text = htmllib.unescape((results / "report" / "overview.html").read_text())
    assert "Failed sessions (2)" in text and "lab/16mm/s02</span>, report: no " in text
    assert "4210.00 ± 0.80" in text  # the other 16 mm session is still shown


MOUNTS_MD = """### Mounts: one set of intrinsics per mount

| mount | sessions | fx_px | u0_px | axis_offset_mm |
|---|---:|---:|---:|---:|
| 16mm-mount-m01 | 2 | 4211.38 | 985.61 | 9.98 |
"""


def test_overview_shows_each_mounts_joint_fit_beside_the_lenses(tmp_path):
    results = results_tree(tmp_path)
    (results / "tables" / "mounts.md").write_text(MOUNTS_MD)
    report.write_report_pages(results, SESSIONS, results / "report")
    text = htmllib.unescape((results / "report" / "overview.html").read_text())
    lenses, mounts = text.index("Results per lens"), text.index("Mounts: one joint fit")
    assert lenses < mounts < text.index("Failed sessions")
    assert "<td>16mm-mount-m01</td>" in text and '<td class="num">9.98</td>' in text
    side = yaml.safe_load((results / "report" / "overview.html.provenance.yaml").read_text())
    assert any(i["path"].endswith("tables/mounts.md") for i in side["inputs"])


def test_each_lens_labels_drift_is_on_the_landing_page_and_its_own(tmp_path):
    import json

    results = results_tree(tmp_path)
    report.write_report_pages(results, SESSIONS, results / "report")
    assert not (results / "report" / "tables" / "drift.html").exists()
    sessions = [
        {"session": "lab/16mm/s01", "captured": "2026-01-05"},
        {"session": "lab/16mm/s02", "captured": "2026-02-02"},
    ]
    doc = {
        "lens": "16mm",
        "verdict": "drifted",
        "history": {"sessions": sessions, "reasons": ["fx: the newest session is +5.0 sigma"]},
        "reference": "lab/16mm/s01",
        "diffs": [
            {
                "session": "lab/16mm/s02",
                "against": "lab/16mm/s01",
                "max_abs_diff_px": 0.125,
                "max_sigmas": 3.5,
            }
        ],
    }
    (results / "drift" / "16mm").mkdir(parents=True)
    (results / "drift" / "16mm" / "drift.json").write_text(json.dumps(doc))
    written = report.write_report_pages(results, SESSIONS, results / "report")
    assert results / "report" / "tables" / "drift.html" in written
    for page in ("overview.html", "tables/drift.html"):
        text = htmllib.unescape((results / "report" / page).read_text())
        assert "2026-01-05 to 2026-02-02" in text and ">drifted</span>" in text
        assert "fx: the newest session is +5.0 sigma" in text
        assert "0.125 px, 3.50 sigma" in text
    side = yaml.safe_load((results / "report" / "overview.html.provenance.yaml").read_text())
    assert any(i["path"].endswith("16mm/drift.json") for i in side["inputs"])


def test_wide_tables_scroll_inside_the_page():
    page = report.table_page("crosscheck", "| path | verdict |\n|---|---|\n| lab/s01 | same |\n")
    style = page[page.index("<style>") : page.index("</style>")]
    rule = style[style.rindex("table {") :].split("}")[0]
    assert "display: block" in rule and "overflow-x: auto" in rule and "max-width: 100%" in rule


def test_the_audits_next_step_for_each_kind_of_stale_result():
    from linecal.audit import Finding, next_step

    def finding(rel, verdict):
        seen = provenance.Inspection("sidecar", {}, "d", "d")
        return Finding(
            Path("results") / rel, rel, seen, [] if verdict == "ok" else [(verdict, "x")]
        )

    ok = finding("tables/table1.csv", "ok")
    page = finding("report/tables/table1.html", "stale")
    table = finding("tables/table4.md", "stale")
    edited = finding("sessions/lab/s01/calibration.yaml", "altered")
    assert next_step([ok]) == ""
    assert next_step([ok, page]).startswith("next: make report (")
    assert next_step([table, edited]).startswith(
        "next: make run (recomputes what changed), then make audit"
    )
    both = next_step([page, table])
    assert "make run" in both and both.index("make run") < both.index("make report")
