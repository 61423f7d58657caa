"""Rule fit_mrcal: the generalised line-projection fit of one session
(linecal.workflow.steps.fit_mrcal)."""

from linecal.workflow import steps
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: steps.fit_mrcal(
        snakemake.input.session_yaml,
        snakemake.input.observations,
        snakemake.output.solution,
        snakemake.output.residuals,
        dict(snakemake.params.settings),
    ),
)
