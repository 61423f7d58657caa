"""Flat-field (shading) correction of line captures (docs/session-format.md, revision 2).

    ff = FlatField.from_files("flat.png", "dark.png", pixels)  # dark_png may be None
    block = ff.correct(linear_block)   # (rows, pixels) float32, one block of rows at a time
    ff.summary()                       # what was applied, for provenance

Every capture is corrected per pixel as (capture - dark) / (flat - dark), the
rows of flat.png and of dark.png each averaged (dark = 0 without dark.png).
This removes the sensor's fixed gain pattern (PRNU), dust and lens shading,
which would otherwise shift every edge crossing measured on the same pixels by
the same amount (in the paper's method, a bias of u0).

Samples are linear, in units of full scale (PNG value / (2**bits - 1), as
`linecal.render.to_linear`). The ratio is multiplied by the flat's white level
`scale`, the peak of its smoothed shading profile: a corrected white stays at
the raw white level where the lens is brightest and is raised elsewhere, and a
corrected sample is never much below the raw one, so the edge stage's
saturation and contrast thresholds (in full scale) keep their meaning.

A flat that cannot serve is refused with a LinecalError naming the file: one
with samples at full scale (saturated), one too dark to divide by (black), a
dark brighter than the flat, more than 2 % of the pixels dead (below 10 % of
the shading around them, or the dark as bright as the flat there), and one
that does not look like a flat: strong step edges (the striped board in view)
or a pixel-to-pixel variation far beyond PRNU and lens shading. A few dead
pixels are corrected for the lens shading only (`dead_pixels`): dividing by
their near-zero flat would blow up their noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from linecal.errors import LinecalError
from linecal.pngfile import DARK_PNG, FLAT_PNG, read_png_samples

SATURATION_LEVEL = 0.99  # samples at or above this fraction of full scale are saturated
SATURATED_FRACTION = 0.001  # saturated flat samples allowed (hot pixels)
MIN_FLAT_LEVEL = 0.05  # median of flat - dark, full scale
MAX_DARK_RATIO = 0.5  # median dark over median flat: above it, not a dark capture
SHADING_SIGMA_FRACTION = 1 / 50  # smoothing of the shading profile, x pixels (at least 8 px)
STEP_DEVIATION = 0.25  # |flat / shading - 1| above this is structure, not shading
MAX_STEP_FRACTION = 0.02  # of the pixels
DEAD_FRACTION = 0.1  # a pixel whose flat - dark is below this x its shading is dead
MAX_PIXEL_VARIATION = 0.05  # robust 1-sigma of flat / shading - 1 (PRNU is ~0.5-2 %)

_FLAT_FIX = (
    "capture a uniformly lit, featureless white target filling the whole view "
    "(defocused if need be), through the lens and at the exposure of the captures"
)


@dataclass(frozen=True, eq=False)
class FlatField:
    """Per-pixel correction corrected = (capture - dark) * gain, gain = scale / (flat - dark)."""

    gain: np.ndarray  # (pixels,) float32
    dark: np.ndarray  # (pixels,) float32, full scale; zeros without dark.png
    scale: float  # corrected white level: the peak of the smoothed flat - dark, full scale
    flat_rows: int
    dark_rows: int  # 0 without dark.png
    pixel_variation: float  # robust 1-sigma of (flat - dark) / shading - 1 (PRNU + noise)
    shading_min: float  # lowest of the smoothed shading over its peak
    dead_pixels: tuple[int, ...] = ()  # corrected for shading only (no gain of their own)
    files: tuple[Path, ...] = ()  # flat.png[, dark.png]

    @property
    def pixels(self) -> int:
        return int(self.gain.size)

    @classmethod
    def from_files(cls, flat_png, dark_png, pixels: int) -> FlatField:
        """Read flat.png (and dark.png unless None), check and average them."""
        flat = read_png_samples(flat_png, pixels, FLAT_PNG)
        dark = None
        if dark_png is not None:
            dark = read_png_samples(dark_png, pixels, DARK_PNG)
        return cls.from_samples(flat, dark, flat_png, dark_png)

    @classmethod
    def from_samples(cls, flat, dark=None, flat_path=None, dark_path=None) -> FlatField:
        """From PNG samples (rows, pixels) uint8/uint16 of the flat and (optionally) the dark."""
        flat_level = _row_mean(flat)
        clipped = flat >= SATURATION_LEVEL * np.iinfo(flat.dtype).max
        at_full = np.count_nonzero(clipped)
        if at_full > SATURATED_FRACTION * flat.size:
            raise LinecalError(
                flat_path,
                f"saturated: {100 * at_full / flat.size:.2g} % of its samples are at full "
                f"scale ({np.count_nonzero(np.any(clipped, axis=0))} pixels reach it)",
                "dim the light on the white target until its brightest pixels stay below "
                "full scale (about 70-80 %); keep the lens, focus and exposure of the captures",
            )
        dark_level = np.zeros_like(flat_level) if dark is None else _row_mean(dark)
        if dark is not None:
            _check_dark(flat_level, dark_level, flat_path, dark_path)
        signal = flat_level - dark_level
        level = float(np.median(signal))
        if level < MIN_FLAT_LEVEL:
            above = " above the dark" if dark is not None else ""
            raise LinecalError(
                flat_path,
                f"black: its median level is {level:.3f} of full scale{above}, below "
                f"{MIN_FLAT_LEVEL}",
                "uncap the lens and light the white target evenly; aim for 50-80 % of full scale",
            )
        shading = smooth_shading(signal)
        dead = (signal <= 0) | (signal < DEAD_FRACTION * shading)
        if np.mean(dead) > MAX_STEP_FRACTION or np.any(shading[dead] <= 0):
            _refuse_dead_pixels(
                dead, flat_level, dark_level, flat_path, dark_path, dark is not None
            )
        if np.any(dead):  # the shading without the dead pixels pulling it down
            shading = smooth_shading(np.where(dead, shading, signal))
        variation = _check_looks_flat(signal[~dead] / shading[~dead] - 1.0, flat_path)
        scale = float(shading.max())
        files = tuple(Path(p) for p in (flat_path, dark_path) if p is not None)
        return cls(
            gain=(scale / np.where(dead, shading, signal)).astype(np.float32),
            dark=dark_level.astype(np.float32),
            scale=scale,
            flat_rows=int(flat.shape[0]),
            dark_rows=0 if dark is None else int(dark.shape[0]),
            pixel_variation=variation,
            shading_min=float(shading.min() / scale),
            dead_pixels=tuple(int(j) for j in np.flatnonzero(dead)),
            files=files,
        )

    def correct(self, linear_block) -> np.ndarray:
        """(capture - dark) * gain of a block (rows, pixels) or one row (pixels,) of
        linear samples (full scale), as float32; the input is left unchanged."""
        block = np.asarray(linear_block)
        if block.ndim not in (1, 2) or block.shape[-1] != self.pixels:
            raise ValueError(f"captures of shape {block.shape}, flat field of {self.pixels} px")
        out = block.astype(np.float32)
        if self.dark_rows:
            out -= self.dark
        out *= self.gain
        return out

    def summary(self) -> dict:
        """What the correction is, in plain values (for provenance and logs)."""
        return {
            "dead_pixels": list(self.dead_pixels),
            "files": [p.name for p in self.files],
            "flat_rows": self.flat_rows,
            "dark_rows": self.dark_rows,
            "white_level": self.scale,
            "dark_level": float(np.median(self.dark)),
            "pixel_variation_pct": 100 * self.pixel_variation,
            "shading_min": self.shading_min,
            "gain_range": [float(self.gain.min()), float(self.gain.max())],
        }


def smooth_shading(signal: np.ndarray) -> np.ndarray:
    """The lens shading of a flat profile: a Gaussian of pixels / 50 px (at least 8),
    the ends extended by odd reflection so that a slope there is kept, not flattened."""
    from scipy.ndimage import gaussian_filter1d  # here: scipy for the jobs that read flats

    sigma = max(8.0, SHADING_SIGMA_FRACTION * signal.size)
    pad = min(int(4 * sigma), signal.size - 1)
    padded = np.pad(signal, pad, mode="reflect", reflect_type="odd")
    return gaussian_filter1d(padded, sigma, mode="nearest")[pad : pad + signal.size]


def _row_mean(samples: np.ndarray) -> np.ndarray:
    """Per-pixel mean over the rows, linear full scale (float64)."""
    if samples.ndim != 2 or samples.dtype not in (np.uint8, np.uint16):
        raise ValueError("flat/dark samples must be a (rows, pixels) uint8 or uint16 array")
    return samples.mean(axis=0, dtype=np.float64) / np.iinfo(samples.dtype).max


def _check_dark(flat_level, dark_level, flat_path, dark_path) -> None:
    """Refuse a dark that is not one: as bright as the flat (files swapped?) or nearly."""
    f, d = float(np.median(flat_level)), float(np.median(dark_level))
    if d < MAX_DARK_RATIO * f or d < MIN_FLAT_LEVEL:  # a dark offset, or both black
        return
    name = Path(flat_path).name if flat_path is not None else "the flat"
    problem = (
        f"brighter than {name} (median level {d:.3f} against {f:.3f} of full scale)"
        if d >= f
        else f"not dark: its median level {d:.3f} of full scale is {d / f:.0%} of the flat's"
    )
    raise LinecalError(
        dark_path,
        problem,
        "capture dark.png with the lens capped, at the exposure of the captures "
        "(are flat.png and dark.png swapped?)",
    )


def _refuse_dead_pixels(dead, flat_level, dark_level, flat_path, dark_path, has_dark) -> None:
    """Too many pixels to correct: the dark as bright as the flat there, or the flat dark."""
    bad = np.flatnonzero(dead)
    j = int(bad[0])
    above = np.flatnonzero(dark_level[bad] >= flat_level[bad]) if has_dark else []
    if len(above):
        k = int(bad[above[0]])
        raise LinecalError(
            dark_path,
            f"as bright as the flat or brighter at {len(above)} of {dead.size} pixels (first "
            f"at u = {k}: dark {dark_level[k]:.3f}, flat {flat_level[k]:.3f} of full scale)",
            "capture both at the exposure of the captures: flat.png of the lit white "
            "target, dark.png with the lens capped",
        )
    raise LinecalError(
        flat_path,
        f"dark at {bad.size} of {dead.size} pixels (below {DEAD_FRACTION:.0%} of the shading "
        f"around them; first at u = {j}, {flat_level[j] - dark_level[j]:.3f} of full scale)",
        "clean the white target and the lens, and make the target fill the whole view",
    )


def _check_looks_flat(relative: np.ndarray, flat_path) -> float:
    """Robust 1-sigma of the flat around its smooth shading; refuse structure."""
    steps = float(np.mean(np.abs(relative) > STEP_DEVIATION))
    if steps > MAX_STEP_FRACTION:
        raise LinecalError(
            flat_path,
            f"does not look like a flat field: {100 * steps:.0f} % of its pixels differ from "
            f"its smooth shading by more than {STEP_DEVIATION:.0%} (step edges: the striped "
            "board or another object in view?)",
            _FLAT_FIX,
        )
    variation = float(1.4826 * np.median(np.abs(relative - np.median(relative))))
    if variation > MAX_PIXEL_VARIATION:
        raise LinecalError(
            flat_path,
            f"does not look like a flat field: it varies by {variation:.1%} (robust 1-sigma) "
            "from pixel to pixel around its smooth shading, far beyond a sensor's PRNU "
            "(about 1 %)",
            _FLAT_FIX,
        )
    return variation
