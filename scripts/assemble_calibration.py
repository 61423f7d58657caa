"""Assemble a session's calibration.yaml, the per-session result of record.

    python scripts/assemble_calibration.py SESSION_YAML PAPER_YAML --session-path PATH \
        --out calibration.yaml

Puts the session's identity and sensor next to the blocks the solvers wrote
(`paper`, `applicability`), in the layout of shared/spec/session-format.md.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from linecal import fileio, session, stage


def run(session_yaml, paper_yaml, session_path, out, log_path=None):
    log = stage.start("calibration", log_path)
    meta = session.read_session_meta(session_yaml)
    solved = session.read_yaml_mapping(paper_yaml)
    calibration = {
        "format": 1,
        "session_path": session_path,
        "lens": meta["lens"],
        "session": meta["session"],
        "nominal_focal_length_mm": meta["nominal_focal_length_mm"],
        "source": meta["source"],
        "sensor": meta["sensor"],
        "paper": solved["paper"],
        "applicability": solved["applicability"],
    }
    fileio.write_yaml_atomic(out, calibration, header=f"linecal calibration of {session_path}")
    log.info("wrote %s", out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("session_yaml")
    p.add_argument("paper_yaml")
    p.add_argument("--session-path", required=True, help="the session's path below the data root")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    return stage.main_guard(
        lambda: run(a.session_yaml, a.paper_yaml, a.session_path, a.out), "calibration"
    )


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            sm.input.session_yaml,
            sm.input.paper,
            sm.params.session_path,
            sm.output.calibration,
            stage.snakemake_log(sm),
        ),
        "calibration",
        sm.params.failure,
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
