"""Rule tables_of_selected: the tables across sessions after a run of selected sessions
(linecal.workflow.partial.write_selected)."""

from linecal.workflow.partial import PartialRun, write_selected
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_selected(PartialRun(**snakemake.params.run), snakemake.output.done),
)
