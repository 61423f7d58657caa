"""Solve one session by the paper's angle-measurement method (Sections 2.2-2.4).

    python scripts/solve_paper.py SESSION_DIR/session.yaml EDGES.vnl --out paper.yaml \
        [--edges-variant subpixel|pixel]

Pools (u_i, theta_i) of every edge seen in the reference captures of every
stripe, runs the paper's solver (eqs. 5-11 and 16, with the iterations of
Sections 2.2 and 2.4) and its applicability check (Section 3.3), and writes
paper.yaml with the result and every round of both iterations. A session that
does not converge is an error (the paper: the data are wrong, recapture);
one outside Section 3.3's range is solved but marked `ok: false`.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np

from linecal import LinecalError, paper, provenance, session, vnlog
from linecal.workflow import stage

VARIANTS = {
    "subpixel": ("u_ref_px", "theta_deg"),
    "pixel": ("u_ref_pixel_px", "theta_nearest_deg"),
}


def run(session_yaml, edges_vnl, out, solver=None, edges_variant="subpixel", log_path=None):
    log = stage.start("solve_paper", log_path)
    meta = session.read_session_meta(session_yaml)
    table = vnlog.read_numeric(edges_vnl, ("in_reference", *VARIANTS[edges_variant]))
    u_col, theta_col = VARIANTS[edges_variant]
    use = (table["in_reference"] == 1) & np.isfinite(table[u_col]) & np.isfinite(table[theta_col])
    u_px, theta_rad = table[u_col][use], np.radians(table[theta_col][use])
    u_m = float(meta["sensor"]["image_center_px"])
    log.info("%d edges (%s variant), u_m = %.2f px", int(use.sum()), edges_variant, u_m)
    sol = paper.solve_paper(u_px, theta_rad, u_m, paper.PaperSettings.from_mapping(solver))
    for r in sol.joint_history:
        log.info(
            "Section 2.4 round %d: fx %.3f u0 %.3f k1 %.5f k2 %.5f",
            r.iteration,
            r.fx_px,
            r.u0_px,
            r.k1,
            r.k2,
        )
    appl = paper.applicability(
        sol.fx_px, sol.u0_px, int(meta["sensor"]["pixels"]), float(meta["turntable"]["step_deg"])
    )
    if not sol.converged and appl["ok"]:
        raise LinecalError(
            edges_vnl,
            f"the paper's solver did not converge ({sol.message})",
            "recapture the session (the paper, Section 2.2: a solve that does not "
            "converge means the data are wrong)",
        )
    if not sol.converged:
        # outside Section 3.3's range the method makes no claim: not converging there
        # says so, it does not say the data are wrong; the generalised fit still runs
        log.warning(
            "the paper's solver did not converge, as Section 3.3 warns for a lens outside "
            "its range; its block is kept with converged: false and left out of Tables 1-5"
        )
    if not appl["ok"]:
        log.warning(
            "outside the paper's stated range (Section 3.3): beta %.5f deg <= alpha "
            "%.5f deg; results are marked applicability.ok: false",
            appl["beta_deg"],
            appl["alpha_deg"],
        )
    unc = paper.paper_uncertainty(u_px, theta_rad, u_m, sol)
    block = {**sol.to_dict(), "edges_variant": edges_variant}
    block.update({k: unc[k] for k in ("fx_sigma_px", "u0_sigma_px", "k1_sigma", "k2_sigma")})
    block["covariance_fx_u0_k1_k2"] = unc["covariance"]
    prov = provenance.record(
        "solve_paper",
        {"session_yaml": session_yaml, "edges": edges_vnl},
        {"paper_solver": dict(solver or {}), "paper_edges": edges_variant},
    )
    provenance.write_yaml_with_provenance(
        out,
        {"paper": block, "applicability": appl},
        prov,
        header=f"the paper's solver on {edges_vnl}",
    )
    log.info(
        "fx %.2f px, u0 %.2f px, k1 %.5f, k2 %.5f after %d rounds",
        sol.fx_px,
        sol.u0_px,
        sol.k1,
        sol.k2,
        sol.iterations,
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("session_yaml")
    p.add_argument("edges", help="edges.vnl of the session (scripts/extract_edges.py)")
    p.add_argument("--out", required=True, help="paper.yaml to write")
    p.add_argument("--edges-variant", choices=sorted(VARIANTS), default="subpixel")
    a = p.parse_args(argv)
    return stage.main_guard(
        lambda: run(a.session_yaml, a.edges, a.out, edges_variant=a.edges_variant), "solve_paper"
    )


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            sm.input.session_yaml,
            sm.input.edges,
            sm.output.solution,
            dict(sm.params.solver),
            sm.params.edges_variant,
            stage.snakemake_log(sm),
        ),
        "solve_paper",
        sm.params.failure,
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
