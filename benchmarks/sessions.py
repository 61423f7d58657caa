"""The sessions of an accuracy-benchmark scenario, as the methods see them.

    for data in seed_sessions(simulation, bench, sc, seed, rendered, edge_settings):
        data.edges, data.obs, data.truth, data.meta     # one SessionData per estimate

A seed of a `session` scenario is one simulator session; of a `fixed_pattern`
scenario one rendered session with flat/dark captures, seen twice (edges
extracted raw and flat-field corrected); of a `mount` scenario one mount, a
session per board distance. Observation-level sessions come from
`benchmarks.obsim`; rendered ones from `linecal.simulate` images through
the edge stage's own function (`edges.extract_session`), flat-field corrected
by `linecal.flatfield.FlatField` as the workflow's edge stage does.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from benchmarks import obsim
from benchmarks.design import Scenario, head_spec
from linecal import edges as edges_mod
from linecal import head, paper, render, simulate
from linecal.errors import LinecalError
from linecal.flatfield import FlatField


@dataclass(frozen=True)
class SessionData:
    """One session's edges and observations, with what the benchmark knows about it."""

    sim: simulate.SimulatedSession
    meta: dict  # session.yaml, with sensor.image_center_px
    truth: dict  # obsim.truth_geometry
    data: str  # "observations" or "rendered"
    flat_field: str  # "" (no flat captured), "raw" (not applied) or "corrected"
    noise_px: float | None  # the edge noise the observations were made with (None: rendered)
    edges: dict | None = None  # None where the edge stage refused the session
    obs: dict | None = None
    failure: str = ""  # the edge stage's refusal

    @property
    def u_m_px(self) -> float:
        return float(self.meta["sensor"]["image_center_px"])

    @property
    def pixels(self) -> int:
        return int(self.meta["sensor"]["pixels"])

    @property
    def board_distance_mm(self) -> float:
        return float(self.meta["board"]["distance_mm"])

    def ideal_observations(self, settings: edges_mod.EdgeSettings | None) -> dict:
        """Noise-free observations of the true geometry (for the bounds: a rendered session's
        edge ids are the tracker's, not the truth's)."""
        if self.data == "observations":
            return self.obs
        return obsim.observe(self.sim, 0.0, np.random.default_rng(0), settings)[1]


def crossing_bias_px(data: SessionData, settings: edges_mod.EdgeSettings | None) -> float:
    """The error common to the edge positions where the crossings are measured (around
    u_m): measured minus true position, px, averaged over the edges with a crossing.

    Each edge's crossing theta_i against its crossing in the noise-free observations of
    the same session (the same captures, pan errors and crossing fit: all but the
    position errors cancel), b_i = du/dtheta(u_m) (theta_i - theta_ideal_i), eq. 15 at
    the true intrinsics; edges matched by their position in the reference capture
    (within 0.5 px). A PRNU or shading pattern biases every b_i alike; the paper's u0
    then moves by -b times `paper_study.common_offset_sensitivity` (crossings at u_m - b).
    NaN without edges."""
    if data.edges is None:
        return math.nan
    ideal = obsim.observe(data.sim, 0.0, np.random.default_rng(0), settings)[0]
    t = data.truth
    slope = paper.eq15_model(np.zeros(1), data.u_m_px, [t["fx"], t["u0"], t["k1"], t["k2"]])[2][0]
    b = []
    for stripe in np.unique(data.edges["stripe"]):
        mine = [solver_mask(e) & (np.asarray(e["stripe"]) == stripe) for e in (data.edges, ideal)]
        u, u_ideal = data.edges["u_ref_px"][mine[0]], ideal["u_ref_px"][mine[1]]
        if not u.size or not u_ideal.size:
            continue
        j = np.argmin(np.abs(u[:, None] - u_ideal[None, :]), axis=1)
        near = np.abs(u - u_ideal[j]) < 0.5
        d_theta = data.edges["theta_deg"][mine[0]][near] - ideal["theta_deg"][mine[1]][j[near]]
        b.append(slope * np.radians(d_theta))
    b = np.concatenate(b) if b else np.zeros(0)
    return float(np.mean(b)) if b.size else math.nan


def solver_mask(edges: Mapping) -> np.ndarray:
    """The edges the paper block uses: in the reference capture, with a sub-pixel crossing."""
    return edges_mod.solver_edges(edges, "subpixel")


def session_meta(sim) -> dict:
    """session.yaml of `sim` with the sensor's centre `image_center_px` (u_m)."""
    meta = {**sim.meta, "sensor": dict(sim.meta["sensor"])}
    meta["sensor"]["image_center_px"] = (int(meta["sensor"]["pixels"]) - 1) / 2
    return meta


def _mount_simulation(simulation: Mapping, sc: Scenario) -> dict:
    """The simulation block whose catalog lens `sc.lens` is a mount of `sc`'s distances
    (one session each) and offset, on one board printed for all of them."""
    sim_cfg = copy.deepcopy(dict(simulation))
    entry = sim_cfg["catalog"][sc.lens]
    entry["mount"] = {
        "distances_mm": list(sc.distances_mm),
        "sessions_per_mount": len(sc.distances_mm),
        "axis_offset_mm": [0.0, sc.offset_mm],
    }
    entry["board"] = {**entry.get("board", {}), "same_layout": True}
    return sim_cfg


def session_spec(simulation: Mapping, bench: Mapping, sc: Scenario, seed: int, session: int = 1):
    """(spec, seed sequence) of session `session` (1-based, mounts only) of seed `seed`:
    the catalog lens with the scenario's stride and offset (and PRNU, flat/dark
    captures, mount, pan-over-tilt head: `design.head_spec`). Seeds are shared by
    scenarios of the same lens and kind (common random numbers: factor effects are
    not masked by seed-to-seed spread)."""
    sim_cfg = {**simulation, "seed": int(bench["seed"])}
    if sc.is_mount:
        n = len(sc.distances_mm)
        spec, seeds = simulate.session_spec(
            _mount_simulation(sim_cfg, sc), sc.lens, (seed - 1) * n + session
        )
    else:
        spec, seeds = simulate.session_spec(sim_cfg, sc.lens, seed)
        spec["geometry"] = {**spec["geometry"], "axis_offset_mm": [0.0, sc.offset_mm]}
    spec["turntable"] = {**spec["turntable"], "sweep_stride_steps": sc.stride}
    if sc.kind == "fixed_pattern":
        fp = bench["fixed_pattern"]
        spec["imaging"] = {
            **spec["imaging"],
            "prnu_pct": float(sc.prnu_pct),
            "dark_offset_e": float(fp["dark_offset_e"]),
        }
        spec["flat_field"] = dict(fp["flat_field"])
    if (spec_head := head_spec(sc, bench, seed)) is not None:
        spec["head"] = spec_head
    return spec, seeds


def observed(sim, noise_px: float, rng, settings: edges_mod.EdgeSettings | None) -> SessionData:
    """An observation-level session (`obsim.observe`) of edge noise `noise_px`."""
    edges, obs = obsim.observe(sim, noise_px, rng, settings)
    return SessionData(
        sim,
        session_meta(sim),
        obsim.truth_geometry(sim, settings),
        "observations",
        "",
        float(noise_px),
        edges,
        obs,
    )


def extract(sim, image, settings: edges_mod.EdgeSettings | None):
    """(edges, observations) of `image` (captures of `sim`) by the edge stage's function."""
    t = sim.turntable
    ref = {
        int(s): int(np.flatnonzero((t["stripe"] == s) & (t["reference"] == 1))[0])
        for s in np.unique(t["stripe"])
    }
    sensor = sim.meta["sensor"]
    fx_guess = sim.meta["nominal_focal_length_mm"] / (sensor["pixel_pitch_um"] / 1000)
    return edges_mod.extract_session(
        image,
        t["stripe"],
        t["pan_deg"],
        ref,
        (int(sensor["pixels"]) - 1) / 2,
        fx_guess,
        settings,
    )


def flat_corrected(sim) -> np.ndarray:
    """The captures of `sim` flat-field corrected by its flat/dark (linear, full scale)."""
    ff = FlatField.from_samples(sim.flat, sim.dark)
    return ff.correct(render.to_linear(sim.image)).astype(float)


def rendered(sim, settings: edges_mod.EdgeSettings | None) -> list[SessionData]:
    """A rendered session through the edge stage: once, or, where it has a flat
    capture, raw and flat-field corrected (every capture corrected before extraction).
    A refusal of the flat or of the edge stage is a SessionData with `failure`."""
    meta, truth = session_meta(sim), obsim.truth_geometry(sim, settings)
    views = [""] if sim.flat is None else ["raw", "corrected"]
    out = []
    for flat_field in views:
        view = SessionData(sim, meta, truth, "rendered", flat_field, None)
        step = "flat field"
        try:  # the workflow's edge stage refuses the session too
            image = flat_corrected(sim) if flat_field == "corrected" else sim.image
            step = "edge stage"
            edges, obs = extract(sim, image, settings)
        except LinecalError as e:
            out.append(replace(view, failure=f"{step}: {e.problem}"))
            continue
        if head.Head.from_meta(meta).cone:  # the fit's tilt per observation (head.with_tilt)
            obs = {**obs, "tilt_deg": head.observation_tilt_deg(sim.turntable, obs["row"])}
        out.append(replace(view, edges=edges, obs=obs))
    return out


def seed_sessions(
    simulation: Mapping,
    bench: Mapping,
    sc: Scenario,
    seed: int,
    rendered_seed: bool,
    settings: edges_mod.EdgeSettings | None = None,
) -> list[SessionData]:
    """Every SessionData of one seed of `sc`, in a fixed order (a mount: session by
    session; a flat-captured session: raw, then corrected)."""
    n_sessions = len(sc.distances_mm) if sc.is_mount else 1
    out = []
    for k in range(1, n_sessions + 1):
        spec, seeds = session_spec(simulation, bench, sc, seed, k)
        sim = simulate.simulate_session(spec, seeds, make_image=rendered_seed)
        if rendered_seed:
            out += rendered(sim, settings)
        else:
            rng = np.random.default_rng(seeds.spawn(1)[0])
            out.append(observed(sim, float(bench["noise_px"][sc.noise]), rng, settings))
    return out
