"""Assemble a session's calibration.yaml, the per-session result of record.

    python scripts/assemble_calibration.py SESSION_DIR PAPER_YAML [--mrcal MRCAL_YAML] \
        --session-path PATH --out calibration.yaml

Puts the session's identity and sensor next to the blocks the solvers wrote
(`paper`, `mrcal`, `applicability`), in the layout of
shared/spec/session-format.md, with the provenance of every input: the raw
captures and turntable log as well as the solvers' outputs.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from linecal import provenance, session
from linecal.workflow import stage


def run(session_files: dict, paper_yaml, session_path, out, mrcal_yaml=None, log_path=None):
    log = stage.start("calibration", log_path)
    meta = session.read_session_meta(session_files["session_yaml"])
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
    }
    inputs = {**session_files, "paper": paper_yaml}
    if mrcal_yaml is not None:
        calibration["mrcal"] = session.read_yaml_mapping(mrcal_yaml)["mrcal"]
        inputs["mrcal"] = mrcal_yaml
    calibration["applicability"] = solved["applicability"]
    prov = provenance.record("calibration", inputs, {"session_path": session_path})
    provenance.write_yaml_with_provenance(
        out, calibration, prov, header=f"linecal calibration of {session_path}"
    )
    log.info("wrote %s", out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("session_dir", type=Path)
    p.add_argument("paper_yaml")
    p.add_argument("--mrcal", help="mrcal.yaml of the generalised fit")
    p.add_argument("--session-path", required=True, help="the session's path below the data root")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    files = {n: a.session_dir / f for n, f in SESSION_FILES.items()}
    return stage.main_guard(
        lambda: run(files, a.paper_yaml, a.session_path, a.out, a.mrcal), "calibration"
    )


SESSION_FILES = {
    "session_yaml": "session.yaml",
    "captures": "captures.png",
    "turntable": "turntable.vnl",
}


def snakemake_main(sm) -> int:
    files = {n: sm.input[n] for n in SESSION_FILES}
    return stage.main_guard(
        lambda: run(
            files,
            sm.input.paper,
            sm.params.session_path,
            sm.output.calibration,
            sm.input.get("mrcal"),
            stage.snakemake_log(sm),
        ),
        "calibration",
        sm.params.failure,
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
