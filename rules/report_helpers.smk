# Helpers of rules/report.smk: the figure targets and the tables marked for
# `snakemake --report`. Included after rules/common.smk, before the rule files.

from linecal.plots import AGGREGATE_FIGURES, SESSION_FIGURES

FIGURES = f"{RESULTS}/figures"
# report subcategory of each table (a caption report/<table>.rst each)
TABLE_GROUPS = {
    "table1": "The paper's tables",
    "table2": "The paper's tables",
    "table3": "The paper's tables",
    "table4": "The paper's tables",
    "table5": "The paper's tables",
    "accuracy_vs_truth": "Checks",
    "crosscheck": "Checks",
    "failed_sessions": "Checks",
}


def figure_files():
    """Every figure of the run: four per session, two across sessions."""
    per_session = [
        f"{FIGURES}/sessions/{s}/{name}.png"
        for s in SESSIONS
        for name in SESSION_FIGURES
    ]
    return per_session + [f"{FIGURES}/{name}.png" for name in AGGREGATE_FIGURES]


def report_table_files():
    """table_files() with each table's CSV marked for the report (its .md left as is)."""
    marked = []
    for path in table_files():
        name, ext = Path(path).name.rsplit(".", 1)
        if ext == "csv" and name in TABLE_GROUPS:
            path = report(
                path,
                caption=f"../report/{name}.rst",
                category="Tables",
                subcategory=TABLE_GROUPS[name],
                labels={"table": name},
            )
        marked.append(path)
    return marked
