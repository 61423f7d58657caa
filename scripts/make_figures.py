"""Draw the figures of one session, or of all sessions per lens, as PNG files.

    python scripts/make_figures.py --calibration RES/calibration.yaml --edges RES/edges.vnl \
        --observations RES/observations.vnl.gz --captures DATA/captures.png \
        [--turntable DATA/turntable.vnl] [--residuals RES/residuals.vnl] \
        --out results/figures/sessions/PATH
    python scripts/make_figures.py --calibration RES1/calibration.yaml RES2/... \
        --out results/figures/lenses

Per session (one --calibration with --edges, --observations, --captures):
residuals.png (both methods against u), distortion.png (displacement across
the sensor, mrcal's 1-sigma band), convergence.png (Tables 2-3 as plots),
sweep.png (one stripe's captures with the detected edges). Aggregate (any
number of --calibration): repeatability.png (fx, u0 per session of each lens)
and applicability.png (Section 3.3). A calibration.yaml without an `mrcal:`
block, or no --residuals, gives the paper method's figures alone. Each PNG is
written atomically, with its provenance in <name>.png.provenance.yaml.
"""

import argparse
import importlib.metadata
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np

from linecal import LinecalError, provenance, session, vnlog
from linecal.plots import figures
from linecal.workflow import stage

SESSION_FIGURES = ("residuals", "distortion", "convergence", "sweep")
AGGREGATE_FIGURES = ("repeatability", "applicability")
OBS_COLUMNS = ("row", "u_px", "polarity")
RESIDUAL_COLUMNS = ("u_px", "residual_px", "rejected")


def read_calibration(path) -> dict:
    cal = session.read_yaml_mapping(path, "calibration.yaml")
    missing = [k for k in ("lens", "session", "sensor", "paper") if k not in cal]
    if missing or not isinstance(cal.get("paper"), dict):
        raise LinecalError(
            path,
            f"no {', '.join(missing) or 'paper'} in calibration.yaml",
            "pass the calibration.yaml written by scripts/assemble_calibration.py",
        )
    if not isinstance(cal.get("mrcal"), dict):
        cal.pop("mrcal", None)  # absent (or not a block): the paper method alone
    return cal


def read_residuals(path) -> dict | None:
    """residuals.vnl of the mrcal fit as float columns; None when it holds no rows."""
    if path is None:
        return None
    table = vnlog.read_numeric(path, RESIDUAL_COLUMNS)
    return table if table["u_px"].size else None


def _label(cal: dict) -> str:
    return f"{cal.get('session_path') or cal['lens'] + '/' + cal['session']} ({cal['lens']})"


def _record(name: str, inputs: dict, settings: dict) -> dict:
    return provenance.record(
        name,
        {k: v for k, v in inputs.items() if v is not None},
        settings,
        extra={"matplotlib": importlib.metadata.version("matplotlib")},
    )


def run_session(
    calibration,
    edges,
    observations,
    captures,
    turntable,
    outputs: dict,
    residuals=None,
    max_rows: int = 300,
    log_path=None,
):
    """The four session figures; `outputs` maps each of SESSION_FIGURES to its PNG path."""
    log = stage.start("session_figures", log_path)
    cal = read_calibration(calibration)
    label, paper, mrcal = _label(cal), cal["paper"], cal.get("mrcal")
    pixels = int(cal["sensor"]["pixels"])
    if mrcal is None:
        log.info("%s: no mrcal block in %s: the paper method alone", label, calibration)
    edge_table = vnlog.read_numeric(edges, figures.EDGE_COLUMNS)
    res = figures.paper_residuals(edge_table, paper)
    mrcal_res = read_residuals(residuals)
    if residuals is not None and mrcal_res is None:
        log.info("%s: %s holds no observations", label, residuals)
    figures.residuals_figure(outputs["residuals"], res, mrcal_res, pixels, label)
    figures.distortion_figure(outputs["distortion"], pixels, paper, mrcal, label)
    figures.convergence_figure(outputs["convergence"], paper, label)
    image = session.read_captures(captures, pixels)
    table = session.read_turntable(turntable, captures=image.shape[0])
    obs = vnlog.read_numeric(observations, OBS_COLUMNS)
    u_m = float(cal["sensor"].get("image_center_px", (pixels - 1) / 2))
    figures.sweep_figure(
        outputs["sweep"],
        image,
        table["stripe"],
        table["pan_deg"],
        _reference_rows(table),
        obs,
        u_m,
        max_rows=max_rows,
        title=label,
    )
    inputs = {
        "calibration": calibration,
        "edges": edges,
        "observations": observations,
        "captures": captures,
        "turntable": turntable,
        "residuals": residuals,
    }
    prov = _record("session_figures", inputs, {"max_rows": max_rows})
    for name in SESSION_FIGURES:
        provenance.write_sidecar(outputs[name], prov)
        log.info("wrote %s", outputs[name])


def _reference_rows(turntable: dict) -> dict[int, int]:
    ref = turntable["reference"]
    rows, stripes = turntable["row"], turntable["stripe"]
    return {int(s): int(rows[ref & (stripes == s)][0]) for s in np.unique(stripes)}


def run_aggregate(calibrations, outputs: dict, log_path=None):
    """repeatability.png and applicability.png from every session's calibration.yaml."""
    log = stage.start("aggregate_figures", log_path)
    if not calibrations:
        raise LinecalError(None, "no calibration.yaml given", "pass at least one --calibration")
    sessions = [figures.session_summary(read_calibration(c)) for c in calibrations]
    with_mrcal = sum(s["mrcal"] is not None for s in sessions)
    log.info("%d sessions, %d with an mrcal fit", len(sessions), with_mrcal)
    figures.repeatability_figure(outputs["repeatability"], sessions)
    figures.applicability_figure(outputs["applicability"], sessions)
    prov = _record("aggregate_figures", {"calibrations": list(calibrations)}, {})
    for name in AGGREGATE_FIGURES:
        provenance.write_sidecar(outputs[name], prov)
        log.info("wrote %s", outputs[name])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calibration", nargs="+", required=True, help="calibration.yaml file(s)")
    p.add_argument("--edges", help="edges.vnl of the session (per-session mode)")
    p.add_argument("--observations", help="observations.vnl.gz of the session")
    p.add_argument("--captures", help="captures.png of the session")
    p.add_argument("--turntable", help="turntable.vnl of the session (default: beside captures)")
    p.add_argument("--residuals", help="residuals.vnl of the mrcal fit (optional)")
    p.add_argument("--max-rows", type=int, default=300, help="captures in the sweep figure")
    p.add_argument("--out", required=True, type=Path, help="folder for the PNG files")
    a = p.parse_args(argv)
    per_session = [a.edges, a.observations, a.captures]
    if any(per_session):
        if not all(per_session) or len(a.calibration) != 1:
            p.error("per-session mode needs one --calibration, --edges, --observations, --captures")
        outputs = {n: a.out / f"{n}.png" for n in SESSION_FIGURES}
        turntable = a.turntable or Path(a.captures).with_name("turntable.vnl")
        return stage.main_guard(
            lambda: run_session(
                a.calibration[0],
                a.edges,
                a.observations,
                a.captures,
                turntable,
                outputs,
                residuals=a.residuals,
                max_rows=a.max_rows,
            ),
            "session_figures",
        )
    outputs = {n: a.out / f"{n}.png" for n in AGGREGATE_FIGURES}
    return stage.main_guard(lambda: run_aggregate(a.calibration, outputs), "aggregate_figures")


def snakemake_main(sm) -> int:
    log = stage.snakemake_log(sm)
    if sm.rule == "aggregate_figures":
        outputs = {n: sm.output[n] for n in AGGREGATE_FIGURES}
        return stage.main_guard(
            lambda: run_aggregate(list(sm.input.calibrations), outputs, log), sm.rule
        )
    outputs = {n: sm.output[n] for n in SESSION_FIGURES}
    return stage.main_guard(
        lambda: run_session(
            sm.input.calibration,
            sm.input.edges,
            sm.input.observations,
            sm.input.captures,
            sm.input.turntable,
            outputs,
            residuals=sm.input.get("residuals"),
            max_rows=int(sm.params.get("max_rows", 300)),
            log_path=log,
        ),
        sm.rule,
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
