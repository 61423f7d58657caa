"""Rule drift_of_selected: after a run of selected sessions, one lens label's drift from
its selected sessions and its other current ones
(linecal.workflow.partial.write_selected_drift)."""

from linecal.workflow.partial import PartialRun, write_selected_drift
from linecal.workflow.stage import TIMING_OUTPUT, run_rule

run_rule(
    snakemake,
    lambda: write_selected_drift(
        PartialRun(**snakemake.params.run),
        list(snakemake.params.sessions),
        {k: v for k, v in snakemake.output.items() if k != TIMING_OUTPUT},
    ),
)
