"""Section 3.3's verdict, before a run and after it (linecal-check and the certificate).

    a = assess(6.0, 3.2, 1436, 717.5, 0.0129)                      # before a run: nominal
    a = assess(6.0, 3.2, 1436, 717.5, 0.0129, cal.applicability)   # after: the fitted one
    a.of_record["ok"], a.uses, a.verdicts_differ, a.nominal["beta_deg"]

beta = field of view / pixels (paper.applicability) must exceed the turntable step
alpha. Before a run only the nominal focal length is known: fx = f / pixel pitch,
u0 = u_m (`linecal-check`). After it, the fx and u0 of the paper's solve (solve_paper's
applicability block, carried into calibration.yaml; its fx_from says "paper", or
"nominal focal length" when the solve has no result) give the verdict of record, and
the nominal one is shown beside it where the two verdicts differ.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from linecal import paper

NOMINAL = "nominal focal length"  # solve_paper's fx_from when its solve has no result


@dataclass(frozen=True)
class Applicability:
    """Section 3.3 from the nominal focal length, and (after a run) from the fit."""

    nominal: dict  # paper.applicability with fx = f / pitch, u0 = u_m; fx_px, fx_from
    fitted: dict | None = None  # calibration.yaml's applicability block; None before a run

    @property
    def of_record(self) -> dict:
        """The fitted verdict after a run, the nominal one before it."""
        return self.nominal if self.fitted is None else self.fitted

    @property
    def uses(self) -> str:
        """What the verdict of record takes fx from ("paper" or NOMINAL)."""
        return str(self.of_record.get("fx_from", "paper"))

    @property
    def verdicts_differ(self) -> bool:
        """Whether the nominal and the fitted focal length give opposite verdicts."""
        return self.fitted is not None and bool(self.fitted["ok"]) != bool(self.nominal["ok"])


def assess(
    nominal_focal_length_mm: float,
    pixel_pitch_um: float,
    pixels: int,
    u_m_px: float,
    step_deg: float,
    fitted: Mapping | None = None,
) -> Applicability:
    """Section 3.3 of a session from its session.yaml numbers (and `fitted`, the
    applicability block of its calibration.yaml, after a run)."""
    fx_px = float(nominal_focal_length_mm) * 1e3 / float(pixel_pitch_um)
    nominal = paper.applicability(fx_px, float(u_m_px), int(pixels), float(step_deg))
    nominal |= {"fx_px": fx_px, "fx_from": NOMINAL}
    return Applicability(nominal, dict(fitted) if fitted is not None else None)
