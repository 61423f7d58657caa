"""Rules extract_edges ... certificate (config session_jobs: stages): one stage of
linecal.workflow.stages.STAGES, the rule's name, on one session."""

from linecal.workflow.stage import run_rule
from linecal.workflow.stages import by_name

files = {**dict(snakemake.input.items()), **dict(snakemake.output.items())}
run_rule(
    snakemake,
    lambda: by_name()[snakemake.rule].work(
        files, snakemake.params.settings, snakemake.params.session_path
    ),
)
