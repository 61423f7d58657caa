"""Rule session: a session's stages in one process, each a file-based step with its own
log and timing, a failure on bad input written as its results
(linecal.workflow.chain.session_job); in a child of the run's warm server when there
is one (linecal.workflow.warm)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from linecal.workflow.chain import session_job  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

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
