"""Edge extraction, tracking and crossings of the board's stripes.

Images are PNG samples (uint8/uint16, made linear by `linecal.render.to_linear`'s
scale) or float in units of full scale; row r of an image is one line capture.

    det = detect_edges(image, settings)        # per capture: pixel-level and sub-pixel edges
    edge = track_stripe(...)                   # detections -> edge tracks through one sweep
    cross = locate_crossings(...)              # pan at which each track crosses u_m, sigma
    edges, observations = extract_session(...) # all of the above for a session

Detection: a Gaussian-derivative filter along the row; candidates are local
extrema of |gradient| above a threshold from the row's robust noise, a fraction
of its strongest gradient and a minimum step contrast. `u_pixel_px` (the
paper's variant) is the integer pixel of the extremum. `u_px` (linecal's) comes
from a Levenberg-Marquardt fit of each candidate's window of raw samples with
I(u) = (1 + c1 (u - j)) (b0 + h S(u - e; s)), S the blurred, pixel-integrated
unit step of the renderer (`linecal.render.pixel_step`); `u_sigma_px` is its
1-sigma. Detection and tracking are compiled (`linecal._edge_kernels`, numba,
cached per machine) and stream the image one row at a time: the only float copy
is one row, whatever the session's size. A flat field (`linecal.flatfield.FlatField`,
`extract_session(..., flat_field=...)`) corrects each row there too, once it is
linear; saturation is judged on the raw samples.

Pan sign (docs/session-format.md): a positive pan moves a fixed edge
toward smaller u; theta_i is the pan at which edge i crosses u_m, minus the pan
of the stripe's reference capture.
"""

from __future__ import annotations

import heapq
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from linecal.errors import LinecalError
from linecal.render import to_linear

# Fit status of a detection (detect_edges()["status"]).
FIT_OK = 0
FIT_NONFINITE = 1  # fit diverged
FIT_MOVED = 2  # |e - j| > max_shift_px
FIT_WIDTH = 3  # s above width_max_px
FIT_CONTRAST = 4  # |h| below min_contrast, or sign(h) != polarity
FIT_RESIDUAL = 5  # rms / |h| above max_rel_rms
FIT_CROWDED = 6  # a neighbouring edge leaves too few samples on one side
FIT_CLIPPED = 7  # window holds samples at full scale
FIT_STATUS = ("ok", "nonfinite", "moved", "width", "contrast", "residual", "crowded", "clipped")

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
BACKWARD_PX = 1.0  # a link running against the sweep's motion by more is cut (`_check_links`)
_CROSSING_DEGREE = 2  # of the local fit in tau (`locate_crossings`)
_WIDTH_FLOOR_PX = 0.01


@dataclass(frozen=True)
class EdgeSettings:
    """Knobs of extraction; the defaults suit the simulator and the paper's rig."""

    gradient_sigma_px: float = 1.0  # Gaussian-derivative filter along rows
    noise_factor: float = 6.0  # threshold: x robust (MAD) gradient noise of the row
    strongest_fraction: float = 0.1  # threshold: x the row's strongest |gradient|
    min_contrast: float = 0.02  # minimum step height, full scale
    window_half_px: int = 8  # fit window: j - w .. j + w
    neighbour_margin_px: float = 2.5  # window samples kept this far from a neighbour's peak
    width_guess_px: float = 1.0  # initial blur s of the fit
    width_max_px: float = 5.0  # fits with wider s are rejected
    max_shift_px: float = 1.5  # fits with |e - j| larger are rejected
    max_rel_rms: float = 0.1  # fits with rms / |h| larger are rejected
    max_iterations: int = 30
    block_pixels: int = 1 << 21  # rows x pixels made float at a time where a block is, 16 MB
    saturation_level: float = 0.99  # samples at or above this are "at full scale"
    saturated_fraction: float = 0.5  # a stripe with more such samples is saturated
    min_reference_edges: int = 4
    gate_fraction: float = 0.4  # tracking gate, x local edge spacing
    gate_max_px: float = 10.0
    motion_terms: int = 5  # terms of the sweep's motion model h(a) (`track_stripe`)
    motion_accept_fraction: float = 0.5  # links this close (x gate) teach the model
    motion_prior_moves: float = 10.0  # the nominal pinhole's weight, in typical moves
    link_tolerance_fraction: float = 0.3  # a link whose azimuth jumps more (x spacing) is cut
    max_missed: int = 3  # captures a track may miss before it ends
    min_track_obs: int = 3  # shorter tracks (not in the reference) are dropped
    crossing_side_captures: int = 3  # captures each side of u_m in the crossing fit, at least
    crossing_half_window_px: float = 4.0  # ... or all within this of u_m where there are more

    @classmethod
    def from_mapping(cls, values: Mapping | None) -> EdgeSettings:
        """Settings from a config mapping; unknown keys raise ValueError."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown edge settings: {', '.join(unknown)}")
        return cls(**values)


# --------------------------------------------------------------------------- detection


def detect_edges(
    image, settings: EdgeSettings | None = None, flat_field=None
) -> dict[str, np.ndarray]:
    """Edges of every row of `image` (R, P): PNG samples (uint8/uint16) or float in
    units of full scale; flat_field (a linecal.flatfield.FlatField, or None) corrects
    each row once it is linear (`extract_session`).

    Returns columns over all candidates: row, u_px (sub-pixel fit), u_pixel_px
    (gradient extremum), polarity (+1 dark->bright with increasing u), contrast
    (fitted h), width_px (fitted s), fit_rms, u_sigma_px (the fit's formal 1-sigma
    of u_px, sqrt([A^-1]_ee) x fit_rms; with shot noise, larger on white than on
    black, it understates the scatter ~1.4x: `extract_session` uses it only as a
    relative weight), status (FIT_*; only FIT_OK rows have a valid u_px; FIT_CROWDED
    and FIT_CLIPPED candidates are judged by their window and not fitted: u_px is their
    pixel, contrast, width_px, fit_rms and u_sigma_px NaN).
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError("image must be (rows, pixels)")
    st = settings or EdgeSettings()
    return _detect_rows(img, np.arange(img.shape[0]), st, _flat_arrays(flat_field, img))[0]


def _detect_rows(img, rows, st: EdgeSettings, flat):
    """`detect_edges` on rows `rows` of img, one row at a time (no float copy of the
    image), and the number of raw samples at or above saturation_level.

    Per row: linear samples, the flat-field correction (x - dark) x gain where
    `flat` (`_flat_arrays`) is not empty, a Gaussian-derivative filter (scipy's
    gaussian_filter1d weights, mode "nearest"), the threshold, the local extrema of
    |gradient| and, per candidate, the Levenberg-Marquardt fit of its window
    (`linecal._edge_kernels`).
    """
    from linecal import _edge_kernels as kernels

    w = int(st.window_half_px)
    sigma_total = np.sqrt(st.gradient_sigma_px**2 + st.width_guess_px**2 + 1.0 / 12.0)
    params = np.array(
        [
            st.noise_factor,
            st.strongest_fraction,
            st.min_contrast * _INV_SQRT_2PI / sigma_total,
            st.neighbour_margin_px,
            st.width_guess_px,
            st.saturation_level,
            st.min_contrast,
            st.width_max_px,
            st.max_shift_px,
            st.max_rel_rms,
            st.gradient_sigma_px,
        ]
    )
    iparams = np.array([w, int(st.max_iterations)], dtype=np.int64)
    coef = _gradient_weights(st.gradient_sigma_px)
    if img.dtype.kind in "ui":
        lut = to_linear(np.arange(np.iinfo(img.dtype).max + 1, dtype=img.dtype))
    else:
        lut = np.zeros(1)  # unused: float samples are already full scale
    out_int, out_float, n_out, n_saturated = kernels.detect_rows(
        np.ascontiguousarray(img),  # no copy of a decoded image
        np.ascontiguousarray(rows, dtype=np.int64),
        lut,
        coef,
        params,
        iparams,
        np.empty((max(64, rows.size * 32), 4), dtype=np.int64),
        np.empty((max(64, rows.size * 32), 6)),
        *flat,
    )
    oi, of = out_int[:n_out].T, out_float[:n_out].T  # column views, no copies
    det = {
        "row": oi[0],
        "u_px": of[0],
        "u_pixel_px": oi[1].astype(float),
        "polarity": oi[2],
        "contrast": of[1],
        "width_px": of[2],
        "fit_rms": of[3],
        "u_sigma_px": of[4],
        "status": oi[3],
    }
    return det, int(n_saturated)


def _flat_arrays(flat_field, img):
    """(gain, dark) float64 (P,) of a linecal.flatfield.FlatField for the kernels (both
    empty without one); a flat field of another width is refused."""
    if flat_field is None:
        return np.zeros(0), np.zeros(0)
    if flat_field.pixels != img.shape[1]:
        where = flat_field.files[0] if flat_field.files else None
        raise LinecalError(
            where,
            f"a flat field of {flat_field.pixels} px for captures of {img.shape[1]} px",
            "capture the flat with the camera of the captures, at full sensor width",
        )
    return (
        np.ascontiguousarray(flat_field.gain, dtype=float),
        np.ascontiguousarray(flat_field.dark, dtype=float),  # zeros without dark.png
    )


def _linear_block(img, rows, flat_field=None):
    """Rows `rows` of img as C-contiguous float, full scale (PNG samples made linear),
    flat-field corrected where flat_field is given."""
    if img.dtype.kind in "ui":
        block = to_linear(_take_rows(img, rows))
    else:
        block = np.ascontiguousarray(_take_rows(img, rows), dtype=float)
    return block if flat_field is None else flat_field.correct(block)


def _take_rows(img, rows):
    """img[rows], a view when the rows are consecutive."""
    if rows.size and rows[-1] - rows[0] == rows.size - 1 and np.all(np.diff(rows) == 1):
        return img[rows[0] : rows[-1] + 1]
    return img[rows]


def _gradient_weights(sigma_px: float) -> np.ndarray:
    """Correlation weights c_k (k = -r..r, r = int(4 sigma + 0.5)) of scipy's
    gaussian_filter1d(order=1, sigma_px): c_k = k / sigma^2 x g_k, g the Gaussian
    normalised to unit sum over -r..r (numpy only: no scipy import for the edge stage)."""
    r = int(4.0 * sigma_px + 0.5)
    k = np.arange(-r, r + 1, dtype=float)
    g = np.exp(-0.5 * (k / sigma_px) ** 2)
    return k / sigma_px**2 * (g / g.sum())


# --------------------------------------------------------------------------- tracking


def track_stripe(
    capture,
    u_px,
    polarity,
    pan_deg,
    reference: int,
    u_m_px: float,
    fx_guess_px: float,
    settings: EdgeSettings | None = None,
    with_links: bool = False,
):
    """Assign detections of one stripe's sweep to edge tracks.

    capture (D,): index into pan_deg (C,) of each detection's capture; reference:
    index of the reference capture. Every edge of a sweep moves alike: with
    a(u) = atan((u - u_m) / fx_guess), h(a(u)) + pan is one edge's constant (its
    azimuth), h a polynomial of motion_terms terms learned from the sweep's own
    links (`linecal._edge_kernels.track_sweep`). Tracks start at the reference's
    edges and are followed outward in both pan directions: each track's next
    position is predicted from its last by that model (never from a velocity over
    two captures at nearly one pan), and the nearest same-polarity detection within
    a gate (gate_fraction x the spacing to the nearest other prediction, at most
    gate_max_px) continues it; unmatched detections start new tracks.

    Then every link is checked (`_check_links`): where a track's azimuth jumps by
    more than link_tolerance_fraction of the spacing between neighbouring edges (or
    half the local spacing), or it runs against the sweep's motion, it is cut there
    (it continued on another edge); fragments of one edge are joined (`_joins`).
    Returns edge (D,) (-1: not tracked), ordered along the board
    (increasing u within any capture), and per edge polarity and in_reference; with
    with_links, also per edge its link token ("ok", "cut", "merged", "cut+merged").
    """
    st = settings or EdgeSettings()
    capture = np.asarray(capture, dtype=np.int64)
    u_px = np.asarray(u_px, dtype=float)
    polarity = np.asarray(polarity, dtype=np.int64)
    pan_deg = np.asarray(pan_deg, dtype=float)
    n_cap = pan_deg.size
    by_pan = np.argsort(pan_deg, kind="stable")
    rank = np.empty(n_cap, dtype=np.int64)
    rank[by_pan] = np.arange(n_cap)
    pos = rank[capture]
    det_order = _by_capture_then_u(capture, pos, u_px, by_pan)
    starts = np.searchsorted(pos[det_order], np.arange(n_cap + 1))
    pan_sorted = pan_deg[by_pan]
    k_ref = int(rank[reference])
    steps = np.abs(np.diff(pan_sorted))
    steps = steps[steps > 0]
    typical_move = np.radians(np.median(steps)) if steps.size else 1e-3

    from linecal import _edge_kernels as kernels

    track_sorted, _, _, coef = kernels.track_sweep(
        np.ascontiguousarray(u_px[det_order]),
        np.ascontiguousarray(polarity[det_order]),
        starts,
        pan_sorted,
        k_ref,
        float(u_m_px),
        float(fx_guess_px),
        np.array(
            [
                st.gate_fraction,
                st.gate_max_px,
                st.motion_accept_fraction,
                st.motion_prior_moves * typical_move**2,
            ]
        ),
        np.array([int(st.motion_terms), int(st.max_missed)], dtype=np.int64),
    )
    track = np.empty(u_px.size, dtype=np.int64)
    track[det_order] = track_sorted
    azimuth = np.radians(pan_deg[capture]) + _motion_model(coef, u_px, u_m_px, fx_guess_px)
    track, link = _check_links(track, pos, azimuth, polarity, k_ref, st, u_px)
    n_tracks = link.size
    in_ref = np.zeros(n_tracks, dtype=bool)
    in_ref[track[(track >= 0) & (pos == k_ref)]] = True
    track_pol = np.zeros(n_tracks, dtype=np.int64)
    track_pol[track[track >= 0]] = polarity[track >= 0]
    counts = np.bincount(track[track >= 0], minlength=n_tracks)
    keep = in_ref | (counts >= st.min_track_obs)
    track[(track >= 0) & ~keep[np.maximum(track, 0)]] = -1
    new_id = _board_order(
        track, pos, det_order, u_px, pan_sorted[pos] - pan_sorted[k_ref], keep, u_m_px, fx_guess_px
    )
    edge = np.where(track >= 0, new_id[np.maximum(track, 0)], -1)
    kept = np.flatnonzero(keep)
    n_edges = kept.size
    edge_pol = np.zeros(n_edges, dtype=np.int64)
    edge_in_ref = np.zeros(n_edges, dtype=bool)
    edge_link = np.empty(n_edges, dtype=object)
    edge_pol[new_id[kept]] = track_pol[kept]
    edge_in_ref[new_id[kept]] = in_ref[kept]
    edge_link[new_id[kept]] = link[kept]
    if with_links:
        return edge, edge_pol, edge_in_ref, edge_link.astype(str)
    return edge, edge_pol, edge_in_ref


def _motion_model(coef, u_px, u_m_px: float, fx_guess_px: float) -> np.ndarray:
    """h(a(u)), rad: the sweep's motion model of `track_stripe` (a polynomial in
    a = atan((u - u_m) / fx_guess) without a constant term)."""
    a = np.arctan((np.asarray(u_px, dtype=float) - u_m_px) / fx_guess_px)
    return a * np.polynomial.polynomial.polyval(a, np.asarray(coef, dtype=float))


def _check_links(track, pos, azimuth, polarity, k_ref: int, st: EdgeSettings, u_px):
    """Tracks that are one physical edge each: (track, link).

    azimuth (D,), rad: pan + h(a(u)) of each detection, constant along one edge
    up to noise and model error. The spacing between neighbouring edges is the
    median azimuth step between adjacent detections of the reference capture; a
    link (consecutive detections of a track, by pan) whose azimuth steps by more
    than link_tolerance_fraction of it, or than half the spacing to the nearest
    other detection of either capture, or that runs against the sweep's motion by
    more than BACKWARD_PX, is cut (the track continued on another edge:
    both pieces are kept, as tracks of their own). Then fragments of one edge,
    tracks of min_track_obs detections or more, of one polarity, whose median
    azimuths agree within that tolerance, whose pan ranges do not overlap and whose
    facing ends continue one another (`_joins`), are joined. link per new track: "ok", "cut" (a
    piece of a cut track), "merged" or "cut+merged".
    """
    track = track.copy()
    ok = np.flatnonzero(track >= 0)
    if ok.size == 0:
        return track, np.zeros(0, dtype=object)
    ref = ok[pos[ok] == k_ref]
    ref_az = np.sort(azimuth[ref])
    gaps = np.diff(ref_az)
    gaps = gaps[gaps > 0]
    if gaps.size:
        spacing = float(np.median(gaps))
    else:  # no two reference edges: the tracks' own spread between neighbours
        spacing = float(np.median(np.diff(np.sort(azimuth[ok])))) * 10.0 or 1e-2
    tol = st.link_tolerance_fraction * spacing

    # cut: consecutive detections of one track (by pan) whose azimuth jumps
    o = ok[np.lexsort((pos[ok], track[ok]))]
    same = track[o][1:] == track[o][:-1]
    # a link steps by noise; onto another edge it steps by a neighbour's spacing or more:
    # cut beyond tol, or half the local spacing at either end where that is less (at the
    # line's ends the tracker's gate has no neighbouring prediction to shrink it)
    near = _neighbour_gap(pos[o], azimuth[o])  # o's order is kept below: reused there
    limit = np.minimum(tol, 0.5 * np.minimum(near[1:], near[:-1]))
    jump = same & (np.abs(np.diff(azimuth[o])) > limit)
    # every edge of a sweep moves one way along the line as the pan grows (the sweep's
    # own majority): a link that runs back by more than BACKWARD_PX is on another edge
    u = np.asarray(u_px, dtype=float)[o]
    du = np.diff(u)
    moving = same & (np.diff(pos[o]) > 0)
    if moving.any():
        way = np.sign(np.median(du[moving]))
        jump |= moving & (way * du < -BACKWARD_PX)
    piece = np.cumsum(np.r_[True, ~same | jump])  # 1.. per piece of a track
    was_cut = np.zeros(piece[-1] + 1, dtype=bool)
    cut_tracks = np.unique(track[o][1:][jump])
    was_cut[np.unique(piece[np.isin(track[o], cut_tracks)])] = True
    track[o] = piece

    # merge: fragments of one edge, by polarity and median azimuth
    n_piece = piece[-1] + 1
    med = np.full(n_piece, np.nan)
    order = np.lexsort((azimuth[o], piece))
    bounds = np.searchsorted(piece[order], np.arange(n_piece + 1))
    az_sorted = azimuth[o][order]  # by piece, then azimuth
    for t in range(1, n_piece):
        med[t] = az_sorted[bounds[t] : bounds[t + 1]][(bounds[t + 1] - bounds[t]) // 2]
    pol = np.zeros(n_piece, dtype=np.int64)
    pol[piece] = polarity[o]
    first = np.searchsorted(piece, np.arange(n_piece))  # o is by piece, then pan
    last = np.searchsorted(piece, np.arange(n_piece), side="right") - 1
    lo, hi = pos[o][first], pos[o][last]
    az_lo, az_hi = azimuth[o][first], azimuth[o][last]
    # each detection's local spacing, as the model sees it there: the azimuth gap to
    # its nearest neighbour in its own capture (where the model errs, at a wide lens's
    # border, it errs alike for both)
    # no join at an end within two fit windows of the line's ends, where edges enter and
    # leave and a wide lens's azimuth model is least sure
    local = near.copy()
    margin = 2 * st.window_half_px
    local[(u < u.min() + margin) | (u > u.max() - margin)] = 0.0
    gap_lo = st.gate_fraction * local[first]
    gap_hi = st.gate_fraction * local[last]
    group = np.arange(n_piece)
    members: dict[int, list[int]] = {}
    merged = np.zeros(n_piece, dtype=bool)
    by_az = np.lexsort((med[1:], pol[1:])) + 1
    head = by_az[0]
    members[head] = [head]
    n_obs = last - first + 1
    ends = (lo, hi, az_lo, az_hi, gap_lo, gap_hi)
    for t in by_az[1:]:
        # a piece of fewer than min_track_obs detections is no fragment worth trusting
        long_enough = n_obs[t] >= st.min_track_obs and n_obs[head] >= st.min_track_obs
        if long_enough and _joins(t, members[head], pol, med, ends, tol):
            group[t] = head
            members[head].append(t)
            merged[head] = merged[t] = True
        else:
            head = t
            members[head] = [head]
    new = group[piece]
    ids, compact = np.unique(new, return_inverse=True)
    track[o] = compact
    cut_new = np.zeros(ids.size, dtype=bool)
    np.logical_or.at(cut_new, compact, was_cut[piece])
    merged_new = merged[ids]
    link = np.where(cut_new & merged_new, "cut+merged", np.where(cut_new, "cut", "ok"))
    link = np.where(~cut_new & merged_new, "merged", link).astype(object)
    return track, link


def _joins(t, group, pol, med, ends, tol) -> bool:
    """Whether piece t continues the pieces `group` (`_check_links`' fragments of one
    edge): its polarity, its median azimuth within tol of the group's first, its pan
    range (capture ranks lo..hi) apart from every member's (two edges each detected
    now and then interleave; one edge lost and found again does not), and its azimuth
    at the end facing the nearest member within tol, and within gate_fraction of the
    local spacing at both facing ends (gap_lo, gap_hi; 0 within two fit windows of the
    line's ends), of that member's."""
    lo, hi, az_lo, az_hi, gap_lo, gap_hi = ends
    head = group[0]
    if pol[t] != pol[head] or abs(med[t] - med[head]) > tol:
        return False
    if any(not (hi[m] < lo[t] or hi[t] < lo[m]) for m in group):
        return False
    _, step, local = min(
        (lo[t] - hi[m], abs(az_lo[t] - az_hi[m]), min(gap_lo[t], gap_hi[m]))
        if hi[m] < lo[t]
        else (lo[m] - hi[t], abs(az_lo[m] - az_hi[t]), min(gap_lo[m], gap_hi[t]))
        for m in group
    )
    return step <= min(tol, local)


def _neighbour_gap(pos, azimuth) -> np.ndarray:
    """Per detection: the azimuth gap to its nearest neighbour in the same capture
    (pos), inf where it is alone."""
    order = np.lexsort((azimuth, pos))
    p, a = pos[order], azimuth[order]
    step = np.where(p[1:] == p[:-1], np.diff(a), np.inf)
    gap = np.minimum(np.r_[np.inf, step], np.r_[step, np.inf])
    out = np.empty_like(gap)
    out[order] = gap
    return out


def _by_capture_then_u(capture, pos, u_px, by_pan):
    """np.lexsort((u_px, pos)): detections by capture in pan order, then u. Detections
    that come by capture with u ascending (as `detect_edges` gives them, but for a rare
    swap of adjacent fits) need no sort: their capture blocks are put in pan order."""
    n = capture.size
    if n and np.all(capture[1:] >= capture[:-1]) and capture[0] >= 0:
        counts = np.bincount(capture, minlength=by_pan.size)
        first = np.r_[0, np.cumsum(counts)[:-1]]
        lengths = counts[by_pan]
        out_first = np.r_[0, np.cumsum(lengths)[:-1]]
        order = np.repeat(first[by_pan] - out_first, lengths) + np.arange(n)
        u = u_px[order]
        p = pos[order]
        if not np.any((p[1:] == p[:-1]) & (u[1:] < u[:-1])):
            return order
    return np.lexsort((u_px, pos))


def _board_order(track, pos, det_order, u_px, pan_rel, keep, u_m_px, fx_guess_px):
    """New ids 0.. of the kept tracks, ordered along the board.

    Tracks seen in one capture are ordered by u there; a topological sort of
    those relations, ties broken by the edge's direction estimated where it is
    nearest u_m (pan + atan((u - u_m) / fx_guess)), orders all of them.
    det_order: the detections by capture (pos), then u.
    """
    n_tracks = keep.size
    ok = np.flatnonzero(track >= 0)
    key = np.full(n_tracks, np.inf)
    dist = np.abs(u_px[ok] - u_m_px)
    nearest = np.full(n_tracks, np.inf)
    np.minimum.at(nearest, track[ok], dist)
    at_min = ok[dist == nearest[track[ok]]]
    _, first = np.unique(track[at_min], return_index=True)  # the first detection on a tie
    nt = at_min[first]
    key[track[nt]] = pan_rel[nt] + np.degrees(np.arctan((u_px[nt] - u_m_px) / fx_guess_px))
    seq = det_order[track[det_order] >= 0]
    same = pos[seq][1:] == pos[seq][:-1]
    code = np.unique(track[seq][:-1][same] * n_tracks + track[seq][1:][same])
    pairs = np.column_stack([code // n_tracks, code % n_tracks])
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    succ: dict[int, list[int]] = {}
    indeg = np.zeros(n_tracks, dtype=np.int64)
    for a, b in pairs:
        succ.setdefault(int(a), []).append(int(b))
        indeg[b] += 1
    nodes = np.flatnonzero(keep)
    heap = [(key[t], int(t)) for t in nodes if indeg[t] == 0]
    heapq.heapify(heap)
    ordered: list[int] = []
    done = np.zeros(n_tracks, dtype=bool)
    while heap:
        _, t = heapq.heappop(heap)
        ordered.append(t)
        done[t] = True
        for b in succ.get(t, []):
            indeg[b] -= 1
            if indeg[b] == 0:
                heapq.heappush(heap, (key[b], b))
    rest = [int(t) for t in nodes[np.argsort(key[nodes], kind="stable")] if not done[t]]
    ordered.extend(rest)  # only after a swap (a cycle); cannot happen with consistent tracks
    new_id = np.full(n_tracks, -1, dtype=np.int64)
    new_id[np.asarray(ordered, dtype=np.int64)] = np.arange(len(ordered))
    return new_id


# --------------------------------------------------------------------------- crossings


@dataclass(frozen=True)
class Crossings:
    """Per edge of a stripe: the pan at which its track crosses u_m (`locate_crossings`).

    theta_deg, theta_sigma_deg: linecal's local fit and its 1-sigma; theta_nearest_deg:
    the paper's nearest capture; reason: a vnlog-safe token per edge; n_fit: the
    captures in the local fit (0 where there is none).
    """

    theta_deg: np.ndarray
    theta_sigma_deg: np.ndarray
    theta_nearest_deg: np.ndarray
    reason: np.ndarray
    n_fit: np.ndarray


def locate_crossings(
    edge,
    pan_rel_deg,
    u_px,
    u_pixel_px,
    n_edges: int,
    u_m_px: float,
    settings: EdgeSettings | None = None,
    u_sigma_px=None,
) -> Crossings:
    """Pan (relative to the reference) at which each edge's track crosses u_m.

    theta_deg (linecal): near u_m, u(pan) = u0 + fx x_d(tan(beta - pan)) (eq. 15);
    with tau = tan(pan_c - pan), pan_c between the two captures that straddle u_m,
    tan(beta - pan) = (T + tau) / (1 - T tau) for T = tan(beta - pan_c) ~ (u_m - u0) / fx,
    so u is a quadratic in tau up to terms of order fx k1 tau^3 (distortion). That
    quadratic (through 3 points, least squares through more), weighted by
    1 / u_sigma_px^2 (relative sigmas, any common scale; uniform when not given),
    is fitted to the crossing_side_captures captures on each side of u_m, or to
    all captures within crossing_half_window_px of it where there are more (fine
    strides), and solved for u = u_m. theta_sigma_deg propagates the fit's
    covariance through the root, scaled by the residuals pooled over all the
    stripe's fits (chi^2 per degree of freedom: the positions' noise as the local
    fits see it; NaN if no fit has a residual). theta_nearest_deg (the paper): the
    pan of the capture whose pixel-level edge is nearest u_m (the mean pan when
    several captures tie, as the two pixels either side of a half-integer u_m
    do); NaN unless that edge comes within 1 px.

    reason, per edge: "ok"; "one_side_of_u_m" (the track never straddles u_m);
    "too_few_points" (fewer than 3 captures around the crossing); "no_root" (the
    local fit does not reach u_m between its captures); "pixel_never_near_u_m"
    (only theta_nearest_deg is NaN).
    """
    st = settings or EdgeSettings()
    edge = np.asarray(edge, dtype=np.int64)
    pan = np.asarray(pan_rel_deg, dtype=float)
    u = np.asarray(u_px, dtype=float)
    sig = np.ones_like(u) if u_sigma_px is None else np.asarray(u_sigma_px, dtype=float)
    valid = (edge >= 0) & np.isfinite(u) & np.isfinite(pan) & (sig > 0)
    ok = np.flatnonzero(valid)
    de, dp = np.diff(edge[ok]), np.diff(pan[ok])
    if not np.all((de > 0) | ((de == 0) & (dp >= 0))):  # edge-major, by pan (stable)
        ok = ok[np.lexsort((pan[ok], edge[ok]))]
    fit = _crossing_fits(edge[ok], pan[ok], u[ok] - u_m_px, 1.0 / sig[ok] ** 2, n_edges, st)
    theta_nearest = _nearest_crossing(edge, pan, u_pixel_px, edge >= 0, n_edges, u_m_px)
    reason = fit.reason.copy()
    reason[(reason == "ok") & np.isnan(theta_nearest)] = "pixel_never_near_u_m"
    return Crossings(
        fit.theta_deg, fit.theta_sigma_deg, theta_nearest, reason.astype(str), fit.n_fit
    )


def crossings(edge, pan_rel_deg, u_px, u_pixel_px, n_edges, u_m_px, settings=None):
    """(theta_deg, theta_nearest_deg, reason) of `locate_crossings`, for callers that
    predate theta_sigma_deg."""
    c = locate_crossings(edge, pan_rel_deg, u_px, u_pixel_px, n_edges, u_m_px, settings)
    return c.theta_deg, c.theta_nearest_deg, c.reason


def _crossing_window(e, p, v, n_edges: int, st: EdgeSettings):
    """Which points (sorted by edge e, then pan p; v = u - u_m) feed each edge's
    crossing fit: (sel, split, n_fit, straddle, usable); split is the index of the
    first point past u_m, n_fit the points around it."""
    count = lambda m: np.bincount(e, m, n_edges)  # noqa: E731  (per-edge sums)
    n_pts = np.bincount(e, minlength=n_edges)
    start = np.r_[0, np.cumsum(n_pts)[:-1]]
    above, below = v > 0, v < 0
    n_above, n_below = count(above).astype(np.int64), count(below).astype(np.int64)
    # u falls with pan (docs/session-format.md: a positive pan moves an edge toward smaller u); a
    # monotonic track crosses after as many points as lie on its first side
    falling = count(p * above) * n_below <= count(p * below) * n_above
    split = start + np.where(falling, n_above, n_below)
    i = np.arange(e.size)
    before = i < split[e]
    near = np.abs(v) <= st.crossing_half_window_px
    k_side = int(st.crossing_side_captures)
    n_lo = np.minimum(split - start, np.maximum(k_side, count(near & before)))
    n_hi = np.minimum(start + n_pts - split, np.maximum(k_side, count(near & ~before)))
    straddle = (n_above > 0) & (n_below > 0)
    n_fit = np.where(straddle, n_lo + n_hi, 0).astype(np.int64)
    usable = straddle & (n_lo >= 1) & (n_hi >= 1) & (n_fit >= 3)
    sel = usable[e] & (i >= (split - n_lo)[e]) & (i < (split + n_hi)[e])
    return sel, split, n_fit, straddle, usable


def _crossing_fits(e, p, v, w, n_edges: int, st: EdgeSettings) -> Crossings:
    """The local fits of `locate_crossings` on points sorted by (edge e, pan p);
    v = u - u_m, w = 1 / sigma^2. theta_nearest_deg is left NaN."""
    sel, split, n_fit, straddle, usable = _crossing_window(e, p, v, n_edges, st)
    pan_c = np.zeros(n_edges)
    at = split[usable]
    pan_c[usable] = 0.5 * (p[at - 1] + p[at])
    es, vs, ws = e[sel], v[sel], w[sel]
    tau = np.tan(np.radians(pan_c[es] - p[sel]))
    scale = np.zeros(n_edges)
    np.maximum.at(scale, es, np.abs(tau))
    scale = np.where(scale > 0, scale, 1.0)
    q = tau / scale[es]
    deg = np.clip(n_fit - 1, 1, _CROSSING_DEGREE)  # 3 points: the interpolating quadratic
    k = np.arange(_CROSSING_DEGREE + 1)
    sums = lambda y, n: np.stack([np.bincount(es, y * q**j, n_edges) for j in range(n)], 1)  # noqa: E731
    used = (k[None, :] <= deg[:, None]) & usable[:, None]  # active coefficients
    pair = used[:, :, None] & used[:, None, :]
    normal = np.where(pair, sums(ws, 2 * k.size - 1)[:, k[:, None] + k[None, :]], np.eye(k.size))
    normal += 1e-12 * np.eye(k.size)  # repeated pans: no exact singularity
    cov = np.where(pair, np.linalg.inv(normal), 0.0)
    coef = np.einsum("eij,ej->ei", cov, np.where(used, sums(ws * vs, k.size), 0.0))
    resid = vs - np.einsum("pk,pk->p", q[:, None] ** k, coef[es])
    dof = np.where(usable, n_fit - deg - 1, 0).sum()
    noise2 = np.bincount(es, ws * resid**2, n_edges)[usable].sum() / dof if dof else np.nan

    # the root nearest the split: Newton from the line's, the curve being nearly straight
    poly = np.polynomial.polynomial.polyval
    with np.errstate(divide="ignore", invalid="ignore"):
        q_root = np.where(usable, -coef[:, 0] / coef[:, 1], np.nan)
        for _ in range(6):
            slope = poly(q_root, (coef[:, 1:] * k[1:]).T, tensor=False)
            q_root = q_root - poly(q_root, coef.T, tensor=False) / slope
        slope = poly(q_root, (coef[:, 1:] * k[1:]).T, tensor=False)
    q_lo = np.full(n_edges, np.inf)
    q_hi = np.full(n_edges, -np.inf)
    np.minimum.at(q_lo, es, q)
    np.maximum.at(q_hi, es, q)
    root_ok = usable & np.isfinite(q_root) & (q_root >= q_lo) & (q_root <= q_hi)
    q_root = np.where(root_ok, q_root, np.nan)
    g = q_root[:, None] ** k
    var_q = noise2 * np.einsum("ei,eij,ej->e", g, cov, g) / slope**2
    tau_root = q_root * scale
    theta = pan_c - np.degrees(np.arctan(tau_root))
    sigma = np.degrees(scale * np.sqrt(var_q) / (1.0 + tau_root**2))
    reason = np.full(n_edges, "ok", dtype=object)
    reason[~straddle] = "one_side_of_u_m"
    reason[straddle & ~usable] = "too_few_points"
    reason[usable & ~root_ok] = "no_root"
    return Crossings(theta, sigma, np.full(n_edges, np.nan), reason, n_fit)


def _nearest_crossing(edge, pan, u_pixel_px, valid, n_edges: int, u_m_px: float):
    """theta_nearest_deg of `locate_crossings`: the paper's nearest capture."""
    up = np.abs(np.asarray(u_pixel_px, dtype=float) - u_m_px)
    valid = valid & np.isfinite(up)
    ve, vp, vd = edge[valid], pan[valid], up[valid]
    best = np.full(n_edges, np.inf)
    np.minimum.at(best, ve, vd)
    tie = vd <= best[ve] + 1e-9
    n_tie = np.bincount(ve[tie], minlength=n_edges)
    theta_nearest = np.bincount(ve[tie], weights=vp[tie], minlength=n_edges) / np.maximum(n_tie, 1)
    theta_nearest[best > 1.0] = np.nan
    return theta_nearest


# --------------------------------------------------------------------------- session


_OBS_COLUMNS = (
    "row",
    "stripe",
    "edge",
    "pan_deg",
    "u_px",
    "u_pixel_px",
    "polarity",
    "contrast",
    "width_px",
    "fit_rms",
)
_EDGE_COLUMNS = (
    "stripe",
    "edge",
    "polarity",
    "in_reference",
    "u_ref_px",
    "u_ref_pixel_px",
    "theta_deg",
    "theta_sigma_deg",
    "theta_nearest_deg",
    "n_obs",
    "reason",
    "link",
)


def extract_session(
    image,
    stripe_of_row,
    pan_deg_of_row,
    reference_row_of_stripe: Mapping[int, int],
    u_m_px: float,
    fx_guess_px: float,
    settings: EdgeSettings | None = None,
    source: str | None = None,
    progress=None,
    flat_field=None,
):
    """Edges and observations of a whole session.

    image: (N, P) captures, PNG samples (uint8/uint16) or float full scale;
    stripe_of_row, pan_deg_of_row: (N,); reference_row_of_stripe: stripe ->
    row of its reference capture; fx_guess_px: nominal focal length / pixel
    pitch. `source` (the captures file) names the file in LinecalErrors;
    `progress`, a callable taking one line of text, hears of each stripe.
    flat_field: a linecal.flatfield.FlatField (Session.flat_field) or None; each
    row is corrected once it is linear, inside the kernel (no float copy of the
    session); saturation is judged on the raw samples.

    Returns (edges, observations), column dicts of numpy arrays:
    edges: stripe, edge, polarity, in_reference, u_ref_px, u_ref_pixel_px,
    theta_deg, theta_sigma_deg, theta_nearest_deg, n_obs, reason (`locate_crossings`;
    NaN thetas where a track does not reach u_m, its reason says why), link
    (`track_stripe`: "ok", or the track was cut at a link onto another edge and/or
    joined from fragments);
    observations: row, stripe, edge, pan_deg, u_px, u_pixel_px, polarity,
    contrast, width_px, fit_rms (one per tracked detection).
    """
    st = settings or EdgeSettings()
    img = np.asarray(image)
    # PNG samples are made linear one row at a time, inside the kernel: a float copy of
    # a whole 16k-pixel session would be 4 GB; an unsupported sample type is refused now
    if img.dtype.kind in "ui":
        to_linear(img.reshape(-1)[:0])
    elif img.dtype != np.float64:
        img = np.asarray(img, dtype=float)
    stripe_of_row = np.asarray(stripe_of_row, dtype=np.int64)
    pan_deg_of_row = np.asarray(pan_deg_of_row, dtype=float)
    if (
        img.ndim != 2
        or stripe_of_row.shape != (img.shape[0],)
        or pan_deg_of_row.shape != (img.shape[0],)
    ):
        raise ValueError("image must be (N, P) with one stripe and pan per row")
    flat = _flat_arrays(flat_field, img)
    obs_parts: list[dict] = []
    edge_parts: list[dict] = []
    stripes = np.unique(stripe_of_row)
    for k, stripe in enumerate(stripes, start=1):
        rows = np.flatnonzero(stripe_of_row == stripe)
        if progress is not None:
            progress(f"stripe {stripe} ({k} of {stripes.size}): {rows.size} captures")
        ref_row = int(reference_row_of_stripe[int(stripe)])
        ref_cap = np.flatnonzero(rows == ref_row)
        if ref_cap.size != 1:
            raise ValueError(f"reference row {ref_row} is not a capture of stripe {stripe}")
        obs, edges = _extract_stripe(
            img,
            rows,
            int(stripe),
            pan_deg_of_row[rows],
            int(ref_cap[0]),
            u_m_px,
            fx_guess_px,
            st,
            source,
            (flat, flat_field),
        )
        obs_parts.append(obs)
        edge_parts.append(edges)
    return _concat(edge_parts, _EDGE_COLUMNS), _concat(obs_parts, _OBS_COLUMNS)


def _extract_stripe(img, rows, stripe, pan_deg, ref, u_m_px, fx_guess_px, st, source, flat):
    """Observations and edges of one stripe's sweep (rows `rows` of img); flat: the
    kernels' (gain, dark) and the FlatField (or None)."""
    where = f"stripe {stripe} (rows {rows.min()}-{rows.max()})"
    det, n_saturated = _detect_rows(img, rows, st, flat[0])
    clipped = n_saturated / (rows.size * img.shape[1])
    if clipped > st.saturated_fraction:
        raise LinecalError(
            source,
            f"{where} is saturated: {100 * clipped:.0f} % of its samples are at full scale",
            "reduce exposure time, gain or illumination and capture the stripe again",
        )
    ok = det["status"] == FIT_OK
    n_ref = int(np.sum(ok & (det["row"] == ref)))
    if n_ref < st.min_reference_edges:
        _refuse_without_contrast(img, rows, where, st, source, flat[1])
        found = "no edges" if n_ref == 0 else f"only {n_ref} edge{'s' * (n_ref > 1)}"
        rejected = np.bincount(det["status"][~ok & (det["row"] == ref)], minlength=len(FIT_STATUS))
        why = ", ".join(f"{n} {FIT_STATUS[code]}" for code, n in enumerate(rejected) if n)
        if why:
            why = f" ({rejected.sum()} candidates rejected: {why})"
        raise LinecalError(
            source,
            f"{where}: {found} found in the reference capture (row {rows[ref]}){why}; "
            f"at least {st.min_reference_edges} are needed",
            "align the line on the board's stripes, focus the lens, and set the exposure "
            "so that white is well below full scale and black well above zero",
        )
    if not ok.all():
        det = {k: v[ok] for k, v in det.items()}
    edge, edge_pol, edge_in_ref, edge_link = track_stripe(
        det["row"], det["u_px"], det["polarity"], pan_deg, ref, u_m_px, fx_guess_px, st, True
    )
    n_edges = edge_pol.size
    t = edge >= 0
    order = np.lexsort((pan_deg[det["row"][t]], edge[t]))
    sel = np.flatnonzero(t)[order]
    obs = {
        "row": rows[det["row"][sel]],
        "stripe": np.full(sel.size, stripe, dtype=np.int64),
        "edge": edge[sel],
        "pan_deg": pan_deg[det["row"][sel]],
        **{
            k: det[k][sel]
            for k in ("u_px", "u_pixel_px", "polarity", "contrast", "width_px", "fit_rms")
        },
    }
    # a track that never reaches u_m says why (its reason); the solvers decide what they can do
    cross = locate_crossings(
        obs["edge"],
        obs["pan_deg"] - pan_deg[ref],
        obs["u_px"],
        obs["u_pixel_px"],
        n_edges,
        u_m_px,
        st,
        (det["u_sigma_px"] / det["fit_rms"])[sel],  # weights from the fit's geometry, not its noise
    )
    at_ref = t & (det["row"] == ref)
    u_ref = np.full(n_edges, np.nan)
    u_ref_pixel = np.full(n_edges, np.nan)
    u_ref[edge[at_ref]] = det["u_px"][at_ref]
    u_ref_pixel[edge[at_ref]] = det["u_pixel_px"][at_ref]
    edges = {
        "stripe": np.full(n_edges, stripe, dtype=np.int64),
        "edge": np.arange(n_edges),
        "polarity": edge_pol,
        "in_reference": edge_in_ref,
        "u_ref_px": u_ref,
        "u_ref_pixel_px": u_ref_pixel,
        "theta_deg": cross.theta_deg,
        "theta_sigma_deg": cross.theta_sigma_deg,
        "theta_nearest_deg": cross.theta_nearest_deg,
        "n_obs": np.bincount(edge[t], minlength=n_edges),
        "reason": cross.reason,
        "link": edge_link,
    }
    return obs, edges


def _refuse_without_contrast(img, rows, where, st: EdgeSettings, source, flat_field=None):
    """Raise for a black or uniform stripe: the median row span (after a 2-px Gaussian)
    below min_contrast. Only asked when the reference capture has too few edges."""
    from scipy.ndimage import gaussian_filter1d

    span, total, n = [], 0.0, 0
    step = max(1, int(st.block_pixels) // max(img.shape[1], 1))
    for r0 in range(0, rows.size, step):
        block = _linear_block(img, rows[r0 : r0 + step], flat_field)
        span.append(np.ptp(gaussian_filter1d(block, 2.0, axis=1, mode="nearest"), axis=1))
        total, n = total + float(block.sum()), n + block.size
    median_span = float(np.median(np.concatenate(span)))
    if median_span < st.min_contrast:
        level = total / n
        kind = "black" if level < 0.1 else "uniform"
        raise LinecalError(
            source,
            f"{where} is {kind}: no contrast (mean level {level:.3f}, median row span "
            f"{median_span:.4f} of full scale, below min_contrast {st.min_contrast:g})",
            "check illumination, exposure and lens cap, and that the line is on the striped board",
        )


def _concat(parts, columns):
    """One table of the per-stripe tables `parts`, column by column, each part's column
    released once copied (the peak is the table plus one column, not twice the table)."""
    out = {}
    for c in columns:
        out[c] = np.concatenate([p[c] for p in parts])
        for p in parts:
            del p[c]
    return out


# ======================================================================================
# The two edge variants the paper's solver can use, as edges.vnl columns
# (u_i in the reference capture, theta_i), and the edges it uses. This block is
# kept by the workflow (solve_paper, the figures, the accuracy benchmark read
# edges.vnl through it); the rest of this module is the edge extraction.
# ======================================================================================

EDGE_VARIANTS = {
    "subpixel": ("u_ref_px", "theta_deg"),  # linecal: sub-pixel edges, interpolated crossings
    "pixel": ("u_ref_pixel_px", "theta_nearest_deg"),  # the paper: pixel edges, nearest capture
}


def solver_edges(table: Mapping[str, np.ndarray], variant: str = "subpixel") -> np.ndarray:
    """(n_edges,) bool: the edges of `table` the paper's solver uses (in the reference
    capture, with a finite u_i and theta_i of the variant)."""
    u_col, theta_col = EDGE_VARIANTS[variant]
    return (
        (np.asarray(table["in_reference"]) == 1)
        & np.isfinite(table[u_col])
        & np.isfinite(table[theta_col])
    )
