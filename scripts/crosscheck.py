"""Rule crosscheck: the paper's method against the generalised fit, per session
(linecal.crosscheck.write_crosscheck), failed sessions left out."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from pathlib import Path  # noqa: E402

from linecal.tables import write_crosscheck  # noqa: E402
from linecal.workflow.failure import results_only  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

run_rule(
    snakemake,
    lambda: write_crosscheck(
        results_only(snakemake.input.calibrations), Path(snakemake.output.csv).parent
    ),
)
