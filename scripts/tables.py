"""Rule tables: Tables 1-5, accuracy_vs_truth and failed_sessions
(linecal.tables.write_workflow_tables)."""

from pathlib import Path

from linecal.tables import write_workflow_tables
from linecal.workflow.stage import read_failures, run_rule

params = snakemake.params
run_rule(
    snakemake,
    lambda: write_workflow_tables(
        Path(snakemake.output[0]).parent,
        list(snakemake.input.calibrations),
        params.iteration_session,
        dict(zip(params.truth_sessions, snakemake.input.truths, strict=True)),
        read_failures(params.failed_dir, params.sessions),
        params.builtin,
        params.data_root,
    ),
)
