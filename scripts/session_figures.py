"""Rule session_figures: the four figures of one session
(linecal.plots.figure_files.write_session_figures)."""

from linecal.plots import SESSION_FIGURES
from linecal.plots.figure_files import write_session_figures
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_session_figures(
        snakemake.input.calibration,
        snakemake.input.edges,
        snakemake.input.observations,
        snakemake.input.captures,
        snakemake.input.turntable,
        {name: snakemake.output[name] for name in SESSION_FIGURES},
        residuals=snakemake.input.residuals,
        max_rows=int(snakemake.params.max_rows),
    ),
)
