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
the projection centre sits at `axis_offset_mm` = (x, z) in the contract's head frame
(z along the line of sight of u_m in the reference pose; the paper assumes (0, 0)),
turned into this frame, whose +z is the camera's optical axis (`linecal.headframe`). A point
projects to u through the lens model of record (eq. 15).

Placement follows Section 3.2 of the paper: for each stripe the board is set up
so that at the reference pose the image centre u_m looks at the stripe centre
(up to an alignment error of a fraction of a pixel), the board perpendicular to
that line of sight (up to a small yaw error), at the stated distance from the
pan axis (the turntable tilts between stripes, so each stripe's distance is
distance / cos(tilt): a tilt_over_pan head, which session.yaml states as
`turntable.head`; a spec's `head` block renders either kind in 3-D). The board's
layout comes from its own seed (the same draws in every session, each stripe long
enough to cover the session's field);
each stripe is symmetric about its centre, which is an edge; segments are 10,
20 and 30 mm long. With `board.same_layout` every stripe is printed with one
layout, long enough for the entry's farthest distance, and session.yaml states
it (`board.layout_mm`).

Image formation: the segment pattern is blurred by a Gaussian PSF and integrated
over each pixel (`render.render_stripe`), multiplied by a smooth gain (cos^4
vignetting, uneven illumination along the board, lamp flicker per capture),
then exposed with photo-response non-uniformity (one pattern per camera), shot
and read noise, an optional dark offset, and quantised by the ADC
(`render.photo_electrons`, `render.read_out`), block by block of rows so that a
16k-pixel sweep never needs more than a few blocks of float memory. With a
`flat_field` block the camera also takes flat.png (a uniformly lit white target
through the same lens) and dark.png (lens capped), from their own noise stream.

Cameras: the default sensor (`simulation.sensor`) is one camera, its PRNU from
`camera_seed`; a catalog entry's `sensor` override is another camera, named by
its `camera` key (default "<pixels>px-<pitch>um"), its PRNU from (camera_seed,
name): all entries of one camera share one pattern, as a real camera does.

Mounts: a catalog entry with `mount: {distances_mm: [...]}` makes every group
of `sessions_per_mount` consecutive session numbers (default: one per distance) one
mounting of the camera on the turntable, `mount.id` "<lens key>-mNN", the
board distance cycling through `distances_mm` within the group, the projection
centre at `mount.axis_offset_mm`; `prior_sigma_mm` adds a hand-measured prior
(the truth plus a draw of that sigma, one per mount) to session.yaml.

The turntable moves in whole steps: every pan reading is an integer multiple
of `step_deg`; the physical pan is the reading plus an optional periodic gear
error and random error (`accuracy_deg`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from linecal import head, headframe, lensmodel, render

# Spawn keys of the noise streams of optional features: each draws from its own
# stream, so enabling it never changes the draws of anything else.
FLAT_STREAM = 0x666C6174  # flat.png and dark.png of a session
PRIOR_STREAM = 0x6D6F756E  # a mount's hand-measured axis-offset prior (one per mount)
SYSTEMATIC_STREAM = 0x73797374  # a turntable's smooth systematic error (`systematic_pan`)
# Normalised coordinates beyond the field are clipped here (kept beyond any field).
X_CLIP = 2.0
# The head a spec without a `head` block is rendered with (session.yaml states it): the
# paper's geometry, the pan stage tilted with the camera between stripes (each stripe at
# distance / cos(tilt)), the camera without pitch or roll on it.
DEFAULT_HEAD = "tilt_over_pan"
# Samples per rendered block of rows (float64 temporaries of 8 MB each).
BLOCK_SAMPLES = 1_000_000
# White level of a simulated flat (full scale at the image centre) unless set.
FLAT_WHITE_LEVEL = 0.7


@dataclass
class SimulatedSession:
    meta: dict
    image: np.ndarray | None  # None when made with make_image=False
    turntable: dict[str, np.ndarray]
    truth: dict
    sweeps: list[dict] = field(default_factory=list, repr=False)  # per stripe, see below
    flat: np.ndarray | None = None  # flat.png samples (rows, pixels), with a flat_field block
    dark: np.ndarray | None = None  # dark.png samples (rows, pixels)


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


def camera_prnu(spec: dict) -> np.ndarray | None:
    """The camera's fixed photo-response pattern (pixels,): 1 + N(0, prnu_pct %), or None at 0.

    Drawn from `spec["camera_seed"]` alone, so every session of one camera has
    the same pattern (scaled by its `prnu_pct`).
    """
    pct = float(spec["imaging"]["prnu_pct"])
    if pct <= 0:
        return None
    pixels = int(spec["sensor"]["pixels"])
    seed = spec["camera_seed"]
    seed = int(seed) if np.isscalar(seed) else [int(v) for v in seed]
    return 1 + np.random.default_rng(seed).normal(0, pct / 100, pixels)


@dataclass(frozen=True)
class _Lens:
    pixels: int
    u_m: float
    fx: float
    u0: float
    k1: float
    k2: float
    x_m: float  # tan(theta0): the normalised coordinate seen at u_m
    half_fov_rad: float
    x_clip: float  # normalised coordinates are clipped beyond the field to +-x_clip

    @classmethod
    def from_spec(cls, spec: dict) -> _Lens:
        lens = spec["lens"]
        pixels = int(spec["sensor"]["pixels"])
        u_m = float(spec["sensor"].get("image_center_px", (pixels - 1) / 2))
        fx, u0, k1, k2 = (float(lens[k]) for k in ("fx_px", "u0_px", "k1", "k2"))
        x_m = float(lensmodel.unproject_u(u_m, fx, u0, k1, k2))
        x_lo, x_hi = lensmodel.sensor_field_x(pixels, fx, u0, k1, k2)
        half_fov = max(abs(np.arctan(x_lo) - np.arctan(x_m)), abs(np.arctan(x_hi) - np.arctan(x_m)))
        x_clip = max(X_CLIP, 1.25 * max(abs(x_lo), abs(x_hi)))  # X_CLIP for narrow fields
        return cls(pixels, u_m, fx, u0, k1, k2, x_m, float(half_fov), float(x_clip))

    @property
    def angle_m(self) -> float:
        """The angle (rad) of u_m's line of sight from the optical axis: the head frame's turn."""
        return float(np.arctan(self.x_m))

    def project(self, x):
        return lensmodel.project_x(x, self.fx, self.u0, self.k1, self.k2)

    def unproject(self, u):
        return lensmodel.unproject_u(u, self.fx, self.u0, self.k1, self.k2)


def printed_board(board: dict, half_fov_rad: float, distance_mm: float, design_distance_mm):
    """(layouts, first_white) of every stripe, from the board's own seed.

    Each stripe covers the view at the ends of the sweep (twice the half field
    of view) at `distance_mm`; with `same_layout` one layout covering it at
    `design_distance_mm` is printed on every stripe."""
    board_rng = np.random.default_rng(int(board["seed"]))
    n_stripes = int(board["stripes"])
    view = np.tan(min(2 * half_fov_rad + np.radians(3), np.radians(80)))
    if board.get("same_layout", False):
        layout = board_layout(board_rng, board["segment_lengths_mm"], design_distance_mm * view)
        layouts = [layout] * n_stripes
    else:
        reach = distance_mm * view
        layouts = [
            board_layout(board_rng, board["segment_lengths_mm"], reach) for _ in range(n_stripes)
        ]
    return layouts, board_rng.integers(0, 2, n_stripes)


@dataclass(frozen=True)
class _Rig:
    """What every stripe's sweep of one session shares."""

    lens: _Lens
    c_x: float  # projection centre in the head frame, mm
    c_z: float
    step_deg: float
    stride: int
    turntable: dict
    phase_rad: float  # of the periodic pan error
    reference_steps: int  # pan reading of the reference captures, in steps
    margin_rad: float
    head: dict | None = None  # spec["head"] (`head_view`); None: the paper's pan plane
    # the smooth systematic error (`systematic_pan`): Legendre P1.. amplitudes (deg at
    # +-systematic_half_deg about the reference reading); () none
    systematic_deg: tuple[float, ...] = ()
    systematic_half_deg: float = 1.0

    def pan_error_deg(self, reading_deg):
        a = float(self.turntable["periodic_amplitude_deg"])
        period = float(self.turntable["periodic_period_deg"])
        error = a * np.sin(2 * np.pi * reading_deg / period + self.phase_rad)
        if self.systematic_deg:
            t = (reading_deg - self.reference_steps * self.step_deg) / self.systematic_half_deg
            error = error + np.polynomial.legendre.legval(t, [0.0, *self.systematic_deg])
        return error


def systematic_pan(spec: dict, seeds, half_span_deg: float) -> dict:
    """A turntable's smooth systematic error as turntable.accuracy_deg defines it (the
    1-sigma of a reading, random and systematic, docs/session-format.md): with
    spec["turntable"]["systematic_shapes"] = n, per session Legendre P1 (an angle-scale
    error), P2, .. Pn of the reading over +-half_span_deg (the sweep's half span) about
    the reference reading, each amplitude (at the span's ends) normal with sigma
    accuracy_deg, from its own stream (the other draws unchanged); {} without it.
    Returns _Rig's systematic_deg and systematic_half_deg."""
    tt = spec["turntable"]
    n = int(tt.get("systematic_shapes", 0))
    if n <= 0:
        return {}
    a = _stream(seeds, SYSTEMATIC_STREAM).normal(0, float(tt["accuracy_deg"]), n)
    return {"systematic_deg": tuple(float(v) for v in a), "systematic_half_deg": half_span_deg}


@dataclass(frozen=True)
class _View:
    """One stripe's 3-D view of a head (`head_view`): R (pan stage -> camera), the
    board's vertical in the pan stage's frame (`up`, y down), the projection centre
    (camera frame, mm), the row's eta = row_offset_px / fx, and the lens's k1, k2."""

    R: np.ndarray
    up: np.ndarray
    c_cam_mm: np.ndarray
    eta: float
    k1k2: tuple[float, float]

    @property
    def centre_mm(self) -> np.ndarray:
        """The projection centre in the pan stage's frame (mm)."""
        return self.R.T @ self.c_cam_mm

    def horizontal_ray(self, x_c: float) -> np.ndarray:
        """Unit (x, z) of the horizontal direction of the camera ray (x_c, eta, 1)."""
        d = self.R.T @ np.array([x_c, self.eta, 1.0])
        return d[[0, 2]] / np.hypot(d[0], d[2])

    def normalised(self, px, pz, phi):
        """(x, y, z_cam) where the vertical edges at (px, pz) of the stage's horizontal
        plane at its reference pan cross the sensor row at physical pan phi."""
        cphi, sphi = _rot(phi)
        X = px * cphi - pz * sphi
        Z = px * sphi + pz * cphi
        q = X[..., None] * self.R[:, 0] + Z[..., None] * self.R[:, 2] - self.c_cam_mm
        # the board's vertical turns with the board, as its points do: its lean in a
        # tilted pan stage's frame (tilt_over_pan) is fixed to the base, not the camera
        ux, uy, uz = self.up
        up = np.stack(
            np.broadcast_arrays(ux * cphi - uz * sphi, uy + 0 * cphi, ux * sphi + uz * cphi), -1
        )
        return head.edge_on_row(q, up @ self.R.T, self.eta, *self.k1k2)

    def project(self, lens: _Lens, x, y):
        """u (px) of normalised (x, y): radial distortion over x^2 + y^2."""
        return head.project_xy(x, y, lens.fx, lens.u0, lens.k1, lens.k2)


def head_view(spec_head: dict, lens: _Lens, c_x: float, c_z: float, tilt_deg: float) -> _View:
    """The 3-D view of a stripe logged at `tilt_deg` through a head (spec["head"]).

    pan_over_tilt: the camera raised by tilt + tilt_offset_deg (the reading's zero
    error) + pitch_deg, rolled by roll_deg; the pan axis and the board's edges
    vertical. tilt_over_pan: the pan stage itself tilted by tilt + tilt_offset_deg
    (the board's vertical leans in its frame), the camera on it pitched and rolled.
    row_offset_px: the row's v - cy (its rays leave the optical plane by eta)."""
    kind = spec_head["kind"]
    stage_deg = tilt_deg + float(spec_head.get("tilt_offset_deg", 0.0))
    pitch, roll = (float(spec_head.get(k, 0.0)) for k in ("pitch_deg", "roll_deg"))
    if kind == "pan_over_tilt":
        R = head.camera_rotation(np.radians(stage_deg + pitch), np.radians(roll))
        up = np.array([0.0, 1.0, 0.0])
    elif kind == "tilt_over_pan":
        R = head.camera_rotation(np.radians(pitch), np.radians(roll))
        t = np.radians(stage_deg)
        up = np.array([0.0, np.cos(t), -np.sin(t)])
    else:
        raise ValueError(f"simulation head.kind {kind!r}: one of {', '.join(head.HEADS)}")
    eta = float(spec_head.get("row_offset_px", 0.0)) / lens.fx
    return _View(R, up, np.array([c_x, 0.0, c_z]), eta, (lens.k1, lens.k2))


def head_tilts_deg(spec_head: dict, n_stripes: int) -> np.ndarray:
    """The logged tilt of each stripe: evenly over +-tilt_span_deg, to 0.001 deg."""
    span = float(spec_head.get("tilt_span_deg", 0.0))
    return np.round(np.linspace(-span, span, n_stripes), 3)


def _place_stripe(rig: _Rig, geo: dict, D: float, rng, view: _View | None = None):
    """(alignment px, p0, yaw rad, b): the stripe centre p0 on the line of sight of
    u_m + alignment at distance D from the pan axis, the board along b (with a head
    `view`: in the horizontal plane, along the azimuth of that line of sight)."""
    align_px = rng.normal(0, float(geo["alignment_sigma_px"]))
    x_c = float(rig.lens.unproject(rig.lens.u_m + align_px))
    d = np.array([x_c, 1.0]) / np.hypot(x_c, 1.0)
    cvec = np.array([rig.c_x, rig.c_z])
    if view is not None:
        d, cvec = view.horizontal_ray(x_c), view.centre_mm[[0, 2]]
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
    return align_px, p0, yaw, b


def _sweep_stripe(rig: _Rig, geo: dict, D: float, X: np.ndarray, rng, view=None):
    """One stripe's sweep: (sweep dict, truth fields, edges_u (captures, edges) for rendering).

    The pan range brings every edge seen in the reference capture to u_m, plus a margin.
    With a head `view` the edges are vertical lines seen through it in 3-D."""
    lens, c_x, c_z = rig.lens, rig.c_x, rig.c_z
    align_px, p0, yaw, b = _place_stripe(rig, geo, D, rng, view)
    px, pz = p0[0] + X * b[0], p0[1] + X * b[1]
    if view is None:
        xr, zr = world_to_camera(px, pz, 0.0, c_x, c_z)
        u_ref = np.where(zr > 0, lens.project(xr / np.where(zr > 0, zr, 1)), np.nan)
    else:
        xr, yr, zr = view.normalised(px, pz, 0.0)
        u_ref = np.where(zr > 0, view.project(lens, xr, yr), np.nan)
    seen = (u_ref > 0) & (u_ref < lens.pixels - 1)
    ang = np.arctan2(px[seen], pz[seen]) - np.arctan2(p0[0], p0[1])
    lo, hi = ang.min() - rig.margin_rad, ang.max() + rig.margin_rad
    n_lo = int(np.floor(np.degrees(lo) / (rig.step_deg * rig.stride)))
    n_hi = int(np.ceil(np.degrees(hi) / (rig.step_deg * rig.stride)))
    n_steps = np.concatenate([[0], np.arange(n_lo, n_hi + 1) * rig.stride])
    readings = (rig.reference_steps + n_steps) * rig.step_deg
    ref_reading = rig.reference_steps * rig.step_deg
    noise = rng.normal(0, float(rig.turntable["accuracy_deg"]), n_steps.size)
    phys_deg = (readings - ref_reading) + (
        rig.pan_error_deg(readings) - rig.pan_error_deg(ref_reading)
    )
    phys_deg = phys_deg + noise - noise[0]
    phi = np.radians(phys_deg)[:, None]

    if view is None:
        xc, zc = world_to_camera(px[None, :], pz[None, :], phi, c_x, c_z)
        ahead = zc > 1.0
        xn = np.where(ahead, xc / np.where(ahead, zc, 1.0), 0.0)
        xn = np.clip(xn, -lens.x_clip, lens.x_clip)  # far outside the field of view
        edges_u = lens.project(xn)
    else:
        xn, yn, zc = view.normalised(px[None, :], pz[None, :], phi)
        ahead = zc > 1.0
        xc = xn * zc  # the camera's x: its sign places an edge behind the camera
        xn = np.clip(np.where(ahead, xn, 0.0), -lens.x_clip, lens.x_clip)
        edges_u = view.project(lens, xn, np.where(ahead, yn, 0.0))
    edges_u = np.where(ahead, edges_u, np.where(xc > 0, 1e6, -1e6))
    edges_u = np.maximum.accumulate(edges_u, axis=1)  # keep order past the field edge
    sweep = {
        "u_true_px": np.where(ahead & (np.abs(xn) < lens.x_clip), edges_u, np.nan),
        "ahead": ahead,
        "reading_deg": readings,
        "phys_deg": phys_deg,
        "px_mm": px,
        "pz_mm": pz,
        "p0_mm": p0,
        "b": b,
    }
    truth = {
        "yaw_deg": float(np.degrees(yaw)),
        "alignment_px": float(align_px),
        "reference_reading_deg": float(ref_reading),
        "layout_mm": X.tolist(),
        "u_ref_px": [float(v) for v in edges_u[0][seen]],
    }
    return sweep, truth, edges_u


def _count_dtype(full_well_e: float):
    """Smallest integer type for collected electrons (signals stay below 4 x full well)."""
    return next(t for t in (np.uint16, np.uint32, np.int64) if 4 * full_well_e < np.iinfo(t).max)


def _expose_stripe(rig: _Rig, im: dict, sweep: dict, edges_u, reflectance, prnu, rng):
    """PNG samples (captures, pixels) of one stripe's sweep, rendered in blocks of rows.

    Gain per pixel: exposure x cos^n vignetting x illumination along the board x
    flicker per capture. Shot noise is drawn for every block, then read noise for
    every block: the same draws as one `render.expose` call on the whole sweep."""
    lens = rig.lens
    pixels = lens.pixels
    x_pix = lens.unproject(np.arange(pixels, dtype=float))
    vignetting = _vignetting(lens, im)
    phi = np.radians(sweep["phys_deg"])[:, None]
    n = phi.shape[0]
    g1, g2 = (
        rng.normal(0, float(im["illumination_slope"])),
        -abs(float(im["illumination_curvature"])),
    )
    scale = float(im["illumination_scale_mm"])
    flicker = 1 + rng.normal(0, float(im["flicker_pct"]) / 100, (n, 1))
    full_well, blur = float(im["full_well_e"]), float(im["blur_sigma_px"])
    block_rows = max(1, BLOCK_SAMPLES // pixels)
    blocks = [slice(r0, r0 + block_rows) for r0 in range(0, n, block_rows)]
    electrons = np.empty((n, pixels), _count_dtype(full_well))
    for sl in blocks:
        Xb = camera_ray_on_board(
            x_pix[None, :], phi[sl], rig.c_x, rig.c_z, sweep["p0_mm"], sweep["b"]
        )
        illum = 1 + g1 * (Xb / scale) + g2 * (Xb / scale) ** 2
        white = float(im["white_level"])
        gain = white * vignetting[None, :] * np.clip(illum, 0.2, 2.0) * flicker[sl]
        signal = render.render_stripe(edges_u[sl], reflectance, gain, blur, pixels)
        counts = render.photo_electrons(signal, rng, full_well, prnu)
        if counts.max(initial=0) > np.iinfo(electrons.dtype).max:
            raise ValueError(f"a simulated signal exceeds 4 x full well ({counts.max()} e-)")
        electrons[sl] = counts
    return _read_out_blocks(electrons, blocks, rng, im)


def _read_out_blocks(electrons, blocks, rng, im: dict):
    adc, png = int(im["adc_bits"]), int(im["png_bits"])
    out = np.empty(electrons.shape, np.uint8 if png == 8 else np.uint16)
    for sl in blocks:
        out[sl] = render.read_out(
            electrons[sl],
            rng,
            float(im["full_well_e"]),
            float(im["read_noise_e"]),
            adc,
            png,
            bias_e=float(im.get("dark_offset_e", 0.0)),
        )
    return out


def simulate_session(
    spec: dict, seeds: np.random.SeedSequence, progress=None, make_image: bool = True
) -> SimulatedSession:
    """Make one synthetic session from a lens/rig `spec` (`session_spec`: the config's
    simulation block merged with one catalog entry) and a seed sequence (session
    noise; the board and the camera's PRNU come from `spec["board"]["seed"]` and
    `spec["camera_seed"]`, a flat/dark and a mount prior from their own streams).

    `sweeps` holds, per stripe, the exact geometry behind the captures: `u_true_px`
    (captures, edges) where each edge projects (NaN behind the camera), `ahead`,
    `reading_deg`, `phys_deg` (physical pan relative to the reference capture),
    the board's world points `px_mm`, `pz_mm`, its origin `p0_mm` and direction `b`.
    With make_image=False no image (nor flat, nor dark) is made (`image` is None):
    the observation-level benchmarks (`linecal.obsim`) need only `sweeps`; the
    noise draws then differ from a rendered session of the same seed."""
    rng = np.random.default_rng(seeds)
    lens = _Lens.from_spec(spec)
    geo, tt, board, im = spec["geometry"], spec["turntable"], spec["board"], spec["imaging"]
    # the offset is stated in the head frame (z along u_m's line of sight, as the contract
    # has it); the rig is rendered in the camera frame
    c_x, c_z = headframe.head_to_camera(*(float(v) for v in geo["axis_offset_mm"]), lens.angle_m)

    distance_mm = float(geo["distance_mm"]) + rng.normal(0, float(geo["distance_sigma_mm"]))
    n_stripes = int(board["stripes"])
    stripe_pitch_mm = 2 * float(board["stripe_height_mm"])
    heights_mm = (np.arange(n_stripes) - (n_stripes - 1) / 2) * stripe_pitch_mm
    tilts_deg = np.degrees(np.arctan2(heights_mm, distance_mm))
    layouts, first_white = printed_board(
        board, lens.half_fov_rad, distance_mm, _board_design_distance_mm(spec)
    )
    tt_phase = rng.uniform(0, 2 * np.pi)
    reference_steps = rng.integers(-2000, 2000)
    margin_rad = np.radians(float(tt["margin_deg"])) + np.hypot(c_x, c_z) / distance_mm
    rig = _Rig(
        lens,
        c_x,
        c_z,
        float(tt["step_deg"]),
        int(tt["sweep_stride_steps"]),
        tt,
        tt_phase,
        reference_steps,
        margin_rad,
        **systematic_pan(spec, seeds, float(np.degrees(lens.half_fov_rad + margin_rad))),
    )
    prnu = camera_prnu(spec)

    spec_head = spec.get("head")
    if spec_head:  # the logged tilts of a head (revision 3), its 3-D view per stripe
        tilts_deg = head_tilts_deg(spec_head, n_stripes)
    rows_image, records, sweeps, truth_stripes = [], [], [], []
    for s in range(n_stripes):
        D = distance_mm / np.cos(np.radians(tilts_deg[s]))
        view = None
        if spec_head:
            view = head_view(spec_head, lens, c_x, c_z, float(tilts_deg[s]))
            if spec_head["kind"] == "pan_over_tilt":  # the board vertical, D horizontal
                D = distance_mm
            else:
                stage = tilts_deg[s] + float(spec_head.get("tilt_offset_deg", 0.0))
                D = distance_mm / np.cos(np.radians(stage))
        X = layouts[s]
        sweep, truth_stripe, edges_u = _sweep_stripe(rig, geo, D, X, rng, view)
        n = sweep["reading_deg"].size
        records.append((s + 1, sweep["reading_deg"], tilts_deg[s]))
        sweeps.append(sweep)
        truth_stripes.append(
            {"stripe": s + 1, "distance_mm": float(D), "tilt_deg": float(tilts_deg[s])}
            | truth_stripe
        )
        if not make_image:
            continue
        if progress is not None:
            progress(f"stripe {s + 1} of {n_stripes}: {n} captures")
        reflectance = np.where(
            (np.arange(X.size + 1) % 2) == first_white[s], 1.0, float(im["black_ratio"])
        )
        rows_image.append(_expose_stripe(rig, im, sweep, edges_u, reflectance, prnu, rng))

    image = _stack(rows_image) if make_image else None
    flat, dark = _flat_and_dark(spec, seeds, lens, prnu) if make_image else (None, None)
    turntable = _turntable(records)
    meta = _session_meta(spec, layouts[0] if board.get("same_layout") else None)
    truth = _session_truth(spec, lens, distance_mm, truth_stripes, tt_phase)
    if rig.systematic_deg:
        truth["turntable"]["systematic_legendre_deg"] = list(rig.systematic_deg)
        truth["turntable"]["systematic_half_span_deg"] = rig.systematic_half_deg
    if spec_head:
        _head_meta_and_truth(spec_head, meta, truth, lens.fx)
    return SimulatedSession(meta, image, turntable, truth, sweeps, flat, dark)


def _stack(parts: list[np.ndarray]) -> np.ndarray:
    """np.concatenate(parts) that frees each part once copied (peak: image + one part)."""
    out = np.empty((sum(p.shape[0] for p in parts), parts[0].shape[1]), parts[0].dtype)
    r0 = 0
    while parts:
        part = parts.pop(0)
        out[r0 : r0 + part.shape[0]] = part
        r0 += part.shape[0]
    return out


def _turntable(records) -> dict[str, np.ndarray]:
    stripe = np.concatenate([np.full(r.size, s) for s, r, _ in records])
    n = stripe.size
    return {
        "row": np.arange(n),
        "stripe": stripe,
        "pan_deg": np.concatenate([r for _, r, _ in records]),
        "reference": np.concatenate([(np.arange(r.size) == 0).astype(int) for _, r, _ in records]),
        "tilt_deg": np.concatenate([np.full(r.size, t) for _, r, t in records]),
    }


def _vignetting(lens: _Lens, im: dict) -> np.ndarray:
    """cos^n of each pixel's field angle (pixels,)."""
    x_pix = lens.unproject(np.arange(lens.pixels, dtype=float))
    return np.cos(np.arctan(x_pix)) ** float(im["vignetting_power"])


def _stream(seeds: np.random.SeedSequence, key: int) -> np.random.Generator:
    """A generator of its own stream below `seeds` (independent of the session's draws)."""
    return np.random.default_rng(
        np.random.SeedSequence(seeds.entropy, spawn_key=(*seeds.spawn_key, key))
    )


def _flat_and_dark(spec: dict, seeds, lens: _Lens, prnu):
    """flat.png and dark.png samples, or (None, None) without a `flat_field` block.

    Flat: `flat_rows` captures of a uniformly lit white target of `white_level`
    (full scale at the image centre) through the same lens (vignetting), with
    the camera's PRNU, lamp flicker per capture, shot and read noise and dark
    offset. Dark: `dark_rows` captures with the lens capped (read noise, offset)."""
    ff = spec.get("flat_field")
    if not ff or int(ff.get("flat_rows", 0)) <= 0:
        return None, None
    im = spec["imaging"]
    rng = _stream(seeds, FLAT_STREAM)

    def expose(signal):
        return render.expose(
            signal,
            rng,
            float(im["full_well_e"]),
            float(im["read_noise_e"]),
            int(im["adc_bits"]),
            int(im["png_bits"]),
            prnu=prnu,
            bias_e=float(im.get("dark_offset_e", 0.0)),
        )

    rows = int(ff["flat_rows"])
    flicker = 1 + rng.normal(0, float(im["flicker_pct"]) / 100, (rows, 1))
    white = float(ff.get("white_level", FLAT_WHITE_LEVEL))
    flat = expose(white * _vignetting(lens, im)[None, :] * flicker)
    dark_rows = int(ff.get("dark_rows", 0))
    dark = expose(np.zeros((dark_rows, lens.pixels))) if dark_rows > 0 else None
    return flat, dark


def _board_design_distance_mm(spec: dict) -> float:
    """The distance a `same_layout` board is printed for: the entry's farthest board
    distance plus four times its session-to-session spread."""
    geo, mount = spec["geometry"], spec.get("mount")
    far = max(mount["distances_mm"]) if mount else float(geo["distance_mm"])
    return far + 4 * float(geo["distance_sigma_mm"])


# session.yaml `captured` of the built-in sessions: sNN one week after s(NN-1)
CAPTURED_FIRST = "2026-01-05"
CAPTURED_EVERY_DAYS = 7


def captured_date(session_id: str) -> str:
    """The `captured` date (ISO, a string) of simulated session `sNN`: distinct per
    session, in session order, from the session number alone (deterministic)."""
    from datetime import date, timedelta

    index = int(str(session_id).lstrip("s"))
    day = date.fromisoformat(CAPTURED_FIRST) + timedelta(days=CAPTURED_EVERY_DAYS * (index - 1))
    return day.isoformat()


def _session_meta(spec: dict, layout_mm) -> dict:
    """session.yaml of a simulated session (format 1; `mount` and `board.layout_mm`
    only where the spec has them)."""
    sensor, lens, geo = spec["sensor"], spec["lens"], spec["geometry"]
    tt, board = spec["turntable"], spec["board"]
    meta = {
        "format": 1,
        "lens": str(spec["lens_label"]),
        "session": str(spec["session_id"]),
        "nominal_focal_length_mm": float(lens["nominal_focal_length_mm"]),
        "sensor": {
            "pixels": int(sensor["pixels"]),
            "pixel_pitch_um": float(sensor["pixel_pitch_um"]),
            **(
                {"image_center_px": float(sensor["image_center_px"])}
                if "image_center_px" in sensor
                else {}
            ),
        },
        "turntable": {"step_deg": float(tt["step_deg"]), "accuracy_deg": float(tt["accuracy_deg"])},
        "board": {
            "stripe_height_mm": float(board["stripe_height_mm"]),
            "segment_lengths_mm": [float(v) for v in board["segment_lengths_mm"]],
            "distance_mm": float(geo["distance_mm"]),
        },
        "source": "synthetic",
        "captured": captured_date(spec["session_id"]),
        "notes": "made by linecal's simulator (scripts/simulate_session.py); truth in truth.yaml",
    }
    if (kind := stated_head(spec)) is not None:  # revision 3: the head it is rendered with
        meta["turntable"]["head"] = kind
    if layout_mm is not None:
        meta["board"]["layout_mm"] = [float(v) for v in layout_mm]
    mount = spec.get("mount")
    if mount:
        meta["mount"] = {"id": mount["id"]}
        if "prior_error_mm" in mount:
            true = [float(v) for v in geo["axis_offset_mm"]]
            meta["mount"]["axis_offset_mm"] = [
                round(t + e, 2) for t, e in zip(true, mount["prior_error_mm"], strict=True)
            ]
            meta["mount"]["axis_offset_sigma_mm"] = mount["prior_sigma_mm"]
    meta["extra"] = {"simulator": {"sweep_stride_steps": int(tt["sweep_stride_steps"])}}
    if "camera" in spec:
        meta["extra"]["simulator"]["camera"] = spec["camera"]
    return meta


def stated_head(spec: dict) -> str | None:
    """session.yaml's `turntable.head` (revision 3) of a session of `spec`: the head it is
    rendered with, DEFAULT_HEAD without a `head` block; None with `state_head: false`."""
    spec_head = spec.get("head")
    if not spec_head:
        return DEFAULT_HEAD
    return spec_head["kind"] if spec_head.get("state_head", True) else None


def _head_meta_and_truth(spec_head: dict, meta: dict, truth: dict, fx: float) -> None:
    """A head's keys beside `turntable.head` (`stated_head`): `sensor.row_offset_px` with
    `state_row_offset`; truth.yaml's `head` block."""
    if spec_head.get("state_row_offset", False):
        meta["sensor"]["row_offset_px"] = float(spec_head.get("row_offset_px", 0.0))
    keys = ("tilt_span_deg", "tilt_offset_deg", "pitch_deg", "roll_deg", "row_offset_px")
    truth["head"] = {"kind": spec_head["kind"]} | {k: float(spec_head.get(k, 0.0)) for k in keys}
    # what the fit can see of the tilt: the reading's zero and the pitch act alike, and a
    # row below the principal point (row_offset_px > 0, v down) looks lower by atan(eta)
    eta = float(spec_head.get("row_offset_px", 0.0)) / fx
    truth["head"]["elevation_offset_deg"] = float(
        spec_head.get("tilt_offset_deg", 0.0)
        + spec_head.get("pitch_deg", 0.0)
        - np.degrees(np.arctan(eta))
    )


def _session_truth(spec: dict, lens: _Lens, distance_mm, stripes, tt_phase) -> dict:
    """truth.yaml: every parameter the session was made with."""
    tt, im = spec["turntable"], spec["imaging"]
    truth = {
        "format": 1,
        "lensmodel": "LENSMODEL_OPENCV4",
        "intrinsics": {"fx_px": lens.fx, "u0_px": lens.u0, "k1": lens.k1, "k2": lens.k2},
        "tan_theta0": lens.x_m,
        "image_center_px": lens.u_m,
        "geometry": {
            "distance_mm": distance_mm,
            "axis_offset_mm": [float(v) for v in spec["geometry"]["axis_offset_mm"]],
            "stripes": stripes,
        },
        "turntable": {
            "step_deg": float(tt["step_deg"]),
            "sweep_stride_steps": int(tt["sweep_stride_steps"]),
            "accuracy_deg": float(tt["accuracy_deg"]),
            "periodic_amplitude_deg": float(tt["periodic_amplitude_deg"]),
            "periodic_period_deg": float(tt["periodic_period_deg"]),
            "periodic_phase_rad": float(tt_phase),
        },
        "imaging": {k: im[k] for k in im},
    }
    if "camera" in spec:
        truth["camera"] = {"name": spec["camera"], "camera_seed": spec["camera_seed"]}
    mount = spec.get("mount")
    if mount:
        truth["mount"] = {
            "id": mount["id"],
            "sessions_per_mount": mount["sessions_per_mount"],
            "distances_mm": mount["distances_mm"],
            "distance_mm": float(spec["geometry"]["distance_mm"]),
            "axis_offset_mm": truth["geometry"]["axis_offset_mm"],
        }
    if spec.get("flat_field"):
        ff = spec["flat_field"]
        truth["flat_field"] = {
            "flat_rows": int(ff["flat_rows"]),
            "dark_rows": int(ff.get("dark_rows", 0)),
            "white_level": float(ff.get("white_level", FLAT_WHITE_LEVEL)),
        }
    return truth


def _name_key(name: str) -> int:
    return int.from_bytes(name.encode(), "little") % (2**63)


def _camera(simulation: dict, entry: dict):
    """(sensor, camera name or None, camera seed) of a catalog entry: the default
    sensor is the camera of `camera_seed`; a `sensor` override is the camera it
    names (default "<pixels>px-<pitch>um"), seeded by (camera_seed, name)."""
    override = entry.get("sensor")
    if override is None:
        return dict(simulation["sensor"]), None, simulation["camera_seed"]
    sensor = {
        "pixels": int(override["pixels"]),
        "pixel_pitch_um": float(override["pixel_pitch_um"]),
    }
    name = str(override.get("camera") or f"{sensor['pixels']}px-{sensor['pixel_pitch_um']:g}um")
    return sensor, name, [int(simulation["camera_seed"]), _name_key(name)]


def _mount(simulation: dict, lens_key: str, mount: dict, index: int) -> dict:
    """Which mount session `index` belongs to, its board distance and its prior error.

    Sessions 1..n are mount 1, n+1..2n mount 2, ... (n = `sessions_per_mount`, default one
    per distance); within a mount the distance cycles through `distances_mm`.
    The prior error (hand measurement minus truth) is drawn once per mount."""
    distances = [float(d) for d in mount["distances_mm"]]
    per_mount = int(mount.get("sessions_per_mount", len(distances)))
    number = (index - 1) // per_mount + 1
    out = {
        "id": f"{lens_key}-m{number:02d}",
        "number": number,
        "sessions_per_mount": per_mount,
        "distances_mm": distances,
        "distance_mm": distances[((index - 1) % per_mount) % len(distances)],
    }
    sigma = mount.get("prior_sigma_mm")
    if sigma is not None:
        sigma_xz = np.broadcast_to(np.asarray(sigma, dtype=float), (2,))
        seq = [int(simulation["seed"]), _name_key(lens_key), number]
        prng = np.random.default_rng(np.random.SeedSequence(seq, spawn_key=(PRIOR_STREAM,)))
        out["prior_error_mm"] = [float(v) for v in prng.normal(0.0, 1.0, 2) * sigma_xz]
        out["prior_sigma_mm"] = sigma if np.isscalar(sigma) else [float(v) for v in sigma]
    return out


def mount_id(simulation: dict, lens_key: str, index: int) -> str | None:
    """The `mount.id` synthetic session `index` of catalog entry `lens_key` carries (or None)."""
    mount = simulation["catalog"][lens_key].get("mount")
    return _mount(simulation, lens_key, mount, index)["id"] if mount else None


def _flat_field_block(simulation: dict, entry: dict) -> dict:
    """A catalog entry's flat_field over the common simulation.flat_field."""
    return {**simulation.get("flat_field", {}), **entry.get("flat_field", {})}


def flat_files(simulation: dict, lens_key: str) -> tuple[str, ...]:
    """The optional files ("flat.png", "dark.png") the sessions of `lens_key` get (for
    a rule's outputs): flat.png with flat_rows > 0, dark.png also with dark_rows > 0."""
    block = _flat_field_block(simulation, simulation["catalog"][lens_key])
    if int(block.get("flat_rows", 0)) <= 0:
        return ()
    return ("flat.png", "dark.png") if int(block.get("dark_rows", 0)) > 0 else ("flat.png",)


# Peak memory of one simulate job: a base plus 3 bytes per PNG byte of the captures,
# rounded up for safety over the sizes measured (docs/benchmarks/history.md).
SIMULATE_BASE_MB = 300
SIMULATE_BYTES_PER_PNG_BYTE = 3
SIMULATE_MIN_MB = 1000


def expected_captures(simulation: dict, lens_key: str) -> int:
    """About how many captures a session of `lens_key` has: per stripe, the field of
    view plus the sweep margins in pan steps of `step_deg * sweep_stride_steps`."""
    spec, _ = session_spec(simulation, lens_key, 1)
    tt = spec["turntable"]
    sweep_deg = 2 * np.degrees(_Lens.from_spec(spec).half_fov_rad) + 2 * float(tt["margin_deg"])
    per_stripe = sweep_deg / (float(tt["step_deg"]) * int(tt["sweep_stride_steps"]))
    return int(np.ceil(per_stripe)) * int(spec["board"]["stripes"])


def memory_mb(simulation: dict, lens_key: str) -> int:
    """Memory to reserve for simulating one session of `lens_key` (a rule's mem_mb)."""
    spec, _ = session_spec(simulation, lens_key, 1)
    png_bytes = 1 if int(spec["imaging"]["png_bits"]) == 8 else 2
    samples = expected_captures(simulation, lens_key) * int(spec["sensor"]["pixels"])
    estimate = SIMULATE_BASE_MB + SIMULATE_BYTES_PER_PNG_BYTE * samples * png_bytes / 1e6
    return max(SIMULATE_MIN_MB, int(np.ceil(estimate / 100) * 100))


def lenses_with_files(simulation: dict, files: tuple[str, ...]) -> list[str]:
    """The keys of `simulation.lenses` whose sessions get exactly the optional `files`
    (`flat_files`): the lenses one simulate rule, declaring those outputs, makes."""
    return [k for k in simulation["lenses"] if flat_files(simulation, k) == tuple(files)]


def session_spec(
    simulation: dict, lens_key: str, index: int
) -> tuple[dict, np.random.SeedSequence]:
    """The spec of synthetic session `index` (1-based) of catalog lens `lens_key`.

    `simulation` is the validated `simulation` block of the workflow config. A
    catalog entry's `geometry`, `turntable`, `imaging`, `board` and `flat_field`
    dicts override the common blocks; its `sensor` replaces the default camera;
    its `mount` sets the board distance and projection centre of each session.
    Seeds depend on (seed, lens key, index) only, so adding a lens or a session
    never changes the others.
    """
    try:
        lens = simulation["catalog"][lens_key]
    except KeyError:
        raise KeyError(f"lens {lens_key!r} is not in simulation.catalog") from None
    sensor, camera, camera_seed = _camera(simulation, lens)
    spec = {
        "lens_label": lens["label"],
        "session_id": f"s{index:02d}",
        "sensor": sensor,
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
        "board": {**simulation["board"], **lens.get("board", {})},
        "imaging": {**simulation["imaging"], **lens.get("imaging", {})},
        "camera_seed": camera_seed,
    }
    if camera is not None:
        spec["camera"] = camera
    if lens.get("head"):  # revision 3: a turntable head (`head_view`)
        spec["head"] = dict(lens["head"])
    if lens.get("mount"):
        spec["mount"] = _mount(simulation, lens_key, lens["mount"], index)
        spec["geometry"]["distance_mm"] = spec["mount"]["distance_mm"]
        if "axis_offset_mm" in lens["mount"]:
            spec["geometry"]["axis_offset_mm"] = [float(v) for v in lens["mount"]["axis_offset_mm"]]
    flat_field = _flat_field_block(simulation, lens)
    if flat_files(simulation, lens_key):
        spec["flat_field"] = flat_field
    elif int(flat_field.get("dark_rows", 0)) > 0:
        raise ValueError(
            f"simulation flat_field of {lens_key!r}: dark_rows needs flat_rows > 0 "
            "(a dark capture is only used with a flat)"
        )
    key = int.from_bytes(lens_key.encode(), "little") % (2**63)
    return spec, np.random.SeedSequence([int(simulation["seed"]), key, index])
