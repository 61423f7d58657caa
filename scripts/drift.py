"""Rule drift: each lens label's history over its sessions' captured dates and the
projection difference of each against the first, every label in one process
(linecal.tools.verify.write_lens_drift per label)."""

from linecal.workflow import warm

warm.run(snakemake, __file__)

from linecal.sessionmeta import trust_job_environment  # noqa: E402
from linecal.tools.verify import write_lens_drift  # noqa: E402
from linecal.workflow.stage import run_rule  # noqa: E402

trust_job_environment()  # the session.yaml checked at DAG build: no jsonschema import here

KEYS = ("calibrations", "intrinsics_covariances", "session_yamls")

run_rule(
    snakemake,
    lambda: [
        write_lens_drift(
            list(entry["calibrations"]),
            list(entry["session_yamls"]),
            dict(entry["outputs"]),
            {key: list(entry[key]) for key in KEYS},
        )
        for entry in snakemake.params.labels
    ],
)
