"""The built-in synthetic rig: a line camera on a pan turntable sweeping a striped board.

    sim = simulate_session(spec, seed_sequence)
    sim.meta        # session.yaml contents (format 1)
    sim.image       # (captures, pixels) uint8/uint16 PNG samples
    sim.turntable   # columns of turntable.vnl
    sim.truth       # truth.yaml contents: every parameter the data was made with

Geometry (all in the pan plane, which the sensor line sweeps; 2-D because the
line camera sees nothing else). World frame W = the turntable head at the
physical pan of the stripe's reference capture: z forward, x toward +u. At a
physical pan phi (radians, positive turns the view toward +u) a world point p
is, in the head frame, x_H = x cos(phi) - z sin(phi), z_H = x sin(phi) + z cos(phi);
the projection centre sits at `c_H = (axis_offset_x_mm, axis_offset_z_mm)` in the
head frame (the paper assumes (0, 0)); the camera looks along head +z. A point
projects to u through the lens model of record (eq. 15).

Placement follows Section 3.2 of the paper: for each stripe the board is set up
so that at the reference pose the image centre u_m looks at the stripe centre
(up to an alignment error of a fraction of a pixel), the board perpendicular to
that line of sight (up to a small yaw error), at the stated distance from the
pan axis (the turntable tilts between stripes, so each stripe's distance is
distance / cos(tilt)). The board is printed once: every session sweeps the same
stripes. Each stripe is symmetric about its centre, which is an edge; segments
are 10, 20 and 30 mm long.

Image formation: the segment pattern is blurred by a Gaussian PSF and integrated
over each pixel (`render.render_stripe`), multiplied by a smooth gain (cos^4
vignetting, uneven illumination along the board, lamp flicker per capture),
then exposed with photo-response non-uniformity (one per camera), shot and
read noise and quantised by the ADC (`render.expose`).

The turntable moves in whole steps: every pan reading is an integer multiple
of `step_deg`; the physical pan is the reading plus an optional periodic gear
error and random error (`accuracy_deg`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from linecal import lensmodel, render


@dataclass
class SimulatedSession:
    meta: dict
    image: np.ndarray | None  # None when made with make_image=False
    turntable: dict[str, np.ndarray]
    truth: dict
    sweeps: list[dict] = field(default_factory=list, repr=False)  # per stripe, see below


def board_layout(rng: np.random.Generator, segment_lengths_mm, half_length_mm: float):
    """Edge positions (mm from the stripe centre, ascending) of one symmetric stripe.

    The centre is an edge; segments outward from it are drawn from
    `segment_lengths_mm` and mirrored, so left and right halves match.
    """
    right = [0.0]
    while right[-1] < half_length_mm:
        right.append(right[-1] + float(rng.choice(segment_lengths_mm)))
    right = np.array(right)
    return np.concatenate([-right[:0:-1], right])


def _rot(phi):
    return np.cos(phi), np.sin(phi)


def world_to_camera(px, pz, phi, c_x, c_z):
    """Camera coordinates (x, z) of world points (px, pz) at physical pan phi (broadcasting)."""
    cphi, sphi = _rot(phi)
    x_h = px * cphi - pz * sphi
    z_h = px * sphi + pz * cphi
    return x_h - c_x, z_h - c_z


def camera_ray_on_board(x_norm, phi, c_x, c_z, p0, b):
    """Board coordinate X (mm along the stripe from its centre) seen along x_norm at pan phi."""
    cphi, sphi = _rot(phi)
    # ray in head frame: c + t (x, 1); rotate head -> world by phi
    ox = c_x * cphi + c_z * sphi
    oz = -c_x * sphi + c_z * cphi
    dx = x_norm * cphi + sphi
    dz = -x_norm * sphi + cphi
    # solve o + t d = p0 + X b
    det = dx * (-b[1]) - dz * (-b[0])
    rx, rz = p0[0] - ox, p0[1] - oz
    X = (dx * rz - dz * rx) / det
    return X


def simulate_session(
    spec: dict, seeds: np.random.SeedSequence, progress=None, make_image: bool = True
) -> SimulatedSession:
    """Make one synthetic session from a lens/rig `spec` (the config's simulation block
    merged with one lens entry) and a seed sequence (session noise; the board and
    the camera's PRNU come from `spec["board"]["seed"]` and `spec["camera_seed"]`).

    `sweeps` holds, per stripe, the exact geometry behind the captures: `u_true_px`
    (captures, edges) where each edge projects (NaN behind the camera), `ahead`,
    `reading_deg`, `phys_deg` (physical pan relative to the reference capture),
    the board's world points `px_mm`, `pz_mm`, its origin `p0_mm` and direction `b`.
    With make_image=False no image is made (`image` is None): the observation-level
    benchmarks (`linecal.obsim`) need only `sweeps`; the noise draws then differ
    from a rendered session of the same seed."""
    rng = np.random.default_rng(seeds)
    sensor, lens, geo = spec["sensor"], spec["lens"], spec["geometry"]
    tt, board, im = spec["turntable"], spec["board"], spec["imaging"]
    pixels = int(sensor["pixels"])
    u_m = (pixels - 1) / 2
    fx, u0, k1, k2 = (float(lens[k]) for k in ("fx_px", "u0_px", "k1", "k2"))
    step = float(tt["step_deg"])
    stride = int(tt["sweep_stride_steps"])
    c_x, c_z = (float(v) for v in geo["axis_offset_mm"])

    x_m = float(lensmodel.unproject_u(u_m, fx, u0, k1, k2))
    x_lo, x_hi = lensmodel.sensor_field_x(pixels, fx, u0, k1, k2)
    half_fov_rad = max(abs(np.arctan(x_lo) - np.arctan(x_m)), abs(np.arctan(x_hi) - np.arctan(x_m)))

    board_rng = np.random.default_rng(int(board["seed"]))
    n_stripes = int(board["stripes"])
    distance_mm = float(geo["distance_mm"]) + rng.normal(0, float(geo["distance_sigma_mm"]))
    stripe_pitch_mm = 2 * float(board["stripe_height_mm"])
    heights_mm = (np.arange(n_stripes) - (n_stripes - 1) / 2) * stripe_pitch_mm
    tilts_deg = np.degrees(np.arctan2(heights_mm, distance_mm))
    # the board must cover the view at the ends of the sweep: twice the half field of view
    reach = distance_mm * np.tan(min(2 * half_fov_rad + np.radians(3), np.radians(80)))
    layouts = [
        board_layout(board_rng, board["segment_lengths_mm"], reach) for _ in range(n_stripes)
    ]
    first_white = board_rng.integers(0, 2, n_stripes)

    def pan_error_deg(reading_deg):
        a = float(tt["periodic_amplitude_deg"])
        return a * np.sin(2 * np.pi * reading_deg / float(tt["periodic_period_deg"]) + tt_phase)

    tt_phase = rng.uniform(0, 2 * np.pi)
    reference_reading_steps = rng.integers(-2000, 2000)
    margin_rad = np.radians(float(tt["margin_deg"])) + np.hypot(c_x, c_z) / distance_mm

    prnu = None
    if float(im["prnu_pct"]) > 0:
        prnu = 1 + np.random.default_rng(int(spec["camera_seed"])).normal(
            0, float(im["prnu_pct"]) / 100, pixels
        )

    rows_image, rec_stripe, rec_pan, rec_ref, rec_tilt = [], [], [], [], []
    sweeps: list[dict] = []
    truth_stripes = []
    for s in range(n_stripes):
        D = distance_mm / np.cos(np.radians(tilts_deg[s]))
        # line of sight to the stripe centre at the reference pose (alignment error in px)
        align_px = rng.normal(0, float(geo["alignment_sigma_px"]))
        x_c = float(lensmodel.unproject_u(u_m + align_px, fx, u0, k1, k2))
        d = np.array([x_c, 1.0]) / np.hypot(x_c, 1.0)
        cvec = np.array([c_x, c_z])
        t = -cvec @ d + np.sqrt((cvec @ d) ** 2 - cvec @ cvec + D**2)
        p0 = cvec + t * d
        yaw = np.radians(rng.normal(float(geo["board_yaw_deg"]), float(geo["board_yaw_sigma_deg"])))
        perp = np.array([d[1], -d[0]])
        b = np.array(
            [
                perp[0] * np.cos(yaw) - perp[1] * np.sin(yaw),
                perp[0] * np.sin(yaw) + perp[1] * np.cos(yaw),
            ]
        )
        X = layouts[s]
        px, pz = p0[0] + X * b[0], p0[1] + X * b[1]

        # pan range: bring every edge seen in the reference capture to u_m, plus a margin
        xr, zr = world_to_camera(px, pz, 0.0, c_x, c_z)
        u_ref = np.where(
            zr > 0, lensmodel.project_x(xr / np.where(zr > 0, zr, 1), fx, u0, k1, k2), np.nan
        )
        seen = (u_ref > 0) & (u_ref < pixels - 1)
        ang = np.arctan2(px[seen], pz[seen]) - np.arctan2(p0[0], p0[1])
        lo, hi = ang.min() - margin_rad, ang.max() + margin_rad
        n_lo = int(np.floor(np.degrees(lo) / (step * stride)))
        n_hi = int(np.ceil(np.degrees(hi) / (step * stride)))
        n_steps = np.concatenate([[0], np.arange(n_lo, n_hi + 1) * stride])
        readings = (reference_reading_steps + n_steps) * step
        ref_reading = reference_reading_steps * step
        noise = rng.normal(0, float(tt["accuracy_deg"]), n_steps.size)
        phys_deg = (readings - ref_reading) + (pan_error_deg(readings) - pan_error_deg(ref_reading))
        phys_deg = phys_deg + noise - noise[0]
        phi = np.radians(phys_deg)[:, None]

        xc, zc = world_to_camera(px[None, :], pz[None, :], phi, c_x, c_z)
        ahead = zc > 1.0
        xn = np.where(ahead, xc / np.where(ahead, zc, 1.0), 0.0)
        xn = np.clip(xn, -2.0, 2.0)  # far outside any field of view here
        edges_u = lensmodel.project_x(xn, fx, u0, k1, k2)
        edges_u = np.where(ahead, edges_u, np.where(xc > 0, 1e6, -1e6))
        edges_u = np.maximum.accumulate(edges_u, axis=1)  # keep order past the field edge

        rec_stripe.append(np.full(n_steps.size, s + 1))
        rec_pan.append(readings)
        rec_ref.append((np.arange(n_steps.size) == 0).astype(int))
        rec_tilt.append(np.full(n_steps.size, tilts_deg[s]))
        sweeps.append(
            {
                "u_true_px": np.where(ahead & (np.abs(xn) < 2.0), edges_u, np.nan),
                "ahead": ahead,
                "reading_deg": readings,
                "phys_deg": phys_deg,
                "px_mm": px,
                "pz_mm": pz,
                "p0_mm": p0,
                "b": b,
            }
        )
        truth_stripes.append(
            {
                "stripe": s + 1,
                "distance_mm": float(D),
                "tilt_deg": float(tilts_deg[s]),
                "yaw_deg": float(np.degrees(yaw)),
                "alignment_px": float(align_px),
                "reference_reading_deg": float(ref_reading),
                "layout_mm": X.tolist(),
                "u_ref_px": [float(v) for v in edges_u[0][seen]],
            }
        )
        if not make_image:
            continue

        refl = np.where(
            (np.arange(X.size + 1) % 2) == first_white[s], 1.0, float(im["black_ratio"])
        )
        # smooth gain per pixel: exposure x cos^4 vignetting x illumination along the board
        u_pix = np.arange(pixels, dtype=float)
        x_pix = lensmodel.unproject_u(u_pix, fx, u0, k1, k2)
        vignetting = np.cos(np.arctan(x_pix)) ** float(im["vignetting_power"])
        Xb = camera_ray_on_board(x_pix[None, :], phi, c_x, c_z, p0, b)
        g1, g2 = (
            rng.normal(0, float(im["illumination_slope"])),
            -abs(float(im["illumination_curvature"])),
        )
        scale = float(im["illumination_scale_mm"])
        illum = 1 + g1 * (Xb / scale) + g2 * (Xb / scale) ** 2
        flicker = 1 + rng.normal(0, float(im["flicker_pct"]) / 100, (n_steps.size, 1))
        gain = float(im["white_level"]) * vignetting[None, :] * np.clip(illum, 0.2, 2.0) * flicker
        if progress is not None:
            progress(f"stripe {s + 1} of {n_stripes}: {n_steps.size} captures")
        signal = render.render_stripe(edges_u, refl, gain, float(im["blur_sigma_px"]), pixels)
        rows_image.append(
            render.expose(
                signal,
                rng,
                float(im["full_well_e"]),
                float(im["read_noise_e"]),
                int(im["adc_bits"]),
                int(im["png_bits"]),
                prnu=prnu,
            )
        )

    image = np.concatenate(rows_image, axis=0) if make_image else None
    n = sum(r.size for r in rec_pan)
    turntable = {
        "row": np.arange(n),
        "stripe": np.concatenate(rec_stripe),
        "pan_deg": np.concatenate(rec_pan),
        "reference": np.concatenate(rec_ref),
        "tilt_deg": np.concatenate(rec_tilt),
    }
    meta = {
        "format": 1,
        "lens": str(spec["lens_label"]),
        "session": str(spec["session_id"]),
        "nominal_focal_length_mm": float(lens["nominal_focal_length_mm"]),
        "sensor": {"pixels": pixels, "pixel_pitch_um": float(sensor["pixel_pitch_um"])},
        "turntable": {"step_deg": step, "accuracy_deg": float(tt["accuracy_deg"])},
        "board": {
            "stripe_height_mm": float(board["stripe_height_mm"]),
            "segment_lengths_mm": [float(v) for v in board["segment_lengths_mm"]],
            "distance_mm": float(geo["distance_mm"]),
        },
        "source": "synthetic",
        "notes": "made by linecal's simulator (scripts/simulate_session.py); truth in truth.yaml",
        "extra": {"simulator": {"sweep_stride_steps": stride}},
    }
    truth = {
        "format": 1,
        "lensmodel": "LENSMODEL_OPENCV4",
        "intrinsics": {"fx_px": fx, "u0_px": u0, "k1": k1, "k2": k2},
        "tan_theta0": x_m,
        "image_center_px": u_m,
        "geometry": {
            "distance_mm": distance_mm,
            "axis_offset_mm": [c_x, c_z],
            "stripes": truth_stripes,
        },
        "turntable": {
            "step_deg": step,
            "sweep_stride_steps": stride,
            "accuracy_deg": float(tt["accuracy_deg"]),
            "periodic_amplitude_deg": float(tt["periodic_amplitude_deg"]),
            "periodic_period_deg": float(tt["periodic_period_deg"]),
            "periodic_phase_rad": float(tt_phase),
        },
        "imaging": {k: im[k] for k in im},
    }
    return SimulatedSession(meta, image, turntable, truth, sweeps)


def session_spec(
    simulation: dict, lens_key: str, index: int
) -> tuple[dict, np.random.SeedSequence]:
    """The spec of synthetic session `index` (1-based) of catalog lens `lens_key`.

    `simulation` is the validated `simulation` block of the workflow config. A
    lens entry's `geometry`, `turntable` and `imaging` dicts override the common
    blocks. Seeds depend on (seed, lens key, index) only, so adding a lens or a
    session never changes the others.
    """
    try:
        lens = simulation["catalog"][lens_key]
    except KeyError:
        raise KeyError(f"lens {lens_key!r} is not in simulation.catalog") from None
    spec = {
        "lens_label": lens["label"],
        "session_id": f"s{index:02d}",
        "sensor": dict(simulation["sensor"]),
        "lens": {k: lens[k] for k in ("nominal_focal_length_mm", "fx_px", "u0_px", "k1", "k2")},
        "geometry": {
            **simulation["geometry"],
            "distance_mm": lens["distance_mm"],
            **lens.get("geometry", {}),
        },
        "turntable": {
            **simulation["turntable"],
            "sweep_stride_steps": lens.get("sweep_stride_steps", 4),
            **lens.get("turntable", {}),
        },
        "board": dict(simulation["board"]),
        "imaging": {**simulation["imaging"], **lens.get("imaging", {})},
        "camera_seed": simulation["camera_seed"],
    }
    key = int.from_bytes(lens_key.encode(), "little") % (2**63)
    return spec, np.random.SeedSequence([int(simulation["seed"]), key, index])
