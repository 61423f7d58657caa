"""Rule mount_fit: the joint fit of one mount's sessions
(linecal.workflow.mounts.fit_mount)."""

from linecal.workflow import mounts
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: mounts.fit_mount(
        list(snakemake.input.session_yamls),
        list(snakemake.input.observations),
        snakemake.output.calibration,
        snakemake.output.model,
        list(snakemake.params.sessions),
        dict(snakemake.params.settings),
        list(snakemake.input.turntables),
        snakemake.output.covariance,
    ),
)
