"""Observation-level sessions: the simulator's exact edge positions plus edge noise, no image.

    sim = simulate.simulate_session(spec, seeds, make_image=False)
    edges, obs = observe(sim, edge_noise_px=0.03, rng=rng)   # the columns of the edge stage
    truth = truth_geometry(sim)                               # for linefit.cramer_rao_bound

The benchmarks need thousands of sessions; rendering and extracting each would
take hours. `observe` replaces the image and the edge extractor by their
measured behaviour on rendered sessions (README, "Edges"):

- a sub-pixel edge is the true position plus iid Gaussian noise of
  `edge_noise_px` (the extractor's error on the simulator's default imaging is
  0.024-0.037 px RMS, and the fit's residual 0.028-0.030 px);
- a pixel-level edge (the paper's) is that position rounded to the nearest
  pixel centre (on rendered sessions u_pixel - u_px spans +-0.5 px, sd 0.29 px);
- an edge is observed while it is at least `window_half_px` from either end of
  the line (the extractor's fit window), and tracked without error.

What it leaves out, and the rendered validation in the benchmark measures: the
extractor's position-dependent errors (PRNU, vignetting, the neighbour margin),
which are common to every edge crossing the same pixels, and tracking failures.
The crossings come from the edge stage's own function (`edges.locate_crossings`,
with theta_sigma_deg).
"""

from __future__ import annotations

import numpy as np

from linecal import edges as edges_mod
from linecal.edges import EdgeSettings
from linecal.tools import sweeps


def _crossings(edge, pan_rel_deg, u_px, u_pixel_px, n_edges: int, u_m_px: float, st):
    """(theta_deg, theta_sigma_deg, theta_nearest_deg, reason) by the edge stage's function."""
    c = edges_mod.locate_crossings(edge, pan_rel_deg, u_px, u_pixel_px, n_edges, u_m_px, st)
    return c.theta_deg, c.theta_sigma_deg, c.theta_nearest_deg, c.reason


def _observable(u_true, pixels: int, settings: EdgeSettings) -> np.ndarray:
    """Where an edge is observed: in front of the camera, window_half_px from either end."""
    w = int(settings.window_half_px)
    with np.errstate(invalid="ignore"):
        return np.isfinite(u_true) & (u_true >= w) & (u_true <= pixels - 1 - w)


def observe(
    sim, edge_noise_px: float, rng: np.random.Generator, settings: EdgeSettings | None = None
):
    """(edges, observations) of a `make_image=False` session, as `edges.extract_session`
    returns them (the columns the solvers read), with edge noise from `rng`."""
    st = settings or EdgeSettings()
    pixels = int(sim.meta["sensor"]["pixels"])
    u_m = float(sim.meta["sensor"].get("image_center_px", (pixels - 1) / 2))
    obs_parts, edge_parts = [], []
    row0 = 0
    for stripe, sw in enumerate(sim.sweeps, start=1):
        u_true = sw["u_true_px"]
        n_cap = u_true.shape[0]
        valid = _observable(u_true, pixels, st)
        u = u_true + rng.normal(0.0, edge_noise_px, u_true.shape)
        u_pixel = np.round(u)
        seen = valid.any(axis=0)
        new_id = np.cumsum(seen) - 1
        n_edges = int(seen.sum())
        col, cap = np.nonzero(valid.T)  # edge-major, then by capture (the stage's order)
        edge = new_id[col]
        reading = sw["reading_deg"]
        pan_rel = reading - reading[0]
        theta, theta_sigma, theta_nearest, reason = _crossings(
            edge, pan_rel[cap], u[cap, col], u_pixel[cap, col], n_edges, u_m, st
        )
        ref_valid = valid[0, seen]
        obs_parts.append(
            {
                "row": row0 + cap,
                "stripe": np.full(cap.size, stripe, dtype=np.int64),
                "edge": edge,
                "pan_deg": reading[cap],
                "u_px": u[cap, col],
                "u_pixel_px": u_pixel[cap, col],
            }
        )
        edge_parts.append(
            {
                "stripe": np.full(n_edges, stripe, dtype=np.int64),
                "edge": np.arange(n_edges),
                "in_reference": ref_valid.astype(np.int64),
                "u_ref_px": np.where(ref_valid, u[0, seen], np.nan),
                "u_ref_pixel_px": np.where(ref_valid, u_pixel[0, seen], np.nan),
                "theta_deg": theta,
                "theta_sigma_deg": theta_sigma,
                "theta_nearest_deg": theta_nearest,
                "n_obs": np.bincount(edge, minlength=n_edges),
                "reason": reason,
            }
        )
        if "head" in sim.truth:  # revision 3: the tilt reading of each observation's capture
            obs_parts[-1]["tilt_deg"] = np.full(
                cap.size, sim.truth["geometry"]["stripes"][stripe - 1]["tilt_deg"]
            )
        row0 += n_cap
    join = lambda parts: {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}  # noqa: E731
    return join(edge_parts), join(obs_parts)


def truth_geometry(sim, settings: EdgeSettings | None = None) -> dict:
    """The true sweep geometry in the terms of `linefit.cramer_rao_bound`.

    Per stripe (1-based, as in the observations): `bearing_rad` of each observed
    edge (the order of `observe`'s edge ids) and `psi_rad`, the board normal,
    both in the world frame of the stripe's reference capture; `reference_reading_deg`;
    `pan_error_deg` of each capture (physical pan minus the reading difference);
    `normal_distance_mm`, the board line's distance from the pan axis;
    `first_row`, the row of its first (reference) capture. Plus the
    true `fx`, `u0`, `k1`, `k2` and the projection centre `c_x`, `c_z` (mm); each
    stripe's `tilt_deg` and, on a head, `head`. One implementation:
    `linecal.tools.sweeps.truth_geometry` (the planning tool's), at `observe`'s window.
    """
    window = (settings or EdgeSettings()).window_half_px  # the settings `observe` was given
    return sweeps.truth_geometry(sim, window)
