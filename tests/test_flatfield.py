"""Flat-field correction against ground truth, and every way a flat or dark is refused.

- an edge rendered under a known 2 % PRNU pattern and lens shading is shifted
  by the pattern (measured by a least-squares fit of the renderer's own
  blurred, pixel-integrated step); after correction with a flat captured by
  the same camera (64 noisy rows) the shift falls below a tenth of that, and
  with a noise-free flat below a thousandth;
- a corrected white is flat to the flat's noise and stays at the raw white
  level where the lens is brightest; a dark offset is removed with dark.png;
- each class of bad flat / dark gives its own LinecalError naming the file.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from linecal import LinecalError, session
from linecal.flatfield import FlatField
from linecal.render import expose, pixel_step, render_stripe, to_linear

PIXELS = 200
FULL_WELL = 1e4


def camera(prnu_pct=2.0, seed=11):
    """(prnu, shading) of a small camera: a fixed PRNU pattern and cos^4 vignetting."""
    prnu = 1 + np.random.default_rng(seed).normal(0, prnu_pct / 100, PIXELS)
    x = (np.arange(PIXELS) - 100.0) / 150.0
    return prnu, np.cos(np.arctan(x)) ** 4


def flat_samples(prnu, shading, rows=64, read_noise_e=3.0, bias_e=0.0, white=0.7, seed=12):
    rng = np.random.default_rng(seed)
    signal = np.broadcast_to(white * shading, (rows, PIXELS))
    return expose(signal, rng, FULL_WELL, read_noise_e, 12, 16, prnu=prnu, bias_e=bias_e)


def sweep(prnu, shading, edges_px):
    """Noise-free linear captures of one dark-to-bright edge at each position, with PRNU."""
    signal = render_stripe(edges_px[:, None], [0.06, 1.0], 0.6 * shading, 0.9, PIXELS)
    return signal * prnu


def fit_edge(row, e0, half=6):
    """Sub-pixel edge: least squares of (1 + c (u - e0)) (b + h * pixel_step(u - e, s))."""
    j = np.arange(round(e0) - half, round(e0) + half + 1)
    y = row[j].astype(float)

    def residual(p):
        b, c, h, e, s = p
        return (1 + c * (j - e0)) * (b + h * pixel_step(j - e, abs(s))) - y

    p0 = [y[0], 0.0, y[-1] - y[0], e0, 1.0]
    return least_squares(residual, p0, xtol=1e-12, ftol=1e-12).x[3]


def edge_shift_rms(image, edges_px):
    shifts = [fit_edge(r, e) - e for r, e in zip(image, edges_px, strict=True)]
    return float(np.sqrt(np.mean(np.square(shifts))))


@pytest.fixture(scope="module")
def edge_sweep():
    prnu, shading = camera()
    edges_px = np.arange(90.0, 110.0, 0.1)
    return prnu, shading, edges_px, sweep(prnu, shading, edges_px)


def test_flat_field_removes_the_prnu_edge_shift(edge_sweep):
    prnu, shading, edges_px, raw = edge_sweep
    raw_rms = edge_shift_rms(raw, edges_px)
    clean_rms = edge_shift_rms(sweep(np.ones(PIXELS), shading, edges_px), edges_px)
    ff = FlatField.from_samples(flat_samples(prnu, shading))
    corrected = ff.correct(raw)
    corrected_rms = edge_shift_rms(corrected, edges_px)
    exact = FlatField.from_samples(flat_samples(prnu, shading, read_noise_e=0.0, rows=1))
    # a 1-row flat still has shot noise; a noise-free one needs a huge full well
    ideal = np.rint(0.7 * shading * prnu * 65535).astype(np.uint16)[None, :]
    ideal_rms = edge_shift_rms(FlatField.from_samples(ideal).correct(raw), edges_px)
    # without PRNU only the shading's curvature across the fit window biases the
    # estimator (measured 0.0015 px; exact, 1e-10 px, under a uniform gain)
    assert clean_rms < 0.003
    assert raw_rms > 0.02  # measured: 0.056 px RMS (0.13 px at worst) from 2 % PRNU
    assert corrected_rms < 0.1 * raw_rms  # measured: 0.0020 px (a flat of 64 noisy rows)
    assert ideal_rms < 1e-3 * raw_rms  # measured: 2.1e-5 px (a noise-free flat)
    assert exact.flat_rows == 1


def test_corrected_white_is_flat_at_the_raw_white_level():
    prnu, shading = camera()
    ff = FlatField.from_samples(flat_samples(prnu, shading))
    white = 0.6 * shading * prnu  # a white capture at another exposure than the flat
    corrected = ff.correct(white)
    assert corrected.dtype == np.float32
    # corrected = 0.6 / 0.7 x the flat's peak shading level, everywhere
    assert np.std(corrected) / np.mean(corrected) < 0.004  # the flat's noise: 64 rows
    assert ff.scale == pytest.approx(0.7 * shading.max(), rel=0.01)
    assert np.mean(corrected) == pytest.approx(0.6 * shading.max(), rel=0.01)
    assert ff.pixel_variation == pytest.approx(0.02, rel=0.2)  # the 2 % PRNU, seen
    assert ff.shading_min == pytest.approx(shading.min() / shading.max(), rel=0.02)


def test_dark_offset_removed_with_a_dark():
    prnu, shading = camera()
    offset = 200.0  # e-, 2 % of full scale
    flat = flat_samples(prnu, shading, bias_e=offset)
    dark = expose(np.zeros((64, PIXELS)), np.random.default_rng(13), FULL_WELL, 3.0, 12, 16,
                  bias_e=offset)  # fmt: skip
    black = np.full(PIXELS, offset / FULL_WELL)  # a black capture: only the offset
    with_dark = FlatField.from_samples(flat, dark)
    without = FlatField.from_samples(flat)
    assert np.abs(with_dark.correct(black)).max() < 1e-3
    assert without.correct(black).mean() > 0.015
    assert with_dark.summary()["dark_level"] == pytest.approx(0.02, abs=1e-3)
    assert with_dark.summary()["dark_rows"] == 64


def test_correct_leaves_its_input_and_checks_the_width():
    prnu, shading = camera()
    ff = FlatField.from_samples(flat_samples(prnu, shading))
    block = np.full((3, PIXELS), 0.5)
    before = block.copy()
    out = ff.correct(block)
    assert np.array_equal(block, before) and out.shape == (3, PIXELS)
    assert np.array_equal(ff.correct(block[0]), out[0])
    with pytest.raises(ValueError, match="flat field of 200 px"):
        ff.correct(np.zeros((2, PIXELS + 1)))


# ------------------------------------------------------------ refused -----


def write_png(path, samples):
    path.write_bytes(session.encode_png(np.asarray(samples)))
    return path


def refused(tmp_path, flat, dark=None, pixels=PIXELS):
    flat_png = write_png(tmp_path / "flat.png", flat)
    dark_png = None if dark is None else write_png(tmp_path / "dark.png", dark)
    with pytest.raises(LinecalError) as e:
        FlatField.from_files(flat_png, dark_png, pixels)
    assert "Fix:" in str(e.value)
    return e.value


def good_flat():
    prnu, shading = camera()
    return flat_samples(prnu, shading)


def test_flat_of_the_wrong_width(tmp_path):
    e = refused(tmp_path, good_flat(), pixels=PIXELS + 8)
    assert e.path.endswith("flat.png") and "width is 200 px" in e.problem
    assert "flat" in e.fix


def test_dark_of_the_wrong_width(tmp_path):
    dark = np.full((8, PIXELS - 1), 50, np.uint16)
    e = refused(tmp_path, good_flat(), dark)
    assert e.path.endswith("dark.png") and "width is 199 px" in e.problem


def test_saturated_flat(tmp_path):
    prnu, shading = camera()
    e = refused(tmp_path, flat_samples(prnu, shading, white=1.2))
    assert e.path.endswith("flat.png") and "saturated" in e.problem


def test_black_flat(tmp_path):
    prnu, shading = camera()
    e = refused(tmp_path, flat_samples(prnu, shading, white=0.02))
    assert e.path.endswith("flat.png") and "black" in e.problem


def test_dark_brighter_than_the_flat(tmp_path):
    prnu, shading = camera()
    dim = flat_samples(prnu, shading, white=0.3)
    e = refused(tmp_path, dim, good_flat())  # swapped by mistake, say
    assert e.path.endswith("dark.png") and "brighter than flat.png" in e.problem


def test_dark_that_is_not_dark(tmp_path):
    prnu, shading = camera()
    e = refused(tmp_path, good_flat(), flat_samples(prnu, shading, white=0.5))
    assert e.path.endswith("dark.png") and "not dark" in e.problem


def test_dark_as_bright_as_the_flat_at_many_pixels(tmp_path):
    flat = good_flat()
    dark = np.full_like(flat, 40 * 16)
    dark[:, 37:47] = flat[:, 37:47].max()  # 5 % of the pixels
    e = refused(tmp_path, flat, dark)
    assert e.path.endswith("dark.png") and "at 10 of 200 pixels (first at u = 37" in e.problem


def test_flat_with_a_hole_is_refused(tmp_path):
    flat = good_flat()
    flat[:, 150:160] = 16  # a dark blot over 5 % of the view
    e = refused(tmp_path, flat)
    assert e.path.endswith("flat.png") and "dark at 10 of 200 pixels" in e.problem


def test_a_dead_pixel_is_corrected_for_shading_only():
    prnu, shading = camera()
    flat = flat_samples(prnu, shading)
    flat[:, 120] = 0  # dead in the flat (and in every capture)
    ff = FlatField.from_samples(flat)
    assert ff.dead_pixels == (120,)
    assert np.all(np.isfinite(ff.gain))
    assert ff.gain[120] == pytest.approx(ff.scale / (0.7 * shading[120]), rel=0.05)


def test_the_striped_board_is_not_a_flat(tmp_path):
    prnu, shading = camera()
    edges = np.arange(12.5, PIXELS, 25.0)  # the board's stripes, 25 px segments
    reflectance = np.where(np.arange(edges.size + 1) % 2 == 0, 1.0, 0.06)
    board = render_stripe(np.tile(edges, (4, 1)), reflectance, 0.7 * shading, 0.9, PIXELS)
    e = refused(tmp_path, np.rint(board * prnu * 65535).astype(np.uint16))
    assert "does not look like a flat field" in e.problem and "step edges" in e.problem


def test_a_textured_target_is_not_a_flat(tmp_path):
    texture = 1 + np.random.default_rng(14).normal(0, 0.1, PIXELS)  # 10 %, no steps
    flat = np.rint(np.broadcast_to(0.6 * texture, (4, PIXELS)) * 65535).astype(np.uint16)
    e = refused(tmp_path, flat)
    assert "varies by" in e.problem and "PRNU" in e.problem


@pytest.mark.parametrize("prnu_pct", [0.5, 2.0, 3.0])
def test_flats_of_real_cameras_pass(prnu_pct):
    prnu, shading = camera(prnu_pct=prnu_pct)
    one_row = flat_samples(prnu, shading, rows=1)  # one noisy row: shot noise 1.2-1.7 %
    ff = FlatField.from_samples(one_row)
    expected = np.sqrt(np.mean((prnu_pct / 100) ** 2 + 1 / (0.7 * shading * FULL_WELL)))
    assert ff.pixel_variation == pytest.approx(expected, rel=0.25)
    assert to_linear(one_row).max() < 0.99
