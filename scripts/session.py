"""Rule session: a session's stages in one process, each a file-based step with its own
log and timing, a failure on bad input written as its results
(linecal.workflow.chain.session_job)."""

from linecal.workflow.chain import session_job
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: session_job(
        dict(snakemake.input.items()),
        dict(snakemake.output.items()),
        dict(snakemake.log.items()),
        dict(snakemake.params.settings),
        snakemake.params.session_path,
        snakemake.params.figures,
    ),
)
