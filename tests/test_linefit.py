"""The generalised line-projection fit (linecal.linefit).

Observations are made straight from the simulator's geometry (no images):
simulate.board_layout for the board, simulate.world_to_camera and eq. 15 for
u, whole turntable steps, Gaussian noise on u and, per capture, on the pan.
What the tests prove:
- on the axis it recovers fx, u0, k1, k2 of the paper's 6 and 16 mm lenses
  within 3 of its sigmas, and the sigmas are of the expected size;
- with the projection centre 10 mm in front of the pan axis and the board
  yawed 2 deg it recovers fx and c_z within a few sigmas, and reports that
  holding c_z at 0 (the paper's assumption) would move fx by ~fx c_z / D;
- the analytic Jacobian (mrcal's gradients and the chain rule) and the
  block-built normal equations match finite differences and J^T J;
- its sigmas are honest: over 48 noisy repeats, with per-capture pan errors
  (correlated noise), fx and u0 errors fall within 3 sigma in >= 95 % of the
  fits and std(error) / mean(sigma) is within 0.6..1.6; the same data fitted
  as iid noise give sigmas that are too small;
- gross outliers are rejected, listed, and do not move the estimate;
- the fit starts from the tracked edges alone: fx within 1 % and u0 within 3 % of
  the line from the rates of the tracks, with a wrong nominal focal length; a
  reversed pan sign is refused;
- at 35 mm with the centre off the axis and the board yawed 1 deg (where fits
  settled in wrong minima) fx and u0 end within 3 sigma of the truth, with the
  global search over the board yaw as its rule says and forced;
- the split-half cross-validation passes a consistent session (both halves
  within 4 sigma of the truth) and flags a camera moved 0.5 px between the
  stripes of one half, measuring the 0.5 px at every pixel;
- the fit leaves the caller's arrays alone, and the problem, layout and state
  it works on are read-only values (unpack returns a new state).
(The fit stage's camera.cameramodel round trip: tests/test_steps.py.)
"""

from __future__ import annotations

import numpy as np
import pytest

from linecal import lensmodel, linefit, simulate
from linecal.errors import LinecalError

LENS_6MM = {"fx": 1653.6, "u0": 801.0, "k1": -0.0983, "k2": 0.2418, "distance_mm": 600.0}
LENS_16MM = {"fx": 4211.4, "u0": 985.6, "k1": -0.0072, "k2": 0.0804, "distance_mm": 1000.0}
LENS_35MM = {"fx": 10937.5, "u0": 690.0, "k1": 0.03, "k2": 0.0, "distance_mm": 2000.0}
STEP_DEG = 0.0129


def synthetic_observations(
    lens,
    *,
    stripes=10,
    stride=4,
    pixels=1436,
    c_mm=(0.0, 0.0),
    yaw_deg=0.0,
    u_noise_px=0.02,
    pan_noise_deg=0.0,
    seed=0,
    board_seed=7,
    gear_error=(0.0, 1.0, 0.0),
):
    """observations.vnl columns (and u_true_px) of a session, from the simulator's geometry.

    As simulate.simulate_session: each stripe's centre is aligned on u_m at its
    reference pose, the board perpendicular to that line of sight (then yawed),
    at distance / cos(tilt) from the pan axis; the sweep brings every edge seen
    in the reference capture to u_m, in whole steps of STEP_DEG x stride. gear_error:
    (amplitude deg, period deg, phase rad) of a periodic pan error of the readings.
    """
    rng = np.random.default_rng(seed)
    board_rng = np.random.default_rng(board_seed)
    fx, u0, k1, k2, distance = (lens[k] for k in ("fx", "u0", "k1", "k2", "distance_mm"))
    u_m = (pixels - 1) / 2
    c_x, c_z = c_mm
    x_m = float(lensmodel.unproject_u(u_m, fx, u0, k1, k2))
    x_lo, x_hi = lensmodel.sensor_field_x(pixels, fx, u0, k1, k2)
    half_fov = max(abs(np.arctan(x_lo) - np.arctan(x_m)), abs(np.arctan(x_hi) - np.arctan(x_m)))
    reach = distance * np.tan(min(2 * half_fov + np.radians(3), np.radians(80)))
    heights = (np.arange(stripes) - (stripes - 1) / 2) * 10.0
    ref_steps = int(rng.integers(-2000, 2000))
    cols = {k: [] for k in ("row", "stripe", "edge", "pan_deg", "u_true_px")}
    row0 = 0
    for s in range(stripes):
        D = np.hypot(distance, heights[s])
        x_c = float(lensmodel.unproject_u(u_m + rng.normal(0, 0.3), fx, u0, k1, k2))
        d = np.array([x_c, 1.0]) / np.hypot(x_c, 1.0)
        cvec = np.array([c_x, c_z])
        p0 = cvec + (-cvec @ d + np.sqrt((cvec @ d) ** 2 - cvec @ cvec + D**2)) * d
        yaw = np.radians(yaw_deg + rng.normal(0, 0.2))
        perp = np.array([d[1], -d[0]])
        b = np.array(
            [
                perp[0] * np.cos(yaw) - perp[1] * np.sin(yaw),
                perp[0] * np.sin(yaw) + perp[1] * np.cos(yaw),
            ]
        )
        X = simulate.board_layout(board_rng, [10.0, 20.0, 30.0], reach)
        px, pz = p0[0] + X * b[0], p0[1] + X * b[1]
        xr, zr = simulate.world_to_camera(px, pz, 0.0, c_x, c_z)
        u_ref = lensmodel.project_x(xr / zr, fx, u0, k1, k2)
        seen = (u_ref > 0) & (u_ref < pixels - 1)
        ang = np.arctan2(px[seen], pz[seen]) - np.arctan2(p0[0], p0[1])
        margin = np.radians(0.3) + np.hypot(c_x, c_z) / distance
        n_lo = int(np.floor(np.degrees(ang.min() - margin) / (STEP_DEG * stride)))
        n_hi = int(np.ceil(np.degrees(ang.max() + margin) / (STEP_DEG * stride)))
        n_steps = np.arange(n_lo, n_hi + 1) * stride
        readings = (ref_steps + n_steps) * STEP_DEG
        amp, period, phase = gear_error
        gear = amp * (np.sin(2 * np.pi * readings / period + phase))
        gear_ref = amp * np.sin(2 * np.pi * ref_steps * STEP_DEG / period + phase)
        phys_deg = n_steps * STEP_DEG + rng.normal(0, pan_noise_deg, n_steps.size)
        phys_deg = phys_deg + gear - gear_ref
        xc, zc = simulate.world_to_camera(
            px[None, :], pz[None, :], np.radians(phys_deg)[:, None], c_x, c_z
        )
        ahead = zc > 1.0
        xn = np.where(ahead, xc / np.where(ahead, zc, 1.0), 9.0)
        ok = ahead & (np.abs(xn) < 2)
        u = np.where(ok, lensmodel.project_x(np.clip(xn, -2, 2), fx, u0, k1, k2), -1.0)
        ci, ei = np.nonzero(ok & (u >= 0.5) & (u <= pixels - 1.5))
        cols["row"].append(row0 + ci)
        cols["stripe"].append(np.full(ci.size, s + 1))
        cols["edge"].append(ei)
        cols["pan_deg"].append(readings[ci])
        cols["u_true_px"].append(u[ci, ei])
        row0 += n_steps.size
    obs = {k: np.concatenate(v) for k, v in cols.items()}
    obs["u_px"] = obs["u_true_px"] + rng.normal(0, u_noise_px, obs["u_true_px"].size)
    return obs


def session_meta(lens, *, pixels=1436, accuracy_deg=None, nominal_mm=6.0, label="6mm"):
    """session.yaml contents (format 1) for synthetic observations."""
    turntable = {"step_deg": STEP_DEG}
    if accuracy_deg:
        turntable["accuracy_deg"] = accuracy_deg
    return {
        "format": 1,
        "lens": label,
        "session": "s01",
        "nominal_focal_length_mm": nominal_mm,
        "sensor": {"pixels": pixels, "pixel_pitch_um": 3.2},
        "turntable": turntable,
        "board": {"distance_mm": lens["distance_mm"]},
        "source": "synthetic",
    }


def errors_in_sigmas(fit, lens):
    """(estimate - truth) / sigma of fx, u0, k1, k2."""
    d = fit.to_dict()
    return {
        "fx": (d["fx_px"] - lens["fx"]) / d["fx_sigma_px"],
        "u0": (d["u0_px"] - lens["u0"]) / d["u0_sigma_px"],
        "k1": (d["k1"] - lens["k1"]) / d["k1_sigma"],
        "k2": (d["k2"] - lens["k2"]) / d["k2_sigma"],
    }


NO_CV = linefit.FitSettings(cross_validation=False)  # where the test is not about it


def fit(lens, *, settings=None, accuracy_deg=None, initial=None, **kw):
    obs = synthetic_observations(lens, **kw)
    meta = session_meta(lens, accuracy_deg=accuracy_deg)
    return obs, linefit.fit_session(obs, meta, settings or NO_CV, initial)


# measured sigmas of the full sessions below (10 stripes, every 4 steps, 0.02 px, 0.0003 deg)
EXPECTED_SIGMAS = {
    "6mm": {"fx": 0.0099, "u0": 0.014, "k1": 7.8e-6, "k2": 3.9e-5},
    "16mm": {"fx": 0.49, "u0": 1.6, "k1": 7.9e-5, "k2": 1.1e-3},  # u0: c_x is free
}


@pytest.mark.parametrize(("label", "lens"), [("6mm", LENS_6MM), ("16mm", LENS_16MM)])
def test_on_axis_recovers_intrinsics(label, lens):
    obs, f = fit(lens, pan_noise_deg=0.0003, accuracy_deg=0.0003, seed=11)
    d = f.to_dict()
    assert d["converged"], d["message"]
    assert d["lensmodel"] == "LENSMODEL_OPENCV4"
    z = errors_in_sigmas(f, lens)
    assert all(abs(v) < 3 for v in z.values()), z
    for k, expected in EXPECTED_SIGMAS[label].items():
        # the covariance's own sigmas (fx_sigma_px adds what the fit holds, the turntable's
        # angle scale among it: test_stated_sigma_covers_a_gear_error)
        key = "fx_sigma_free_px" if k == "fx" else "u0_sigma_free_px" if k == "u0" else f"{k}_sigma"
        sigma = d[key]
        assert expected / 2 < sigma < 2 * expected, (k, sigma)
    assert d["fx_sigma_px"] >= d["fx_sigma_free_px"] and d["u0_sigma_px"] >= d["u0_sigma_free_px"]
    assert abs(d["noise_px"] / 0.02 - 1) < 0.02
    assert d["n_observations"] == obs["u_px"].size
    band = d["distortion_band"]
    assert len(band["u_px"]) == 50 and all(s > 0 for s in band["sigma_px"])
    # the band is the lens model's: u - (fx x + u0) for the ray x seen at u
    x = lensmodel.unproject_u(
        np.array(band["u_px"]), lens["fx"], lens["u0"], lens["k1"], lens["k2"]
    )
    truth = np.array(band["u_px"]) - lens["fx"] * x - lens["u0"]
    assert np.all(
        np.abs(np.array(band["displacement_px"]) - truth) < 5 * np.array(band["sigma_px"]) + 1e-3
    )


@pytest.mark.parametrize(("label", "lens"), [("6mm", LENS_6MM), ("16mm", LENS_16MM)])
def test_axis_offset_and_yawed_board(label, lens):
    """Projection centre 10 mm in front of the pan axis, boards yawed 2 deg."""
    _, f = fit(
        lens, c_mm=(0.0, 10.0), yaw_deg=2.0, pan_noise_deg=0.0003, accuracy_deg=0.0003, seed=12
    )
    d = f.to_dict()
    assert d["converged"], d["message"]
    off = d["axis_offset_mm"]
    assert "c_z" not in d["held"]
    assert abs(d["fx_px"] - lens["fx"]) < 4 * d["fx_sigma_px"]
    assert abs(d["u0_px"] - lens["u0"]) < 4 * d["u0_sigma_px"]
    assert abs(off["z"] - 10.0) < 3 * off["z_sigma"]
    # holding c_z at 0 (the paper's assumption) would move fx by about fx c_z / D
    assert off["fx_per_mm"] == pytest.approx(-lens["fx"] / lens["distance_mm"], rel=0.1)
    # psi is fitted now: the boards' yaw shows (psi = stripe bearing - yaw)
    assert all(not s["psi_held"] and s["psi_sigma_deg"] < 0.2 for s in d["stripes"])


def finite_difference_jacobian(problem, lay, state, rel_step=1e-6):
    """Central differences of linefit.residuals over the unknowns of layout lay."""
    x = linefit.pack(lay, state)
    columns = []
    for j in range(x.size):
        h = rel_step * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        rp = linefit.residuals(problem, lay, linefit.unpack(lay, xp, state))
        rm = linefit.residuals(problem, lay, linefit.unpack(lay, xm, state))
        columns.append((rp - rm) / (2 * h))
    return np.stack(columns, axis=1)


def test_jacobian_matches_finite_differences():
    lens = LENS_6MM
    obs = synthetic_observations(
        lens, stripes=2, stride=60, c_mm=(3.0, 10.0), yaw_deg=2.0, pan_noise_deg=0.0003, seed=5
    )
    meta = session_meta(lens, accuracy_deg=0.0003)
    for model in ("LENSMODEL_OPENCV4", "LENSMODEL_OPENCV8"):
        settings = linefit.FitSettings(lensmodel=model, turntable_periods_deg=(7.0,))
        problem = linefit.Problem.from_session(obs, meta, settings)
        g = linefit.initial_globals(
            problem, meta, {"fx_px": 1650.0, "u0_px": 800.0, "k1": -0.09, "k2": 0.2}
        )
        beta, psi = linefit.initial_bearings(problem, g)
        gi = problem.global_index
        g[gi["c_z"]], g[gi["c_x"]] = 8.0, 2.0
        g[gi["tt_sin_7"]] = 0.001
        if "k3" in gi:
            g[[gi[k] for k in ("k3", "k4", "k5", "k6")]] = [0.01, 0.02, -0.01, 0.005]
        rng = np.random.default_rng(1)
        delta = rng.normal(0, 1e-5, problem.n_captures)
        state = linefit.FitState(g, psi + 0.02, beta, delta, sigma_u_px=0.02, psi_prior=psi)
        every = np.ones(len(problem.names), bool)
        lay = linefit.layout(problem, every, [True, False], True, np.ones(problem.n_obs, bool))
        J = linefit.jacobian(problem, lay, state).toarray()
        Jn = finite_difference_jacobian(problem, lay, state)
        rel = np.abs(J - Jn).max(axis=0) / (np.abs(Jn).max(axis=0) + 1e-12)
        assert rel.max() < 1e-5, (model, np.argmax(rel), rel.max())
        # the block-built normal equations are J^T J and J^T r
        r = linefit.residuals(problem, lay, state)
        normal = linefit.normal_equations(problem, lay, state)
        H, grad = J.T @ J, J.T @ r
        Hn, gn = normal.dense()
        assert np.abs(Hn - H).max() < 1e-12 * np.abs(H).max()
        assert np.allclose(gn, grad, rtol=1e-9, atol=1e-12 * np.abs(grad).max())
        # the arrow solver solves J^T J x = b, and its covariance is (J^T J)^-1 (checked
        # where the dense solve is accurate: OPENCV8 with every term free is ill-posed)
        if model == "LENSMODEL_OPENCV4":
            b = np.random.default_rng(3).normal(size=H.shape[0])
            na, nb = lay.col_beta, lay.n_beta
            x = normal.factor(0.0).solve(b[:na], b[na : na + nb], b[na + nb :])
            x_dense = np.linalg.solve(H, b)
            assert np.abs(x - x_dense).max() < 1e-7 * np.abs(x_dense).max()
            cov, inv = normal.covariance(), np.linalg.inv(H)
            assert np.allclose(cov.aa, inv[:na, :na], rtol=1e-6, atol=1e-9 * np.abs(inv).max())
            assert np.allclose(cov.var_d, np.diag(inv)[na + nb :], rtol=1e-6)
        # J^T w of the data rows
        w = np.random.default_rng(4).normal(size=lay.active.size)
        assert np.allclose(np.concatenate(normal.jt(w)), J[: w.size].T @ w)


def test_fit_leaves_its_inputs_and_values_alone():
    """fit_session neither changes nor locks the caller's arrays; the problem, layout
    and state it builds are read-only values (a stage cannot edit another's)."""
    lens = LENS_6MM
    obs = synthetic_observations(lens, stripes=3, stride=24, pan_noise_deg=0.0003, seed=15)
    meta = session_meta(lens, accuracy_deg=0.0003)
    before = {k: v.copy() for k, v in obs.items()}
    f = linefit.fit_session(obs, meta)
    assert f.converged, f.message
    for k, v in obs.items():
        assert np.array_equal(v, before[k]) and v.flags.writeable, k
    problem = linefit.Problem.from_session(obs, meta, linefit.FitSettings())
    state = linefit.initial_state(problem, meta, None)
    lay = linefit.layout(problem, True, False, problem.has_pan_errors, np.ones(problem.n_obs, bool))
    arrays = (problem.u_px, problem.obs_edge, state.g, state.beta, lay.active, lay.stripe_order)
    for array in arrays:
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 0
    # unpack gives a new state and leaves the old one as it was
    moved = linefit.unpack(lay, linefit.pack(lay, state) + 1e-3, state)
    assert np.all(moved.beta != state.beta) and np.array_equal(moved.psi, state.psi)
    assert lay.n_unknowns == len(problem.names) + problem.n_edges + problem.n_captures


def test_sigmas_are_honest_with_correlated_pan_noise():
    """48 repeats of a reduced session (3 stripes, every 24 steps) with a pan error of
    0.002 deg per capture: common to all edges of a capture, it dominates fx's error.
    Independent from capture to capture, it is what the covariance models: its sigmas
    (fx_sigma_free_px) are honest; the stated ones add a possible angle-scale error."""
    lens = LENS_6MM
    err, sig, err_iid, sig_iid = [], [], [], []
    for seed in range(48):
        obs = synthetic_observations(
            lens, stripes=3, stride=24, pan_noise_deg=0.002, seed=1000 + seed
        )
        meta = session_meta(lens, accuracy_deg=0.002)
        for mode, e, s in (("auto", err, sig), ("none", err_iid, sig_iid)):
            if mode == "none" and seed >= 12:
                continue
            settings = linefit.FitSettings(pan_noise=mode, cross_validation=False)
            d = linefit.fit_session(obs, meta, settings).to_dict()
            e.append([d["fx_px"] - lens["fx"], d["u0_px"] - lens["u0"]])
            s.append([d["fx_sigma_free_px"], d["u0_sigma_free_px"]])
    err, sig = np.array(err), np.array(sig)
    within = np.mean(np.abs(err) < 3 * sig, axis=0)
    ratio = err.std(axis=0) / sig.mean(axis=0)
    assert np.all(within >= 0.95), within
    assert np.all((ratio > 0.6) & (ratio < 1.6)), ratio
    # treating the same data as iid noise understates fx's sigma several times
    err_iid, sig_iid = np.array(err_iid), np.array(sig_iid)
    assert np.sqrt(np.mean(err_iid[:, 0] ** 2)) / sig_iid[:, 0].mean() > 2.0


def test_stated_sigma_covers_a_gear_error():
    """A gear's periodic error within the stated accuracy (amplitude 0.0005 deg, period
    about the sweep's span, accuracy_deg 0.0005) tilts the pan scale over the sweep,
    which fx carries in full and no angle measurement can see: over 12 phases the
    covariance's own fx sigma misses the error (measured: rms z 1.71, |z| up to 3.0),
    the stated one (systematic_pan_sigma_px: Legendre P1-P3 of the stated accuracy added
    to the readings, the fit's response) covers it within 3 sigma (measured: up to 1.5).
    Every phase converges and holds psi_s: the error the allowance carries does not make
    the offset significant (`observability.offset_significance`; before it counted the
    allowance, two phases freed psi_s, |z| 4.3 and 5.0, and four did not converge within
    30 iterations)."""
    lens = LENS_6MM
    meta = session_meta(lens, accuracy_deg=0.0005)
    z_free, z_stated = [], []
    for k in range(12):
        obs = synthetic_observations(
            lens, stripes=3, stride=16, seed=300 + k, gear_error=(0.0005, 40.0, k * np.pi / 6)
        )
        f = linefit.fit_session(obs, meta, NO_CV)
        d = f.to_dict()
        assert d["converged"] and not any(f.psi_free)
        err = d["fx_px"] - lens["fx"]
        z_free.append(err / d["fx_sigma_free_px"])
        z_stated.append(err / d["fx_sigma_px"])
        assert d["systematic_pan_sigma_px"]["fx"] > 0
    print(f"|z| free max {np.max(np.abs(z_free)):.1f}, stated max {np.max(np.abs(z_stated)):.2f}")
    assert np.sqrt(np.mean(np.square(z_free))) > 1.4  # the conditional sigma is not enough
    assert np.max(np.abs(z_stated)) <= 3


def test_outliers_are_rejected_and_listed():
    lens = LENS_16MM
    obs = synthetic_observations(lens, pan_noise_deg=0.0003, seed=13)
    meta = session_meta(lens, accuracy_deg=0.0003)
    clean = linefit.fit_session(obs, meta, NO_CV).to_dict()
    rng = np.random.default_rng(2)
    bad = rng.choice(obs["u_px"].size, obs["u_px"].size // 200, replace=False)
    dirty = dict(obs, u_px=obs["u_px"].copy())
    dirty["u_px"][bad] += rng.choice([-5.0, 5.0], bad.size)
    f = linefit.fit_session(dirty, meta, NO_CV)
    d = f.to_dict()
    listed = {(r["row"], r["stripe"], r["edge"]) for r in d["rejected"] if r["reason"] == "outlier"}
    planted = {(int(obs["row"][i]), int(obs["stripe"][i]), int(obs["edge"][i])) for i in bad}
    assert planted <= listed
    assert len(listed - planted) <= 3
    assert f.rejected_mask[bad].all()
    assert d["n_rejected"] == int(f.rejected_mask.sum())
    for k in ("fx_px", "u0_px"):
        sigma = clean[k.replace("_px", "_sigma_px")]
        assert abs(d[k] - clean[k]) < 0.2 * sigma, k
    assert abs(d["noise_px"] / clean["noise_px"] - 1) < 0.02


@pytest.mark.parametrize(("lens", "stride"), [(LENS_6MM, 16), (LENS_16MM, 4), (LENS_35MM, 8)])
def test_the_start_comes_from_the_tracks_alone(lens, stride):
    """fx and u0 from the rates of the tracked edges (no crossings, no paper solve), with
    the nominal focal length of session_meta (6 mm for every lens) far off."""
    obs = synthetic_observations(lens, stride=stride, c_mm=(0.0, 5.0), seed=21)
    meta = session_meta(lens)
    problem = linefit.Problem.from_session(obs, meta, NO_CV)
    start = linefit.track_start(problem, meta)
    assert start.source == "tracks" and start.n_rates > 1000
    # the offset scales the rate by ~(1 + c_z / D): 0.5 % at 16 mm
    assert abs(start.fx_px / lens["fx"] - 1) < 0.01, start
    assert abs(start.u0_px - lens["u0"]) < 0.03 * 1436, start
    f = linefit.fit_session(obs, meta, NO_CV)
    chosen = f.to_dict()["start"]
    if start.sane(1436):
        # beyond 2x the stated nominal the tracks' start is not used (issue 20's sanity
        # rule): the candidates say why, and the nominal start reaches the same answer
        tracks = [c for c in chosen["candidates"] if c["source"] == "tracks"]
        assert tracks and not tracks[0]["used"] and "2x the nominal" in tracks[0]["reason"]
    else:
        assert chosen["source"] == "tracks"
    assert abs(f.fx_px - lens["fx"]) < 4 * f.sigmas["fx"]


def test_a_reversed_pan_sign_is_refused():
    obs = synthetic_observations(LENS_6MM, stripes=2, stride=24, seed=22)
    flipped = dict(obs, pan_deg=-obs["pan_deg"])
    with pytest.raises(LinecalError, match="pan sign"):
        linefit.fit_session(flipped, session_meta(LENS_6MM), NO_CV)


def test_long_lens_with_offset_and_yaw_ends_at_the_truth():
    """35 mm at 2000 mm, the projection centre 10 mm in front of the axis, the board
    yawed 1 deg (config/beyond.yaml's kind of geometry, where fits settled on c_x 10-11
    mm with fx +90 px against a 6 px sigma): fx and u0 within 3 sigma, with the search
    over the board yaw on its own rule and forced; the search records its profile and
    the polished minima, the answer the lowest."""
    lens = LENS_35MM
    obs = synthetic_observations(
        lens, stride=4, c_mm=(0.0, 10.0), yaw_deg=1.0, pan_noise_deg=0.0003, seed=23
    )
    meta = session_meta(lens, accuracy_deg=0.0003)
    for mode in ("auto", "always"):
        settings = linefit.FitSettings(global_search=mode, cross_validation=False)
        f = linefit.fit_session(obs, meta, settings)
        assert f.converged, f.message
        for k in ("fx", "u0"):
            assert abs(f.values[k] - lens[k]) < 3 * f.sigmas[k], (mode, k, f.values[k])
    search = f.to_dict()["global_search"]
    assert search["n_minima"] >= 1 and len(search["psi0_deg"]) == len(search["chi2"]) == 11
    assert search["polished"][0]["delta_chi2"] == 0.0
    assert all(m["delta_chi2"] >= 0 for m in search["polished"])
    assert search["polished"][0]["fx_px"] == pytest.approx(f.fx_px)


def test_cross_validation_agrees_on_one_camera_and_flags_a_moved_one():
    """The odd and the even stripes fitted apart agree within their sigmas on a
    consistent session; a camera that moved 0.5 px along the line between the stripes
    of one half is flagged, the difference read at every pixel."""
    lens = LENS_6MM
    obs = synthetic_observations(lens, stride=16, pan_noise_deg=0.0003, seed=24)
    meta = session_meta(lens, accuracy_deg=0.0003)
    f = linefit.fit_session(obs, meta)  # cross-validation on by default
    cv = f.cross_validation
    assert cv.ok and cv.worst_sigma < 3, cv.worst_sigma
    d = f.to_dict()["cross_validation"]
    assert [h["stripes"] for h in d["halves"]] == [[1, 3, 5, 7, 9], [2, 4, 6, 8, 10]]
    assert len(d["u_px"]) == len(d["diff_px"]) == len(d["sigma_px"]) == 101
    for half in cv.halves:
        assert abs(half.fx_px - lens["fx"]) < 4 * half.fx_sigma_px
        assert abs(half.u0_px - lens["u0"]) < 4 * half.u0_sigma_px
    diff, sigma = linefit.projection_diff(f, f, cv.u_px)
    assert np.abs(diff).max() < 1e-6 and np.all(sigma > 0)
    even = np.isin(obs["stripe"], [2, 4, 6, 8, 10])
    moved = dict(obs, u_px=np.where(even, obs["u_px"] + 0.5, obs["u_px"]))
    cv = linefit.split_half_cross_validation(moved, meta, NO_CV, held=f.held)
    assert not cv.ok and cv.worst_sigma > 5
    assert np.all(np.abs(cv.diff_px - 0.5) < 0.1)


def test_median_per_group_is_numpys_median_of_each_group():
    """fit.median_per (the start's bearing of each edge): the median of each group's
    values as np.median gives it, odd and even groups, with a NaN, a group left empty."""
    from linecal.linefit.fit import median_per

    rng = np.random.default_rng(7)
    index = np.repeat(np.arange(6), [1, 2, 3, 4, 7, 8])
    rng.shuffle(index)
    values = rng.normal(size=index.size)
    expect = np.array([np.median(values[index == i]) for i in range(6)])
    assert np.array_equal(median_per(index, values, 6), expect)
    values[np.flatnonzero(index == 2)[0]] = np.nan
    got = median_per(index, values, 7)  # group 6 has no value
    assert np.isnan(got[2]) and np.isnan(got[6])
    keep = [0, 1, 3, 4, 5]
    assert np.array_equal(got[keep], expect[keep])


def test_median_per_sorts_as_lexsort_bit_for_bit():
    """fit._sorted_per (median_per's one sort) is values[np.lexsort((values, index))] to the
    bit: with repeated values, and with -0.0 beside 0.0 (equal, not the same double)."""
    from linecal.linefit.fit import _sorted_per

    rng = np.random.default_rng(11)
    index = rng.integers(0, 40, 5000)
    values = np.round(rng.normal(size=index.size), 2)  # many ties
    no_zero = np.where(values == 0, 0.25, values)  # the one sort of the key
    zeros = np.where(rng.random(index.size) < 0.1, -0.0, no_zero)
    zeros[rng.random(index.size) < 0.1] = 0.0
    for v in (no_zero, zeros):
        expect = v[np.lexsort((v, index))]
        assert np.array_equal(_sorted_per(index, v).view(np.int64), expect.view(np.int64))
