"""Rules extract_edges ... certificate (config session_jobs: stages): one stage of
linecal.workflow.stages.STAGES, the rule's name, on one session; a failure on bad input
written as its results (linecal.workflow.failure.stage_job)."""

from linecal.workflow.failure import stage_job
from linecal.workflow.stage import run_rule
from linecal.workflow.stages import STAGES, by_name

files = {**dict(snakemake.input.items()), **dict(snakemake.output.items())}
work, on_failure = stage_job(
    by_name()[snakemake.rule],
    files,
    snakemake.params.settings,
    snakemake.params.session_path,
    STAGES,
)
run_rule(snakemake, work, on_failure)
