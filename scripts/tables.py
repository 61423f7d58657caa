"""Rule tables: Tables 1-5, accuracy_vs_truth and failed_sessions
(linecal.tables.write_workflow_tables); the sessions whose calibration.yaml is a failure
result are failed_sessions' rows (linecal.workflow.failure.split_calibrations)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from pathlib import Path  # noqa: E402

from linecal.tables import write_workflow_tables  # noqa: E402
from linecal.workflow.failure import split_calibrations  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

params = snakemake.params
done, failed = split_calibrations(
    dict(zip(params.sessions, snakemake.input.calibrations, strict=True))
)
truths = dict(zip(params.truth_sessions, snakemake.input.truths, strict=True))
run_rule(
    snakemake,
    lambda: write_workflow_tables(
        Path(snakemake.output[0]).parent,
        list(done.values()),
        params.iteration_session if params.iteration_session in done else None,
        {s: truth for s, truth in truths.items() if s in done},
        failed,
        params.builtin,
        params.data_root,
    ),
)
