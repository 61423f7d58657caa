"""Extract, track and time every board edge of one session.

    python scripts/extract_edges.py SESSION_DIR --edges OUT/edges.vnl \
        --observations OUT/observations.vnl.gz

Reads session.yaml, captures.png and turntable.vnl (validated together), finds
the sub-pixel and pixel-level position of every edge in every capture, tracks
each edge through its stripe's sweep, and writes
- edges.vnl: one row per edge: u_i in the reference capture and theta_i, the pan
  (minus the reference pan) at which it crosses the image centre u_m, for both
  linecal's variant (sub-pixel, interpolated) and the paper's (pixel-level,
  nearest capture);
- observations.vnl.gz: one row per edge per capture, for fits that use them all
  (gzip-compressed vnlog: ~240k rows for a 6 mm session).
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np

from linecal import LinecalError, edges, fileio, provenance, session, vnlog
from linecal.workflow import stage

EDGE_FORMATS = {"u_ref_px": "%.5f", "theta_deg": "%.7f", "theta_nearest_deg": "%.7f"}
OBS_FORMATS = {
    "pan_deg": "%.7f",
    "u_px": "%.4f",
    "contrast": "%.4f",
    "width_px": "%.3f",
    "fit_rms": "%.5f",
}


def extract(s: session.Session, settings=None, source=None, progress=None):
    """(edges, observations) of a loaded session with the config's `edges` settings."""
    try:
        es = edges.EdgeSettings.from_mapping(settings)
    except (TypeError, ValueError) as e:
        raise LinecalError(
            None, f"bad edges settings in the config ({e})", "see EdgeSettings in linecal/edges.py"
        ) from None
    return edges.extract_session(
        s.image,  # PNG samples: made linear stripe by stripe
        s.stripe,
        s.pan_deg,
        s.reference_row,
        s.u_m_px,
        s.fx_guess_px,
        es,
        source=source,
        progress=progress,
    )


def run(
    session_yaml, captures, turntable, edges_out, observations_out, settings=None, log_path=None
):
    log = stage.start("extract_edges", log_path)
    s = session.load_session_files(session_yaml, captures, turntable)
    log.info(
        "%s: %d captures x %d px, %d stripes", s.directory, *s.image.shape, len(s.reference_row)
    )
    edge_table, obs_table = extract(s, settings, str(captures), progress=log.info)
    ref = edge_table["in_reference"].astype(bool)
    crossed = ref & np.isfinite(edge_table["theta_deg"])
    log.info(
        "%d edge tracks, %d in the reference captures, %d reach u_m; %d observations",
        len(edge_table["edge"]),
        int(ref.sum()),
        int(crossed.sum()),
        len(obs_table["row"]),
    )
    comments = [
        f"linecal edges of {s.directory}",
        f"image centre u_m = {s.u_m_px} px",
        "theta: pan at the u_m crossing minus the reference pan, degrees",
    ]
    prov = provenance.record(
        "extract_edges",
        {"session_yaml": session_yaml, "captures": captures, "turntable": turntable},
        {"edges": dict(settings or {})},
    )
    edges_text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(edge_table, EDGE_FORMATS, comments), prov
    )
    obs_text = provenance.vnlog_text_with_provenance(
        vnlog.format_table(obs_table, OBS_FORMATS, comments[:1]), prov
    )
    fileio.write_bytes_atomic(observations_out, vnlog.encode(obs_text, observations_out))
    fileio.write_bytes_atomic(edges_out, vnlog.encode(edges_text, edges_out))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "session_dir", help="session directory (session.yaml, captures.png, turntable.vnl)"
    )
    p.add_argument("--edges", required=True, help="edges.vnl to write")
    p.add_argument("--observations", required=True, help="observations.vnl to write")
    a = p.parse_args(argv)
    d = Path(a.session_dir)
    return stage.main_guard(
        lambda: run(
            d / "session.yaml", d / "captures.png", d / "turntable.vnl", a.edges, a.observations
        ),
        "extract_edges",
    )


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            sm.input.session_yaml,
            sm.input.captures,
            sm.input.turntable,
            sm.output.edges,
            sm.output.observations,
            dict(sm.params.settings),
            stage.snakemake_log(sm),
        ),
        "extract_edges",
        sm.params.failure,
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
