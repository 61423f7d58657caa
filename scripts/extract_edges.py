"""Rule extract_edges: every board edge of one session, tracked and timed
(linecal.workflow.steps.extract_edges), flat-field corrected when it has a flat."""

from linecal.workflow import steps
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: steps.extract_edges(
        snakemake.input.session_yaml,
        snakemake.input.captures,
        snakemake.input.turntable,
        snakemake.output.edges,
        snakemake.output.observations,
        dict(snakemake.params.settings),
        flat_png=snakemake.input.get("flat"),
        dark_png=snakemake.input.get("dark"),
    ),
)
