"""Rule calibration: a session's calibration.yaml, the result of record, and
camera.cameramodel of its recommended result (linecal.calibration.write_calibration)."""

from linecal.calibration import SESSION_FILES, write_calibration
from linecal.workflow.stage import run_rule

run_rule(
    snakemake,
    lambda: write_calibration(
        {name: snakemake.input[name] for name in SESSION_FILES},
        snakemake.input.paper,
        snakemake.params.session_path,
        snakemake.output.calibration,
        snakemake.input.mrcal,
        snakemake.output.model,
    ),
)
