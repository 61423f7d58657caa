"""Image formation of line captures: blur, pixel integration, noise, ADC.

A capture row sees the board's reflectance, a step function along u, blurred
by a Gaussian PSF of sigma `blur_sigma_px`, integrated over each pixel's box
[j - 0.5, j + 0.5] and multiplied by a smooth gain (illumination x vignetting
x exposure). Signals are in units of full scale (1.0 = full well).

    signal = render_stripe(edges_u_px, reflectance, gain, blur_sigma_px, pixels)
    png = expose(signal, rng, full_well_e=10000, read_noise_e=3, adc_bits=8, png_bits=8)
    # or in blocks of rows: e = photo_electrons(block, rng, ...) for each block,
    # then read_out(e_block, rng, ...) for each block, in the same order
    linear = to_linear(png)

A unit step at e, blurred and integrated over pixel j, gives
F(j + 0.5 - e) - F(j - 0.5 - e) with F(t) = t Phi(t/s) + s phi(t/s)
(`pixel_step`); the edge fit in `linecal.edges` uses the same function.
"""

from __future__ import annotations

import numpy as np

_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)
_CHUNK_ELEMENTS = 2_000_000


def step_integral(t_px, sigma_px):
    """F(t) = t Phi(t/s) + s phi(t/s), the integral of a blurred unit step; max(t, 0) at s = 0."""
    return step_integral_parts(t_px, sigma_px)[0]


def step_integral_parts(t_px, sigma_px):
    """F(t) and its derivatives dF/dt = Phi(t/s), dF/ds = phi(t/s) (step, 0 at s = 0)."""
    from scipy.special import ndtr  # here: to_linear's users (the edge stage) need no scipy

    t = np.asarray(t_px, dtype=float)
    s = np.asarray(sigma_px, dtype=float)
    sharp = s <= 0
    if np.any(sharp):
        s_safe = np.where(sharp, 1.0, s)
        z = t / s_safe
        cdf, pdf = ndtr(z), _INV_SQRT_2PI * np.exp(-0.5 * z * z)
        f = np.where(sharp, np.maximum(t, 0.0), t * cdf + s_safe * pdf)
        return f, np.where(sharp, (t > 0) * 1.0, cdf), np.where(sharp, 0.0, pdf)
    z = t / s
    cdf, pdf = ndtr(z), _INV_SQRT_2PI * np.exp(-0.5 * z * z)
    return t * cdf + s * pdf, cdf, pdf


def pixel_step(d_px, sigma_px):
    """Signal (0..1) of a pixel whose centre is d_px right of a unit step blurred by sigma_px."""
    d = np.asarray(d_px, dtype=float)
    return step_integral(d + 0.5, sigma_px) - step_integral(d - 0.5, sigma_px)


def render_stripe(edges_u_px, reflectance, gain, blur_sigma_px: float, pixels: int):
    """Noise-free signal (R, pixels) of R captures of one stripe.

    edges_u_px: (R, E) edge positions in each capture, px, ascending along each
    row; edges far outside the sensor simply have no effect. reflectance:
    (E + 1,) reflectance left of edge 0, between edges, right of edge E - 1.
    gain: (R, pixels) or (pixels,) multiplicative factor. The piecewise-constant
    value at each pixel centre is corrected only within ~6 sigma + 1 px of each
    edge, so the cost is O(R * (pixels + E * sigma)).
    """
    edges = np.asarray(edges_u_px, dtype=float)
    if edges.ndim != 2:
        raise ValueError("edges_u_px must be (R, E)")
    refl = np.asarray(reflectance, dtype=float)
    rows, n_edges = edges.shape
    if refl.shape != (n_edges + 1,):
        raise ValueError(f"reflectance must have E + 1 = {n_edges + 1} values")
    if not np.all(np.isfinite(edges)):
        raise ValueError("edges_u_px must be finite")
    sigma = float(blur_sigma_px)
    if sigma < 0:
        raise ValueError("blur_sigma_px must be >= 0")
    gain = np.broadcast_to(np.asarray(gain, dtype=float), (rows, pixels))
    half = int(np.ceil(6.0 * sigma + 1.5))
    offsets = np.arange(-half, half + 1)
    # Clipping keeps far edges out of the way without changing which pixels they lie left of.
    edges = np.clip(edges, -half - 2.0, pixels - 1.0 + half + 2.0)
    steps = np.diff(refl)
    out = np.empty((rows, pixels))
    chunk = max(1, _CHUNK_ELEMENTS // max(1, n_edges * offsets.size))
    for r0 in range(0, rows, chunk):
        e = edges[r0 : r0 + chunk]
        n = e.shape[0]
        floor_e = np.floor(e).astype(np.int64)
        # Piecewise constant at pixel centres: pixel j is right of edge e iff j >= floor(e) + 1.
        first = np.clip(floor_e + 1, 0, pixels)
        row_idx = np.broadcast_to(np.arange(n)[:, None], e.shape)
        jumps = np.bincount(
            (row_idx * (pixels + 1) + first).ravel(),
            weights=np.broadcast_to(steps, e.shape).ravel(),
            minlength=n * (pixels + 1),
        ).reshape(n, pixels + 1)
        value = refl[0] + np.cumsum(jumps, axis=1)[:, :pixels]
        # Exact correction near each edge: blurred, pixel-integrated step minus the ideal one.
        j = floor_e[..., None] + offsets
        d = j - e[..., None]
        corr = steps[:, None] * (pixel_step(d, sigma) - (d > 0))
        inside = (j >= 0) & (j < pixels)
        flat = (row_idx[..., None] * pixels + j)[inside]
        value += np.bincount(flat, weights=corr[inside], minlength=n * pixels).reshape(n, pixels)
        out[r0 : r0 + n] = value * gain[r0 : r0 + n]
    return out


def expose(
    signal,
    rng: np.random.Generator,
    full_well_e: float,
    read_noise_e: float,
    adc_bits: int,
    png_bits: int,
    prnu=None,
    dark_e: float = 0.0,
    bias_e: float = 0.0,
):
    """PNG samples (uint8/uint16) of a signal in units of full scale.

    Electrons = signal x full_well_e (x prnu, per pixel) + dark_e, with Poisson
    shot noise, plus a fixed offset bias_e and Gaussian read noise; an ADC of
    adc_bits quantises full well to 2**adc_bits - 1, clips, and the code is
    stored MSB-aligned: value = code << (png_bits - adc_bits).

    The same as `read_out(photo_electrons(...))`: a caller may draw the shot
    noise block by block and then the read noise block by block (rows in order)
    and get the very samples of one call on the whole signal.
    """
    _check_adc(adc_bits, png_bits)
    electrons = photo_electrons(signal, rng, full_well_e, prnu, dark_e)
    return read_out(electrons, rng, full_well_e, read_noise_e, adc_bits, png_bits, bias_e)


def _check_adc(adc_bits: int, png_bits: int) -> None:
    if png_bits not in (8, 16):
        raise ValueError("png_bits must be 8 or 16")
    if not 1 <= adc_bits <= png_bits:
        raise ValueError(f"adc_bits must be 1..{png_bits}")


def photo_electrons(signal, rng: np.random.Generator, full_well_e: float, prnu=None, dark_e=0.0):
    """Collected electrons (int64): Poisson of signal x full_well_e (x prnu) + dark_e."""
    electrons = np.clip(np.asarray(signal, dtype=float), 0.0, None) * full_well_e
    if prnu is not None:
        electrons = electrons * np.asarray(prnu, dtype=float)
    return rng.poisson(electrons + dark_e)


def read_out(
    electrons,
    rng: np.random.Generator,
    full_well_e: float,
    read_noise_e: float,
    adc_bits: int,
    png_bits: int,
    bias_e: float = 0.0,
):
    """PNG samples of collected electrons: + bias_e, + read noise, ADC, MSB-aligned."""
    _check_adc(adc_bits, png_bits)
    electrons = np.asarray(electrons).astype(float)
    if bias_e:
        electrons += bias_e
    if read_noise_e > 0:
        electrons += rng.normal(0.0, read_noise_e, electrons.shape)
    levels = 2**adc_bits - 1
    code = np.clip(np.rint(electrons * (levels / full_well_e)), 0, levels).astype(np.uint32)
    dtype = np.uint8 if png_bits == 8 else np.uint16
    return (code << (png_bits - adc_bits)).astype(dtype)


def to_linear(png_array):
    """PNG samples -> linear intensity in units of full scale (value / (2**bits - 1)), float64."""
    a = np.asarray(png_array)
    if a.dtype == np.uint8:
        return a.astype(float) / 255.0
    if a.dtype == np.uint16:
        return a.astype(float) / 65535.0
    raise ValueError(f"PNG samples must be uint8 or uint16, not {a.dtype}")
