"""Rule drift: one lens label's history over its sessions' captured dates and the
projection difference of each against the first (linecal.tools.verify.write_lens_drift)."""

from linecal.tools.verify import write_lens_drift
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_lens_drift(
        list(snakemake.input.calibrations),
        list(snakemake.input.session_yamls),
        dict(snakemake.output.items()),
        {
            "calibrations": list(snakemake.input.calibrations),
            "intrinsics_covariances": list(snakemake.input.intrinsics_covariances),
            "session_yamls": list(snakemake.input.session_yamls),
        },
    ),
)
