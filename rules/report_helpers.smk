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
TABLE_GROUPS = {
    "sessions": "Results",
    "drift": "Results",
    **{t: "The paper's tables" for t in TABLES},
}
FIGURE_GROUPS = {
    "residuals": "Residuals",
    "distortion": "Distortion",
    "convergence": "Convergence (Tables 2-3)",
    "sweep": "Sweep and edges",
    "repeatability": "Repeatability",
    "applicability": "Applicability (Section 3.3)",
}


def session_figure_files(sessions=None):
    """The four figures of every session (the session_figures_* rules)."""
    return [
        f"{FIGURES}/sessions/{s}/{n}.png"
        for s in (SESSIONS if sessions is None else sessions)
        for n in SESSION_FIGURES
    ]


def figure_batches():
    """{lens folder: its sessions}: the sessions of one parent folder (a lens of the
    simulator, e.g. synthetic/06mm) are drawn by one job, one rule per folder
    (rules/report.smk); its name, log and timing name the folder ("_top": sessions
    directly below the data root)."""
    batches = {}
    for s in SESSIONS:
        folder = str(Path(s).parent)
        batches.setdefault("_top" if folder == "." else folder, []).append(s)
    return batches


def folder_rule_name(prefix, folder):
    """The name of a lens folder's rule: `prefix`_ and the folder's letters, digits, _."""
    return f"{prefix}_{re.sub(r'[^A-Za-z0-9]', '_', folder)}"


def figure_rule_name(folder):
    """The name of the folder's figure rule (session_figures_<folder>)."""
    return folder_rule_name("session_figures", folder)


def figure_batch_sessions(sessions):
    """The session_figures_* rules' params.sessions: each session's files and figures
    (linecal.plots.figure_files.write_lens_figures)."""
    out = []
    for s in sessions:
        files = {k: session_result(k, s) for k in linecal_stages.FIGURE_INPUTS}
        for k in ("captures", "turntable"):
            files[k] = f"{DATA}/{s}/{linecal_stages.DATA_FILES[k]}"
        files["outputs"] = {
            n: f"{FIGURES}/sessions/{s}/{n}.png" for n in SESSION_FIGURES
        }
        out.append(files)
    return out


FIGURE_BATCHES = figure_batches()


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
    entries += [  # each lens label's drift (rules/handover.smk)
        (
            drift_files(label)[key],
            f"fig_drift_{key}.rst",
            "Lenses",
            "Drift (captured dates)",
            {"figure": f"drift {key}", "lens": label},
        )
        for label in LENS_GROUPS
        for key in ("history", "diff")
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
    """Rule all's figures (the session figures with config session_figures, the default,
    but on a run of selected sessions: a lens's figures are one job) and certificates;
    in a report run, those that exist and the report pages, each marked for the report.
    """
    if not REPORT_RUN:
        drawn = config["session_figures"] and not PARTIAL
        figures = session_figure_files() if drawn else []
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
