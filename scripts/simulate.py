"""Rule simulate: one synthetic session of the built-in rig (linecal.workflow.steps.simulate)."""

from pathlib import Path

from linecal.workflow import steps
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: steps.simulate(
        snakemake.params.simulation,
        snakemake.params.lens,
        int(snakemake.params.index),
        Path(snakemake.output.session_yaml).parent,
    ),
)
