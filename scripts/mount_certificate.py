"""Rule mount_certificate: a mount's calibration certificate, certificate.html beside its
calibration.yaml (linecal.certificate.write_mount_certificate)."""

from linecal.certificate import write_mount_certificate
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_mount_certificate(snakemake.input.calibration, snakemake.output.certificate),
)
