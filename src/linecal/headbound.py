"""The closed-form bound of the bias a pan_over_tilt head leaves where session.yaml
states none: the answer of record's fallback where neither that head's fit nor its
refit gives a result (issue 22).

    bound = HeadBound.from_tilts(obs["tilt_deg"])   # the logged tilts alone
    bound.to_dict()                                 # mrcal.yaml's unstated_head_bound
    bound.bias_px(fx_px, u0_px, pixels)             # {fx, u0: px} to widen an answer by

A fit of the paper's plane reads `fx cos(tau)` per stripe on such a head
(docs/method.md "The head"; `k1 cos^2(tau)`, `k2 cos^4(tau)`; u0 unchanged for a
camera on the axis), tau the stripe's tilt reading plus the reading's zero and the
camera's pitch, which nobody states: one fx over every stripe lies between
`fx cos(tau_max)` and `fx`, so `fx (1 - cos(tau_max))` bounds its bias, tau_max the
largest |logged tilt| plus TILT_ZERO_DEG. The per-stripe scale moves a pixel u by
at most `(1 - cos(tau_max)) |u - u0|`, so the farthest pixel of the row from u0
bounds the u0 share. A bound for the paper's method, whose plane has no projection
centre's offset to trade: a fit that frees the offset takes the cone along its weak
fx-c_z direction, several times further (docs/benchmarks/accuracy.md, region
head-unstated), so recommend does not take it for the fit's answer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# the tilt reading's zero plus the camera's pitch on its platform (deg), unstated where
# no head is: a fraction of a degree each (issue 22), taken together as at most this
TILT_ZERO_DEG = 1.5


@dataclass(frozen=True)
class HeadBound:
    """tilt_max_deg: the largest |logged tilt| plus TILT_ZERO_DEG; fx_ratio: 1 - cos of it."""

    tilt_max_deg: float
    fx_ratio: float

    @classmethod
    def from_tilts(cls, tilt_deg) -> HeadBound:
        tau = float(np.max(np.abs(np.asarray(tilt_deg, dtype=float)))) + TILT_ZERO_DEG
        return cls(tau, 1.0 - math.cos(math.radians(tau)))

    def to_dict(self) -> dict:
        return {"tilt_max_deg": self.tilt_max_deg, "fx_ratio": self.fx_ratio}

    def bias_px(self, fx_px: float, u0_px: float, pixels: int) -> dict:
        """{fx, u0: px}: fx (1 - cos tau_max), and (1 - cos tau_max) times the row's
        farthest pixel from u0 (module docstring)."""
        far = max(abs(float(u0_px)), abs(pixels - 1.0 - float(u0_px)))
        return {"fx": self.fx_ratio * abs(float(fx_px)), "u0": self.fx_ratio * far}

    def describe(self) -> str:
        """The bound as a reason states it."""
        return (
            f"the closed-form bound of the logged tilts: fx (1 - cos tau_max), tau_max "
            f"{self.tilt_max_deg:.3g} deg (the largest |tilt| plus {TILT_ZERO_DEG:g} deg for "
            "the reading's zero and the camera's pitch), and that scale of the row's "
            "farthest pixel from u0 for u0"
        )
