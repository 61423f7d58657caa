"""Image formation: `render_stripe` equals brute-force supersampled rendering
(200 sub-samples per pixel, Gaussian blur by numerical convolution, box
integration by averaging) to < 1e-5 of full scale, with no blur too; edges
outside the sensor have no effect; `expose` stores ADC codes MSB-aligned with
the expected shot noise, and `to_linear` maps the PNG maximum to 1.0; the shot
noise and then the read noise drawn block by block of rows give the very
samples of one `expose` call (how the simulator renders 16k-pixel sweeps); a
dark offset raises every sample by its level without adding shot noise.
"""

import numpy as np
import pytest
from scipy.signal import fftconvolve

from linecal.render import (
    expose,
    photo_electrons,
    pixel_step,
    read_out,
    render_stripe,
    to_linear,
)


def brute_force(edges, reflectance, gain, sigma, pixels, sub=200, pad=12):
    """Supersampled rendering: area-weighted sub-samples, numerical blur, pixel averages."""
    h = 1.0 / sub
    left = np.arange(-pad * sub, (pixels + pad) * sub) * h - 0.5  # sub-sample left boundaries
    out = np.zeros((edges.shape[0], pixels))
    for r, row_edges in enumerate(edges):
        value = np.full(left.size, reflectance[0])
        for k, e in enumerate(row_edges):
            value += (reflectance[k + 1] - reflectance[k]) * np.clip((left + h - e) / h, 0, 1)
        if sigma > 0:
            t = np.arange(-int(8 * sigma * sub), int(8 * sigma * sub) + 1) * h
            kernel = np.exp(-0.5 * (t / sigma) ** 2)
            value = fftconvolve(value, kernel / kernel.sum(), mode="same")
        out[r] = value[pad * sub : (pixels + pad) * sub].reshape(pixels, sub).mean(axis=1)
    return out * gain


@pytest.mark.parametrize("sigma", [0.0, 0.3, 0.8, 1.2, 2.5])
def test_render_matches_brute_force(sigma):
    rng = np.random.default_rng(1)
    pixels, rows, n_edges = 80, 4, 8
    edges = np.sort(rng.uniform(-20, pixels + 20, (rows, n_edges)), axis=1)
    reflectance = rng.uniform(0.05, 0.9, n_edges + 1)
    gain = rng.uniform(0.5, 1.0, (rows, pixels))
    fast = render_stripe(edges, reflectance, gain, sigma, pixels)
    slow = brute_force(edges, reflectance, gain, sigma, pixels)
    assert np.abs(fast - slow).max() < 1e-5  # measured: 3e-7 or better


def test_far_edges_and_1d_gain():
    base = render_stripe(np.array([[10.3, 20.7]]), [0.1, 0.8, 0.1], np.full(32, 0.5), 1.0, 32)
    far = render_stripe(
        np.array([[-1e6, 10.3, 20.7, 1e9]]), [0.3, 0.1, 0.8, 0.1, 0.6], np.full(32, 0.5), 1.0, 32
    )
    # the far edges only set the levels outside them: [0.3 | 0.1 ... 0.1 | 0.6]
    assert np.allclose(base, far, atol=1e-15)


def test_pixel_step_limits():
    d = np.array([-3.0, -0.5, 0.0, 0.25, 3.0])
    assert np.allclose(pixel_step(d, 0.0), [0.0, 0.0, 0.5, 0.75, 1.0])
    assert np.allclose(pixel_step(d, 1e-9), pixel_step(d, 0.0))
    assert pixel_step(0.0, 1.0) == pytest.approx(0.5)


def test_expose_msb_aligned_and_noise():
    rng = np.random.default_rng(2)
    signal = np.full((200, 500), 0.5)
    png = expose(signal, rng, full_well_e=10000, read_noise_e=3, adc_bits=12, png_bits=16)
    assert png.dtype == np.uint16
    assert np.all(png % 16 == 0)
    lin = to_linear(png)
    assert lin.mean() == pytest.approx(0.5, abs=1e-3)
    expected_sd = np.sqrt(5000 + 9 + 10000**2 / 4095**2 / 12) / 10000
    assert lin.std() == pytest.approx(expected_sd, rel=0.05)
    top = expose(np.full((1, 4), 2.0), rng, 10000, 0, 8, 8)
    assert top.dtype == np.uint8 and np.all(top == 255) and np.all(to_linear(top) == 1.0)
    assert np.all(expose(np.zeros((1, 4)), rng, 10000, 0, 8, 16) == 0)


def test_expose_prnu_and_deterministic():
    prnu = np.linspace(0.9, 1.1, 64)
    a = expose(np.full((3, 64), 0.5), np.random.default_rng(3), 1e4, 3, 10, 16, prnu=prnu)
    b = expose(np.full((3, 64), 0.5), np.random.default_rng(3), 1e4, 3, 10, 16, prnu=prnu)
    assert np.array_equal(a, b)
    assert to_linear(a)[:, -8:].mean() > to_linear(a)[:, :8].mean() + 0.05


@pytest.mark.parametrize("block_rows", [1, 7, 50])
def test_expose_in_blocks_draws_the_same_samples(block_rows):
    rng_signal = np.random.default_rng(4)
    signal = rng_signal.uniform(0.0, 0.9, (50, 96))
    prnu = 1 + rng_signal.normal(0, 0.02, 96)
    whole = expose(signal, np.random.default_rng(5), 1e4, 3.0, 12, 16, prnu=prnu)
    rng = np.random.default_rng(5)
    blocks = [slice(r, r + block_rows) for r in range(0, 50, block_rows)]
    electrons = np.concatenate([photo_electrons(signal[b], rng, 1e4, prnu) for b in blocks])
    parts = [read_out(electrons[b], rng, 1e4, 3.0, 12, 16) for b in blocks]
    assert np.array_equal(np.concatenate(parts), whole)


def test_dark_offset_is_a_level_without_shot_noise():
    rng = np.random.default_rng(6)
    dark = to_linear(expose(np.zeros((400, 500)), rng, 1e4, 3.0, 12, 16, bias_e=100.0))
    assert dark.mean() == pytest.approx(0.01, abs=2e-4)  # 100 e- of a 10000 e- full well
    # read noise and quantisation only; shot noise of 100 e- would give 1e-3
    assert dark.std() == pytest.approx(np.sqrt(9 + 10000**2 / 4095**2 / 12) / 1e4, rel=0.1)
    no_offset = expose(np.zeros((1, 8)), rng, 1e4, 0.0, 12, 16)
    assert np.all(no_offset == 0)
