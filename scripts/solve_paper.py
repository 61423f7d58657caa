"""Rule solve_paper: the paper's angle-measurement method on one session
(linecal.workflow.steps.solve_paper)."""

from linecal.workflow import steps
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: steps.solve_paper(
        snakemake.input.session_yaml,
        snakemake.input.edges,
        snakemake.output.solution,
        dict(snakemake.params.solver),
        snakemake.params.edges_variant,
        snakemake.input.observations,
    ),
)
