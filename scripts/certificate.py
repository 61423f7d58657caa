"""Rule certificate: a session's calibration certificate, certificate.html beside its
calibration.yaml (linecal.certificate.write_certificate)."""

from linecal.certificate import write_certificate
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_certificate(snakemake.input.calibration, snakemake.output.certificate),
)
