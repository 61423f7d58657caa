"""Check one session directory before a run: the data contract, then its edges.

    summary = check_session("data/lab/16mm-2026-12/s01", data_root="data")   # SessionCheck
    summary.stripes[0].reach_u_m, summary.applicability["ok"]
    print(format_summary(summary))

Reads session.yaml, captures.png and turntable.vnl with every check the
workflow makes (linecal.session.load_session_files; with a data root also the
session path rules), extracts the edges as the extract_edges rule does
(default edge settings) and summarises, per stripe, the captures, the pan
range, the edges of the reference capture and how many of them reach the
image centre u_m, then Section 3.3's applicability estimate from the nominal
focal length (fx = f / pixel pitch, u0 = u_m). Writes nothing.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal import session
from linecal.applicability import assess
from linecal.errors import LinecalError
from linecal.workflow import steps

MIN_STRIPES = 10  # the paper, Section 3.2: ten or more groups of stripe information
MIN_REACH = 4  # reference edges of a stripe that should reach u_m


@dataclass(frozen=True)
class StripeCheck:
    """One stripe of a session: its captures, pan range and edges."""

    stripe: int
    captures: int
    pan_min_deg: float
    pan_max_deg: float
    reference_pan_deg: float
    reference_edges: int  # edges in the stripe's reference capture
    reach_u_m: int  # of those, the edges whose track reaches the image centre u_m


@dataclass(frozen=True)
class SessionCheck:
    """What `check_session` found in a session directory."""

    directory: str
    lens: str
    session: str
    source: str
    pixels: int
    pixel_pitch_um: float
    u_m_px: float
    captures: int
    bit_depth: int
    nominal_focal_length_mm: float
    fx_nominal_px: float
    observations: int
    tracks: int
    stripes: list[StripeCheck]
    applicability: dict  # Section 3.3 from the nominal focal length (applicability.assess)


def load_checked(directory: Path, data_root) -> session.Session:
    """The session in `directory`, every file inside `data_root` (symlinks resolved) or,
    without one, inside the session folder itself."""
    if data_root is None:
        _files_inside(Path(directory))
        return session.load_session_files(
            directory / "session.yaml", directory / "captures.png", directory / "turntable.vnl"
        )
    try:
        rel = Path(os.path.abspath(directory)).relative_to(os.path.abspath(data_root))
    except ValueError:
        raise LinecalError(
            directory, f"not below the data root {data_root}", "give a session below it"
        ) from None
    return session.load_session(data_root, rel.as_posix())


def _files_inside(directory: Path) -> None:
    for name in (*session.SESSION_FILES, *session.OPTIONAL_FILES):
        session.check_inside(
            directory / name,
            directory,
            "the session folder",
            "copy the file into the session folder, or give --data-root to allow links "
            "within the data root",
        )


def check_session(directory, data_root=None) -> SessionCheck:
    """Validate the session (with `data_root`, its path too) and extract its edges as the
    workflow does; a LinecalError (file, problem, fix) on bad input."""
    directory = Path(directory)
    s = load_checked(directory, data_root)
    edge_table, obs = steps.session_edges(s, source=str(directory / "captures.png"))
    in_ref = edge_table["in_reference"].astype(bool)
    crossed = in_ref & np.isfinite(edge_table["theta_deg"])
    stripes = []
    for sid, ref_row in sorted(s.reference_row.items()):
        rows = s.stripe == sid
        mine = edge_table["stripe"] == sid
        pan = s.pan_deg[rows]
        stripes.append(
            StripeCheck(
                stripe=sid,
                captures=int(rows.sum()),
                pan_min_deg=float(pan.min()),
                pan_max_deg=float(pan.max()),
                reference_pan_deg=float(s.pan_deg[ref_row]),
                reference_edges=int((in_ref & mine).sum()),
                reach_u_m=int((crossed & mine).sum()),
            )
        )
    meta = s.meta
    return SessionCheck(
        directory=str(directory),
        lens=meta["lens"],
        session=meta["session"],
        source=meta["source"],
        pixels=s.pixels,
        pixel_pitch_um=s.pixel_pitch_um,
        u_m_px=s.u_m_px,
        captures=int(s.image.shape[0]),
        bit_depth=8 if s.image.dtype == np.uint8 else 16,
        nominal_focal_length_mm=float(meta["nominal_focal_length_mm"]),
        fx_nominal_px=s.fx_guess_px,
        observations=len(obs["row"]),
        tracks=len(edge_table["edge"]),
        stripes=stripes,
        # before a run only the nominal focal length is known (the run's verdict is the fit's)
        applicability=assess(
            meta["nominal_focal_length_mm"], s.pixel_pitch_um, s.pixels, s.u_m_px, s.step_deg
        ).of_record,
    )


def format_summary(s: SessionCheck) -> str:
    """The summary as the lines `linecal-check` prints."""
    out = [
        f"{s.directory}: lens {s.lens}, session {s.session} ({s.source})",
        f"  sensor {s.pixels} px x {s.pixel_pitch_um:g} um, u_m = {s.u_m_px:g} px; "
        f"{s.captures} captures ({s.bit_depth}-bit), {len(s.stripes)} stripes",
        f"  {s.tracks} edge tracks, {s.observations} edge observations",
        "",
        "  stripe  captures   pan min   pan max  reference pan  reference  reaching",
        "                       (deg)     (deg)          (deg)      edges       u_m",
    ]
    for t in s.stripes:
        out.append(
            f"  {t.stripe:>6}  {t.captures:>8}  {t.pan_min_deg:>+8.3f}  "
            f"{t.pan_max_deg:>+8.3f}  {t.reference_pan_deg:>+13.3f}  "
            f"{t.reference_edges:>9}  {t.reach_u_m:>8}"
        )
    ref = sum(t.reference_edges for t in s.stripes)
    reach = sum(t.reach_u_m for t in s.stripes)
    out.append(f"  {'all':>6}  {s.captures:>8}  {'':>33}  {ref:>9}  {reach:>8}")
    a = s.applicability
    verdict = "ok (beta > alpha)" if a["ok"] else "OUTSIDE Section 3.3 (beta <= alpha)"
    out += [
        "",
        f"  applicability (Section 3.3), estimated from the nominal focal length "
        f"{s.nominal_focal_length_mm:g} mm (fx = {s.fx_nominal_px:.1f} px, u0 = u_m):",
        f"    beta = {a['beta_deg']:.5f} deg per pixel, turntable step alpha = "
        f"{a['alpha_deg']:g} deg: {verdict}",
    ]
    few = [t.stripe for t in s.stripes if t.reach_u_m < MIN_REACH]
    out += [f"  note: {n}" for n in _notes(s, few)]
    out.append("  ready to run" if not few else "  can run; see the notes")
    return "\n".join(out)


def _notes(s: SessionCheck, few: list[int]) -> list[str]:
    notes = []
    if len(s.stripes) < MIN_STRIPES:
        notes.append(f"{len(s.stripes)} stripes: the paper asks for ten or more")
    if few:
        notes.append(
            f"stripe(s) {few}: fewer than {MIN_REACH} reference edges reach u_m; widen the sweep"
        )
    if not s.applicability["ok"]:
        notes.append(
            "an estimate: the run decides from the fitted fx (calibration.yaml applicability); "
            "if that too gives beta <= alpha the session is solved but marked ok: false"
        )
    return notes
