# Helpers of rules/report.smk: the figure and certificate targets, and what
# `snakemake --report` shows. Included after rules/common.smk, before the rule files.
#
# The report marks files on the inputs of rule all, not on the rules' outputs,
# and only files that exist: `--report` then works after any run (a failed
# session, a session added since, no run at all) and shows what there is. In a
# report run the pages of linecal.report (the landing overview, one page per
# table) are written first, from the results as they are.

import sys

from linecal import report as linecal_report
from linecal.plots import AGGREGATE_FIGURES, SESSION_FIGURES

FIGURES = f"{RESULTS}/figures"
REPORT_PAGES = f"{RESULTS}/report"
CAPTIONS = Path(workflow.basedir) / "report"
# `snakemake --report FILE` (--report-after-run is not: its pages would predate the run)
REPORT_RUN = any(a == "--report" or a.startswith("--report=") for a in sys.argv)
TABLE_GROUPS = {"sessions": "Results", **{t: "The paper's tables" for t in TABLES}}
FIGURE_GROUPS = {
    "residuals": "Residuals",
    "distortion": "Distortion",
    "convergence": "Convergence (Tables 2-3)",
    "sweep": "Sweep and edges",
    "repeatability": "Repeatability",
    "applicability": "Applicability (Section 3.3)",
}


def session_figure_files():
    """The four figures of every session (rule session_figures)."""
    return [
        f"{FIGURES}/sessions/{s}/{n}.png" for s in SESSIONS for n in SESSION_FIGURES
    ]


def certificate_files():
    return [session_result("certificate", s) for s in SESSIONS]


def report_entries():
    """(path, caption, category, subcategory, labels) of everything the report can show
    (nothing of a session that failed: what it left is not its current inputs')."""
    entries = []
    failed = linecal_report.failed_sessions(RESULTS)
    for s in [s for s in SESSIONS if s not in failed]:
        entries.append(
            (
                session_result("certificate", s),
                "certificate.rst",
                "Certificates",
                Path(s).parent.name or "sessions",
                {"session": s},
            )
        )
        entries += [
            (
                f"{FIGURES}/sessions/{s}/{name}.png",
                f"fig_{name}.rst",
                "Sessions",
                FIGURE_GROUPS[name],
                {"session": s, "figure": name},
            )
            for name in SESSION_FIGURES
        ]
    entries += [
        (
            f"{FIGURES}/{name}.png",
            f"fig_{name}.rst",
            "Lenses",
            FIGURE_GROUPS[name],
            {"figure": name},
        )
        for name in AGGREGATE_FIGURES
    ]
    entries += [
        (str(p), "certificate.rst", "Certificates", "mounts", {"mount": p.parent.name})
        for p in sorted(Path(RESULTS, "mounts").glob("*/certificate.html"))
    ]
    entries += [
        (
            f"{REPORT_PAGES}/tables/{name}.html",
            f"{name}.rst",
            "Tables",
            TABLE_GROUPS.get(name, "Checks"),
            {"table": linecal_report.table_title(name)},
        )
        for name in linecal_report.PAGE_NAMES
    ]
    return entries


def report_files():
    """Rule all's figures (the session figures with config session_figures) and
    certificates; in a report run, those that exist and the
    report pages, each marked for the report."""
    if not REPORT_RUN:
        figures = session_figure_files() if config["session_figures"] else []
        return (
            figures
            + [f"{FIGURES}/{n}.png" for n in AGGREGATE_FIGURES]
            + certificate_files()
        )
    linecal_report.write_report_pages(RESULTS, SESSIONS, REPORT_PAGES)
    return [
        marked_for_report(path, str(CAPTIONS / caption), category, subcategory, labels)
        for path, caption, category, subcategory, labels in report_entries()
        if Path(path).is_file()
    ]


def marked_for_report(path, caption, category, subcategory, labels):
    """`path` marked for the report (snakemake.io.report)."""
    flag = dict(caption=caption, category=category, subcategory=subcategory)
    return report(path, labels=labels, **flag)


def report_table_files():
    """The tables rule's outputs (no longer marked: the report shows their pages)."""
    return table_files()
