"""Observation-level sweeps of the built-in simulator, for the tools' predictions and checks.

    sim = simulate.simulate_session(spec, seeds, make_image=False)
    obs = observations(sim, edge_noise_px=0.03, rng=rng)   # what linefit.fit_session reads
    truth = truth_geometry(sim)                            # for linefit.cramer_rao_bound
    meta = session_meta(sim)                               # session.yaml, u_m stated

The simulator's exact edge positions (`sweeps[i]["u_true_px"]`) plus iid
Gaussian edge noise, each edge observed while it is at least the edge
extractor's fit window (`EdgeSettings.window_half_px`) from either end of the
line: the fit's view of a session without rendering it (the accuracy
benchmark's observation-level simulator does the same, and measures the edge
noise of rendered sessions). Only `linecal.simulate`, `linecal.edges`'
settings and `linecal.headframe` are used.
"""

from __future__ import annotations

import numpy as np

from linecal import headframe
from linecal.edges import EdgeSettings


def _observable(u_true, pixels: int, window_half_px: int) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return (
            np.isfinite(u_true)
            & (u_true >= window_half_px)
            & (u_true <= pixels - 1 - window_half_px)
        )


def observations(sim, edge_noise_px: float, rng: np.random.Generator, window_half_px=None) -> dict:
    """{row, stripe, edge, pan_deg, u_px, u_pixel_px} of a `make_image=False` session, one
    record per observed edge per capture (edge-major within a stripe, as the edge stage)."""
    w = int(EdgeSettings().window_half_px if window_half_px is None else window_half_px)
    pixels = int(sim.meta["sensor"]["pixels"])
    parts, row0 = [], 0
    for stripe, sw in enumerate(sim.sweeps, start=1):
        u_true = sw["u_true_px"]
        valid = _observable(u_true, pixels, w)
        u = u_true + rng.normal(0.0, edge_noise_px, u_true.shape)
        new_id = np.cumsum(valid.any(axis=0)) - 1
        col, cap = np.nonzero(valid.T)
        parts.append(
            {
                "row": row0 + cap,
                "stripe": np.full(cap.size, stripe, dtype=np.int64),
                "edge": new_id[col],
                "pan_deg": sw["reading_deg"][cap],
                "u_px": u[cap, col],
                "u_pixel_px": np.round(u[cap, col]),
            }
        )
        row0 += u_true.shape[0]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def truth_geometry(sim, window_half_px=None) -> dict:
    """The true sweep geometry in the terms of `linefit.cramer_rao_bound` (per stripe
    the bearings of the observed edges, psi, the reference reading, the pan errors, the
    board's normal distance, the first row; fx, u0, k1, k2, c_x, c_z in the camera frame)."""
    w = int(EdgeSettings().window_half_px if window_half_px is None else window_half_px)
    t = sim.truth
    intr = t["intrinsics"]
    c_x, c_z = headframe.head_to_camera(
        *t["geometry"]["axis_offset_mm"], float(np.arctan(t["tan_theta0"]))
    )
    pixels = int(sim.meta["sensor"]["pixels"])
    stripes, first_row = {}, 0
    for stripe, sw in enumerate(sim.sweeps, start=1):
        seen = _observable(sw["u_true_px"], pixels, w).any(axis=0)
        b = np.asarray(sw["b"], dtype=float)
        n = np.array([b[1], -b[0]])
        p0 = np.asarray(sw["p0_mm"], dtype=float)
        if n @ p0 < 0:
            n = -n
        reading = sw["reading_deg"]
        stripes[stripe] = {
            "bearing_rad": np.arctan2(sw["px_mm"], sw["pz_mm"])[seen],
            "psi_rad": float(np.arctan2(n[0], n[1])),
            "normal_distance_mm": float(n @ p0),
            "reference_reading_deg": float(reading[0]),
            "pan_error_deg": sw["phys_deg"] - (reading - reading[0]),
            "first_row": first_row,
            "tilt_deg": float(t["geometry"]["stripes"][stripe - 1]["tilt_deg"]),
        }
        first_row += reading.size
    return {
        "fx": float(intr["fx_px"]),
        "u0": float(intr["u0_px"]),
        "k1": float(intr["k1"]),
        "k2": float(intr["k2"]),
        "c_x": float(c_x),
        "c_z": float(c_z),
        "stripes": stripes,
        # revision 3: the head's common elevation offset (tilt zero + pitch), deg
        **({"head": dict(t["head"])} if "head" in t else {}),
    }


def session_meta(sim) -> dict:
    """session.yaml of `sim` with the sensor's centre `image_center_px` (u_m) stated."""
    meta = {**sim.meta, "sensor": dict(sim.meta["sensor"])}
    meta["sensor"].setdefault("image_center_px", (int(meta["sensor"]["pixels"]) - 1) / 2)
    return meta


def simulated_sweep(simulation: dict, lens_key: str, index: int, noise_px: float, lens=None):
    """(obs, meta, sim) of synthetic session `index` of catalog lens `lens_key` at the
    observation level; `lens` overrides the catalog's fx_px, u0_px, k1, k2 (a refocus, a
    different lens of the same label)."""
    from linecal import simulate

    spec, seeds = simulate.session_spec(simulation, lens_key, index)
    if lens:
        spec["lens"] = {**spec["lens"], **lens}
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    rng = np.random.default_rng(np.random.SeedSequence([index, 24]))
    return observations(sim, noise_px, rng), session_meta(sim), sim
