"""Rule handover: the hand-over files of every session, in one process, from each
fit's covariance (linecal.tools.handover.write_workflow_exports)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from linecal.tools.handover import write_workflow_exports  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

run_rule(snakemake, lambda: write_workflow_exports(list(snakemake.params.entries)))
