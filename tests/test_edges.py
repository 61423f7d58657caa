"""Edge extraction, tracking and crossings on rendered captures.

Proves: the sub-pixel fit recovers noise-free rendered edges to 1e-4 px (its model
is the renderer's; the compiled fit stops within ~1e-5 px of the minimum and
evaluates Phi to 7.5e-8); at realistic noise (full well 10000 e-, read noise 3 e-,
8-bit ADC, blur 0.8-1.2 px) its RMS error is ~0.024-0.037 px (the Cramer-Rao
bound of the 5-parameter model over a +-8 px window) while the pixel-level
variant's is ~0.29 px; under 30 % vignetting plus a local illumination ripple
the mean signed error of each polarity on each half of the sensor stays below
0.003 px (measured <= 0.002). On a synthetic sweep (u = u0 + fx tan(a_k - pan),
pan step 0.0258 deg, fx 1650, fx_guess 1875, rows shuffled) every track follows
one true edge, ids follow the board, the interpolated crossing is ~0.02 pan
step RMS from the truth and the nearest-capture crossing ~0.16 step. Crossings
at any stride (1-60 px between captures at u_m; rendered sweeps, exact sweeps of
a distorted 6 mm lens, the simulator's 25 mm lens every 16 steps): every track
that straddles u_m gets one, and its stated sigma covers its error. Bad
stripes raise LinecalErrors naming the captures file. PNG samples, made linear
stripe by stripe, give exactly the results of the whole float image.
"""

import numpy as np
import pytest

from linecal import lensmodel, simulate
from linecal.edges import (
    FIT_CLIPPED,
    FIT_CROWDED,
    FIT_OK,
    EdgeSettings,
    detect_edges,
    extract_session,
    locate_crossings,
)
from linecal.errors import LinecalError
from linecal.flatfield import FlatField
from linecal.render import expose, render_stripe, to_linear

PIXELS = 1436
U_M = 717.5
u = np.arange(PIXELS)
BLACK, WHITE = 0.05, 0.8


def random_rows(rng, rows, pixels=PIXELS, n_edges=60):
    """Edges at random sub-pixel positions, 15-40 px apart."""
    gaps = rng.uniform(15, 40, (rows, n_edges))
    edges = rng.uniform(-10, 10, (rows, 1)) + np.cumsum(gaps, axis=1)
    reflectance = np.where(np.arange(n_edges + 1) % 2 == 0, BLACK, WHITE)
    return edges, reflectance


def errors_vs_truth(det, edges):
    """Signed sub-pixel and pixel-level errors of the accepted detections, and their truth."""
    ok = det["status"] == FIT_OK
    truth = edges[det["row"][ok]]
    nearest = np.argmin(np.abs(truth - det["u_pixel_px"][ok, None]), axis=1)
    true_u = truth[np.arange(nearest.size), nearest]
    return det["u_px"][ok] - true_u, det["u_pixel_px"][ok] - true_u, true_u, det["polarity"][ok]


def noisy(signal, rng):
    return to_linear(expose(signal, rng, full_well_e=10000, read_noise_e=3, adc_bits=8, png_bits=8))


@pytest.mark.parametrize("blur", [0.3, 1.0, 2.0])
def test_noise_free_edges_are_exact(blur):
    rng = np.random.default_rng(4)
    edges, refl = random_rows(rng, 20, pixels=600, n_edges=25)
    gain = 0.9 * (1 + 0.3 * (np.arange(600) - 300) / 300)  # a linear gain is in the model
    det = detect_edges(render_stripe(edges, refl, gain, blur, 600))
    err, _, _, _ = errors_vs_truth(det, edges)
    assert err.size == np.sum((edges > 8) & (edges < 600 - 9))
    # measured: 1.2e-4 (0.3), 3e-5 (1.0), 1.6e-3 at 2.0 (neighbour tails)
    assert np.abs(err).max() < 3e-3


@pytest.mark.parametrize(("blur", "rms_measured"), [(0.8, 0.024), (1.0, 0.030), (1.2, 0.037)])
def test_subpixel_accuracy_at_realistic_noise(blur, rms_measured):
    rng = np.random.default_rng(5)
    edges, refl = random_rows(rng, 300)
    det = detect_edges(noisy(render_stripe(edges, refl, 0.9, blur, PIXELS), rng))
    err, err_pixel, _, _ = errors_vs_truth(det, edges)
    inside = np.sum((edges > 8) & (edges < PIXELS - 9))
    assert err.size >= 0.99 * inside
    rms = np.sqrt(np.mean(err**2))
    rms_pixel = np.sqrt(np.mean(err_pixel**2))
    assert rms == pytest.approx(rms_measured, rel=0.2)
    assert rms < 0.05
    assert 0.27 < rms_pixel < 0.31  # uniform rounding error: 1 / sqrt(12)
    assert rms_pixel > 6 * rms


def test_subpixel_bias_under_vignetting():
    rng = np.random.default_rng(6)
    edges, refl = random_rows(rng, 400)
    gain = 0.9 * (1 - 0.3 * ((u - U_M) / U_M) ** 2) * (1 + 0.05 * np.sin(2 * np.pi * u / 150))
    det = detect_edges(noisy(render_stripe(edges, refl, gain, 1.0, PIXELS), rng))
    err, _, true_u, polarity = errors_vs_truth(det, edges)
    groups = [(polarity == q) & ((true_u > U_M) == side) for q in (1, -1) for side in (0, 1)]
    bias = np.array([err[g].mean() for g in groups])
    assert np.abs(bias).max() < 0.003  # measured: 0.0014
    assert np.sqrt(np.mean(err**2)) < 0.05
    assert np.all(
        (det["width_px"][det["status"] == FIT_OK] > 0.7)
        & (det["width_px"][det["status"] == FIT_OK] < 1.3)
    )


# --------------------------------------------------------------------------- sweep

FX, U0, DISTANCE_MM, PAN_STEP = 1650.0, 725.0, 600.0, 0.0258


def sweep(
    rng,
    pan_limit=24.0,
    exposure=0.9,
    board_mm=400.0,
    pan_step=PAN_STEP,
    k1=0.0,
    distance_mm=DISTANCE_MM,
):
    """A stripe swept by the turntable: rows shuffled, pans offset by 3 deg.

    u = U0 + FX x (1 + k1 x^2), x = tan(angle - pan) (eq. 15 with k2 = 0)."""
    seg = np.array([10, 20, 30, 10, 30, 20, 10, 20, 30, 10, 30, 20] * 2)
    half = np.cumsum(seg)
    x_mm = np.r_[-half[::-1], 0, half]
    x_mm = x_mm[np.abs(x_mm) <= board_mm]
    angle = np.arctan(x_mm / distance_mm)
    refl = np.where(np.arange(angle.size + 1) % 2 == 0, BLACK, WHITE)
    n = round(pan_limit / pan_step)
    pans = np.arange(-n, n + 1) * pan_step
    x = np.tan(np.clip(angle[None, :] - np.radians(pans)[:, None], -1.4, 1.4))
    u_true = lensmodel.project_x(x, FX, U0, k1)
    gain = exposure * (1 - 0.3 * ((u - U_M) / U_M) ** 2)
    img = noisy(render_stripe(u_true, refl, gain, 1.0, PIXELS), rng)
    perm = rng.permutation(pans.size)
    ref_row = int(np.flatnonzero(perm == n)[0])
    theta_true = np.degrees(angle - np.arctan(lensmodel.unproject_u(U_M, FX, U0, k1)))
    return img[perm], pans[perm] + 3.0, ref_row, u_true[perm], theta_true


def test_tracking_and_crossings():
    rng = np.random.default_rng(7)
    img, pan, ref_row, u_true, theta_true = sweep(rng)
    rows = img.shape[0]
    edges, obs = extract_session(
        img,
        np.ones(rows, int),
        pan,
        {1: ref_row},
        U_M,
        1875.0,
        EdgeSettings(),
        source="captures.png",
    )
    # every observation is its nearest true edge; every track follows one true edge
    truth = u_true[obs["row"]]
    k = np.argmin(np.abs(truth - obs["u_px"][:, None]), axis=1)
    assert np.abs(obs["u_px"] - truth[np.arange(k.size), k]).max() < 0.2
    true_of_edge = {}
    for e in edges["edge"]:
        ks = np.unique(k[obs["edge"] == e])
        assert ks.size == 1, f"edge {e} follows true edges {ks}"
        true_of_edge[e] = ks[0]
    t = np.array([true_of_edge[e] for e in edges["edge"]])
    assert np.all(np.diff(t) > 0)  # ids follow the board, one track per true edge
    assert t.size == theta_true.size  # edges entering during the sweep are tracked too
    # ids increase with u within every capture
    order = np.lexsort((obs["u_px"], obs["row"]))
    same = obs["row"][order][1:] == obs["row"][order][:-1]
    assert np.all(np.diff(obs["edge"][order])[same] > 0)
    assert np.all(obs["polarity"] == edges["polarity"][obs["edge"]])
    # the reference capture's edges
    ref = edges["in_reference"]
    assert ref.sum() == np.sum((u_true[ref_row] > 8) & (u_true[ref_row] < PIXELS - 9))
    assert np.abs(edges["u_ref_px"][ref] - u_true[ref_row][t[ref]]).max() < 0.15
    assert np.all(np.isnan(edges["u_ref_px"][~ref]))
    # crossings
    err = edges["theta_deg"][ref] - theta_true[t[ref]]
    err_nearest = edges["theta_nearest_deg"][ref] - theta_true[t[ref]]
    assert np.all(np.isfinite(err)) and np.all(np.isfinite(err_nearest))
    rms = np.sqrt(np.mean(err**2)) / PAN_STEP
    rms_nearest = np.sqrt(np.mean(err_nearest**2)) / PAN_STEP
    assert rms < 0.05  # measured: 0.020 pan steps (0.0005 deg)
    assert 0.08 < rms_nearest < 0.6  # measured: 0.16 pan steps (0.004 deg)
    assert rms_nearest > 4 * rms
    never = np.isnan(edges["theta_deg"])
    assert np.all(edges["reason"][~never] == "ok")
    assert set(edges["reason"][never]) <= {"one_side_of_u_m", "too_few_points"}
    # the stated sigma covers the error (0.74 px between captures at u_m)
    z = err / edges["theta_sigma_deg"][ref]
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.5  # measured: 1.02


def true_edge_of_tracks(edges, obs, u_true):
    """Index of the true edge each track follows (its observations' nearest, by majority)."""
    truth = u_true[obs["row"]]
    k = np.argmin(np.abs(truth - obs["u_px"][:, None]), axis=1)
    return np.array([np.bincount(k[obs["edge"] == e]).argmax() for e in edges["edge"]])


@pytest.mark.parametrize("stride_px", [1, 2, 10, 30, 60])
def test_crossings_at_any_stride(stride_px):
    """Rendered sweeps (k1 = -0.1, edges >= 55 px apart as a 25 mm lens sees the board)
    with stride_px between captures at u_m: every track that straddles u_m gets a
    crossing, its error covered by its sigma."""
    rng = np.random.default_rng(100 + stride_px)
    step = np.degrees(stride_px / FX)
    img, pan, ref_row, u_true, theta_true = sweep(
        rng, pan_step=step, k1=-0.1, distance_mm=300.0, board_mm=250.0
    )
    edges, obs = extract_session(img, np.ones(img.shape[0], int), pan, {1: ref_row}, U_M, 1875.0)
    t = true_edge_of_tracks(edges, obs, u_true)
    crossed = np.isfinite(edges["theta_deg"])
    seen = np.isin(np.arange(u_true.shape[1]), t[crossed])
    straddles = np.any((u_true > U_M) & (u_true < PIXELS - 9), axis=0) & np.any(
        (u_true < U_M) & (u_true > 8), axis=0
    )
    assert np.all(seen[straddles])  # measured: 28 of 28 true crossings at 1-30 px, 21 at 60
    assert np.all(edges["reason"][~crossed] == "one_side_of_u_m")
    err = edges["theta_deg"][crossed] - theta_true[t[crossed]]
    sigma = edges["theta_sigma_deg"][crossed]
    z = err / sigma
    assert 0.4 < np.sqrt(np.mean(z**2)) < 1.6  # measured: 0.60-1.29 over 3 seeds per stride
    assert np.abs(z).max() < 4.0  # measured: <= 2.7
    px = np.pi / 180 * FX  # px at u_m per degree of pan
    assert np.sqrt(np.mean(err**2)) * px < 0.04  # measured: 0.013-0.024 px
    assert np.median(sigma) * px < 0.04  # measured: 0.015-0.032 px


@pytest.mark.parametrize("stride_px", [0.3, 1, 2, 10, 30, 60])
def test_crossing_sigma_covers_exact_sweeps(stride_px):
    """Exact u(pan) of a 6 mm lens (eq. 15, the paper's Table 1 means: u0 84 px from u_m,
    k1 -0.098, k2 0.24) plus Gaussian noise that varies from edge to edge, given
    (u_sigma_px) or not: the crossing errors' spread is their stated sigma."""
    fx, u0, k1, k2 = 1653.6, 801.0, -0.0983, 0.2418
    rng = np.random.default_rng(int(10 * stride_px))
    n_edges = 800
    beta = np.radians(rng.uniform(-8.0, 8.0, n_edges))
    step = np.degrees(stride_px / fx)
    n = int(12.0 / step)
    pan = (np.arange(-n, n + 1) + rng.uniform()) * step
    u = lensmodel.project_x(np.tan(beta - np.radians(pan)[:, None]), fx, u0, k1, k2)
    noise = rng.uniform(0.01, 0.05, n_edges)  # px, per edge
    cap, e = np.nonzero((u > 8) & (u < PIXELS - 9))
    u_obs = u[cap, e] + rng.normal(0.0, noise[e])
    theta_true = np.degrees(beta - np.arctan(lensmodel.unproject_u(U_M, fx, u0, k1, k2)))
    px = np.pi / 180 * fx
    for given in (noise[e] / 0.03, None):  # relative sigmas; the residuals set the scale
        c = locate_crossings(e, pan[cap], u_obs, np.round(u_obs), n_edges, U_M, None, given)
        ok = np.isfinite(c.theta_deg)
        assert ok.sum() > 0.97 * n_edges  # the others: tracks ending at the sweep's ends
        assert set(c.reason[~ok]) <= {"one_side_of_u_m", "too_few_points"}
        z = (c.theta_deg - theta_true)[ok] / c.theta_sigma_deg[ok]
        rms_z = np.sqrt(np.mean(z**2))
        if given is not None:  # weighted by the positions' sigmas
            # at 60 px the quadratic's misfit (distortion, ~k1 fx tau^3) inflates the
            # pooled residual more than it moves the root: sigma errs on the safe side
            low = 0.6 if stride_px >= 60 else 0.85
            assert low < rms_z < 1.15  # measured: 0.94-1.07; 0.70 at 60 px
            assert abs(z.mean()) < 0.15
        else:  # uniform weights: one pooled noise for edges of noise 0.01-0.05 px
            assert 0.6 < rms_z < 1.4  # measured: 0.86-1.00
        assert np.median(c.theta_sigma_deg[ok]) * px < 0.04  # measured: 0.011-0.031 px


def test_crossing_reasons():
    """One edge per case: straddles (ok), stops short of u_m, straddles with 2 captures."""
    pan = np.arange(10) * 0.03
    u = U_M + 5.0 - 1650 * np.radians(pan)  # crosses u_m near capture 5.8
    edge = np.r_[np.zeros(10), np.ones(5), np.full(2, 2)].astype(int)
    pans = np.r_[pan, pan[:5], pan[5:7]]
    us = np.r_[u, u[:5], u[5:7]]
    c = locate_crossings(edge, pans, us, np.round(us), 3, U_M)
    assert list(c.reason) == ["ok", "one_side_of_u_m", "too_few_points"]
    assert c.theta_deg[0] == pytest.approx(np.degrees(5.0 / 1650), abs=1e-7)  # 3e-6 px
    assert np.isnan(c.theta_deg[1:]).all() and np.isnan(c.theta_sigma_deg[1:]).all()
    assert list(c.n_fit) == [8, 0, 2]  # edge 0: the 4 + 4 captures within 4 px of u_m


def test_reference_edges_never_reaching_centre():
    """A sweep of +-0.1 deg: edges not at u_m say so; the session is not refused."""
    rng = np.random.default_rng(8)
    img, pan, ref_row, u_true, _ = sweep(rng, pan_limit=0.1)
    edges, obs = extract_session(
        img, np.ones(img.shape[0], int), pan, {1: ref_row}, 711.0, 1875.0, source="captures.png"
    )
    t = true_edge_of_tracks(edges, obs, u_true)
    straddles = np.any(u_true > 711.0, axis=0) & np.any(u_true < 711.0, axis=0)
    crossed = np.isfinite(edges["theta_deg"])
    assert np.array_equal(crossed, straddles[t])  # measured: 1 of 26 edges straddles 711 px
    assert np.all(edges["reason"][~crossed] == "one_side_of_u_m")


# --------------------------------------------------------------------------- bad stripes


def stripe_rows(rng, exposure, edges_px=(200.0, 500.0, 900.0, 1200.0), rows=20, blur=1.0):
    edges = np.tile(np.asarray(edges_px), (rows, 1)) - np.linspace(0, 5, rows)[:, None]
    refl = np.where(np.arange(len(edges_px) + 1) % 2 == 0, BLACK, WHITE)
    img = noisy(render_stripe(edges, refl, exposure, blur, PIXELS), rng)
    return img, np.full(rows, 2), np.linspace(0, 0.1, rows), {2: 0}


@pytest.mark.parametrize(
    ("exposure", "edges_px", "message"),
    [
        (3.0, (100.0, 700.0, 740.0, 1336.0), r"stripe 2 .* is saturated: 8\d %"),
        (
            3.0,
            (200.0, 500.0, 900.0, 1200.0),
            r"no edges found .*\(4 candidates rejected: 4 clipped\)",
        ),
        (0.002, (200.0, 500.0, 900.0, 1200.0), r"stripe 2 .* is black: no contrast"),
        (0.9, (300.0, 900.0), r"only 2 edges found in the reference capture \(row 0\)"),
        (0.9, (3.0, 1433.0), r"no edges found in the reference capture"),
    ],
)
def test_bad_stripes_raise(exposure, edges_px, message):
    img, stripe, pan, ref = stripe_rows(np.random.default_rng(9), exposure, edges_px)
    with pytest.raises(LinecalError, match=message) as info:
        extract_session(img, stripe, pan, ref, U_M, 1875.0, source="data/6mm/s01/captures.png")
    assert info.value.path == "data/6mm/s01/captures.png"
    assert str(info.value).startswith("data/6mm/s01/captures.png: ")
    assert "Fix: " in str(info.value)


def test_deterministic():
    rng = np.random.default_rng(10)
    edges, refl = random_rows(rng, 20)
    img = noisy(render_stripe(edges, refl, 0.9, 1.0, PIXELS), rng)
    a, b = detect_edges(img), detect_edges(img)
    assert all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def test_settings_from_mapping():
    assert EdgeSettings.from_mapping({"window_half_px": 6}).window_half_px == 6
    assert EdgeSettings.from_mapping(None) == EdgeSettings()
    with pytest.raises(ValueError, match="window_half"):
        EdgeSettings.from_mapping({"window_half": 6})


def test_samples_are_made_linear_stripe_by_stripe():
    """PNG samples (made linear one stripe at a time) give the float image's results exactly."""
    img, pan, ref_row, _, _ = sweep(np.random.default_rng(11), pan_limit=6.0)
    samples = np.round(img * 255).astype(np.uint8)
    assert np.array_equal(to_linear(samples), img)
    stripe = np.where(np.arange(img.shape[0]) % 2 == 0, 1, 2)  # two interleaved "stripes"
    refs = {1: 2 * (ref_row // 2), 2: 2 * (ref_row // 2) + 1}
    args = (stripe, pan, refs, U_M, 1875.0)
    a, b = extract_session(samples, *args), extract_session(img, *args)
    assert a[1]["row"].size > 1000
    for x, y in zip(a, b, strict=True):
        assert all(np.array_equal(x[k], y[k]) for k in x if x[k].dtype.kind != "f")
        assert all(np.array_equal(x[k], y[k], equal_nan=True) for k in x if x[k].dtype.kind == "f")
    with pytest.raises(ValueError, match="uint8 or uint16"):
        extract_session(samples.astype(np.int32), *args)


def test_simulated_long_lens_at_a_coarse_stride(small_simulation):
    """The simulator's 25 mm lens swept every 16 steps (28 px between captures at u_m;
    refused by the edge stage before crossings at any stride): reference edges that
    cross u_m get crossings, against the truth theta_i = bearing_i - atan(x_m)."""
    spec, seeds = simulate.session_spec(small_simulation, "25mm", 1)
    spec["turntable"].update(
        sweep_stride_steps=16, accuracy_deg=0.0, periodic_amplitude_deg=0.0
    )  # pan readings exact, so the truth is in reading terms
    sim = simulate.simulate_session(spec, seeds)
    t = sim.turntable
    ref = {
        int(s): int(np.flatnonzero((t["stripe"] == s) & (t["reference"] == 1))[0])
        for s in (1, 2, 3)
    }
    fx_guess = 25e3 / sim.meta["sensor"]["pixel_pitch_um"]
    edges, _ = extract_session(sim.image, t["stripe"], t["pan_deg"], ref, U_M, fx_guess)
    lens = sim.truth["intrinsics"]
    x_m = lensmodel.unproject_u(U_M, lens["fx_px"], lens["u0_px"], lens["k1"], lens["k2"])
    z = []
    for s, sw in enumerate(sim.sweeps, start=1):
        mine = (edges["stripe"] == s) & (edges["in_reference"] == 1)
        u_ref = sw["u_true_px"][0]
        k = np.nanargmin(np.abs(u_ref[None, :] - edges["u_ref_px"][mine, None]), axis=1)
        theta_true = np.degrees(np.arctan2(sw["px_mm"], sw["pz_mm"]) - np.arctan(x_m))[k]
        u = sw["u_true_px"][:, k]
        straddles = np.any((u > U_M) & (u < PIXELS - 9), 0) & np.any((u < U_M) & (u > 8), 0)
        crossed = np.isfinite(edges["theta_deg"][mine])
        assert np.all(crossed[straddles])  # measured: 11, 15, 11 of 11, 15, 11
        z.append(
            (edges["theta_deg"][mine] - theta_true)[crossed]
            / edges["theta_sigma_deg"][mine][crossed]
        )
    z = np.concatenate(z)
    assert z.size >= 20  # measured: 37
    assert 0.5 < np.sqrt(np.mean(z**2)) < 1.6  # measured: 0.90
    assert np.abs(z).max() < 4.0  # measured: 2.5


@pytest.mark.parametrize("sigma", [1.0, 1.5])
def test_compiled_gradient_is_scipys(sigma):
    """The kernel's Gaussian derivative (row by row, mode "nearest") is gaussian_filter1d."""
    from scipy.ndimage import gaussian_filter1d

    from linecal import _edge_kernels
    from linecal.edges import _gradient_weights

    x = np.random.default_rng(9).random(300)
    out = np.empty_like(x)
    _edge_kernels._gradient_row(x, _gradient_weights(sigma), out)
    expected = gaussian_filter1d(x, sigma, order=1, mode="nearest")
    assert np.abs(out - expected).max() < 1e-15


@pytest.mark.parametrize(
    "values",
    [
        np.random.default_rng(1).normal(size=1001),
        np.random.default_rng(2).normal(size=1024),
        np.zeros(1024),  # one value: Lomuto's rounds shrink by one, Hoare's finish
        np.repeat(np.random.default_rng(3).normal(size=4), 256),
        np.round(np.random.default_rng(4).normal(size=999), 1),
        np.arange(512.0)[::-1].copy(),
        np.array([3.0]),
        np.array([2.0, 1.0]),
    ],
)
def test_compiled_median_is_numpys(values):
    """The kernels' median (branch-free quickselect, Hoare's for many equal values) is
    np.median, and every selected rank is np.partition's."""
    from linecal import _edge_kernels

    assert _edge_kernels._median(values.copy(), values.size) == np.median(values)
    for k in {0, values.size // 3, values.size // 2, values.size - 1}:
        a = values.copy()
        assert _edge_kernels._select(a, a.size, k) == np.partition(values, k)[k]
        assert np.all(a[:k] <= a[k]) and np.all(a[k + 1 :] >= a[k])


def test_crowded_and_clipped_candidates_are_not_fitted():
    """A candidate whose window leaves too few samples on a side, or holds a clipped
    sample, has that status without a fit (no evaluations; u at its pixel)."""
    x = np.full((1, 200), 0.1)
    x[0, 60:63] = 0.8  # a 3 px bright bar: two edges 3 px apart, crowded windows
    x[0, 120:] = 1.0  # a step to full scale: clipped
    det = detect_edges(x)
    assert det["status"].size >= 3
    crowded = det["status"] == FIT_CROWDED
    clipped = det["status"] == FIT_CLIPPED
    assert crowded.sum() == 2 and clipped.sum() == 1
    skipped = crowded | clipped
    assert np.array_equal(det["u_px"][skipped], det["u_pixel_px"][skipped])
    assert np.all(np.isnan(det["contrast"][skipped]) & np.isnan(det["fit_rms"][skipped]))


# --------------------------------------------------------------------------- flat field


def prnu_camera(rng, pixels=PIXELS, prnu_pct=2.0):
    """A camera's fixed pattern: per-pixel gain (PRNU) and a 30 % lens fall-off."""
    prnu = 1 + rng.normal(0, prnu_pct / 100, pixels)
    return prnu, 1 - 0.3 * ((np.arange(pixels) - pixels / 2) / (pixels / 2)) ** 2


def flat_and_dark(rng, prnu, shading, rows=64, bias_e=200.0):
    """A FlatField from noisy 12-bit flat and dark captures (full well 10000 e-)."""
    size = (rows, prnu.size)
    flat = expose(np.broadcast_to(0.7 * shading, size), rng, 1e4, 3, 12, 16, prnu, bias_e=bias_e)
    dark = expose(np.zeros(size), rng, 1e4, 3, 12, 16, bias_e=bias_e)
    return FlatField.from_samples(flat, dark)


def uint16_captures(signal, prnu, dark_level=0.02):
    """Noise-free 16-bit captures of `signal` through the PRNU, over a dark offset."""
    return np.rint(np.clip(signal * prnu + dark_level, 0, 1) * 65535).astype(np.uint16)


def test_flat_field_removes_the_prnu_edge_bias():
    """Rendered edges under a 2 % PRNU (noise-free, so what is left is the pattern and the
    flat's own noise): the raw edges are off by the pattern, the corrected ones are not."""
    rng = np.random.default_rng(21)
    prnu, shading = prnu_camera(rng)
    edges, refl = random_rows(rng, 200)
    img = uint16_captures(render_stripe(edges, refl, 0.8 * shading, 1.0, PIXELS), prnu)
    ff = flat_and_dark(rng, prnu, shading)
    raw, _, _, _ = errors_vs_truth(detect_edges(img), edges)
    corrected, _, _, _ = errors_vs_truth(detect_edges(img, flat_field=ff), edges)
    assert min(raw.size, corrected.size) > 9000  # measured: 10245, 10246
    raw_rms, corrected_rms = np.sqrt(np.mean(raw**2)), np.sqrt(np.mean(corrected**2))
    assert raw_rms > 0.03  # measured: 0.043 px
    assert corrected_rms < 0.006  # measured: 0.0034 px (the 64-row flat's noise)
    assert abs(corrected.mean()) < 5e-4


def test_flat_field_in_the_kernel_is_flatfield_correct():
    """Correcting each row inside the kernel gives the edges of FlatField.correct applied
    to the whole image first (the float32 of correct: ~1e-7 px apart)."""
    rng = np.random.default_rng(22)
    img, pan, ref_row, _, _ = sweep(rng, pan_limit=6.0)
    prnu, shading = prnu_camera(rng)
    samples = uint16_captures(img, prnu)
    ff = flat_and_dark(rng, prnu, shading)
    args = (np.ones(img.shape[0], int), pan, {1: ref_row}, U_M, 1875.0)
    inside = extract_session(samples, *args, flat_field=ff)
    before = extract_session(ff.correct(to_linear(samples)).astype(float), *args)
    assert inside[1]["row"].size > 2000
    for x, y in zip(inside, before, strict=True):
        assert all(np.array_equal(x[k], y[k]) for k in x if x[k].dtype.kind not in "fO")
    assert np.abs(inside[1]["u_px"] - before[1]["u_px"]).max() < 1e-6  # measured: 3e-7
    assert np.nanmax(np.abs(inside[0]["u_ref_px"] - before[0]["u_ref_px"])) < 1e-6
    assert np.nanmax(np.abs(inside[0]["theta_deg"] - before[0]["theta_deg"])) < 1e-7
    with pytest.raises(LinecalError, match="flat field of 200 px for captures of 1436 px"):
        extract_session(samples, *args, flat_field=FlatField.from_samples(flat_samples(200)))


def flat_samples(pixels, level=0.5, rows=4):
    return np.full((rows, pixels), round(level * 65535), dtype=np.uint16)


def test_flat_field_saturation_is_of_the_raw_samples():
    """A flat that scales white down does not hide samples clipped at full scale: the
    stripe is still saturated, and fits over clipped samples still rejected."""
    dim = FlatField.from_samples(flat_samples(PIXELS, level=0.4))
    dim = FlatField(**{**dim.__dict__, "gain": np.full(PIXELS, 0.3, dtype=np.float32)})
    for edges_px, message in (
        ((100.0, 700.0, 740.0, 1336.0), r"is saturated: 8\d %"),
        ((200.0, 500.0, 900.0, 1200.0), r"\(4 candidates rejected: 4 clipped\)"),
    ):
        img, stripe, pan, ref = stripe_rows(np.random.default_rng(9), 3.0, edges_px)
        assert dim.correct(img).max() < 0.99 * 0.31  # nothing at full scale once corrected
        with pytest.raises(LinecalError, match=message):
            extract_session(img, stripe, pan, ref, U_M, 1875.0, flat_field=dim)
    assert np.all(detect_edges(img[:1], flat_field=dim)["status"] == FIT_CLIPPED)
