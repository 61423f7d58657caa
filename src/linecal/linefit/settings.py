"""The fit's settings and the decisions it takes from them alone.

    s = FitSettings.from_mapping(config["mrcal_fit"])   # ValueError on a bad key or value
    sigma = pan_error_sigma_rad(accuracy_deg, s)        # None: no per-capture pan errors
    on = estimates_shapes(s, meta)                      # the smooth error's amplitudes fitted?
    s = for_session(s, meta)                            # that decision taken (true / false)

The workflow's `mrcal_fit` config block comes in through `FitSettings.from_mapping`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

from linecal import lensmodel as lm
from linecal.head import Head

# name -> (number of intrinsics, {distortion coefficient: index in the mrcal vector}) of
# every supported lens model (`lensmodel.describe`)
LENSMODELS = {
    name: (lm.describe(name).n_intrinsics, lm.describe(name).distortion_index())
    for name in lm.SUPPORTED
}
# Which candidate goes first when the data cannot fix a direction (declared in lensmodel)
HOLD_PRIORITY, NEVER_HELD = lm.HOLD_PRIORITY, lm.NEVER_HELD


@dataclass(frozen=True)
class FitSettings:
    """Knobs of the fit (the workflow's `mrcal_fit` config block)."""

    lensmodel: str = lm.DEFAULT
    turntable_periods_deg: tuple[float, ...] = ()
    outlier_k: float = 5.0  # reject |residual| > k sigma (robust sigma: MAD)
    max_outlier_rounds: int = 6
    min_edge_observations: int = 3  # edges seen fewer times are not used
    fit_axis_offset_z: str = "auto"  # auto (held if unobservable) | fit | hold
    fit_axis_offset_x: str = "auto"
    pan_noise: str = "auto"  # auto: per-capture pan errors when accuracy_deg is stated | none
    # smooth systematic turntable errors in the stated sigmas (`fit.systematic_pan_sigma`):
    # Legendre shapes P1..Pn of accuracy_deg over the sweep; 0: the error is random per capture
    systematic_pan_shapes: int = 3
    # estimate those shapes' amplitudes with their prior N(0, accuracy_deg) after stage A
    # (in the covariance, out of the allowance: `Problem.n_shapes`); false: the allowance;
    # auto: on where session.yaml states a pan_over_tilt head (`estimates_shapes`)
    systematic_pan_estimate: bool | str = "auto"
    # the shapes' jump where they may flip stage B0's psi_s decision (`fit._psi_flip_responses`)
    systematic_psi_flip: bool = False
    psi_prior_deg: float = 10.0  # the board's common yaw vs. facing its edges (Section 3.2)
    psi_stripe_sigma_deg: float = 0.5  # each stripe's normal vs. the common yaw
    # free psi_s where c differs from 0 by more sigmas (the data's noise and the systematic
    # allowance's shapes: `observability.offset_significance`)
    psi_free_offset_sigmas: float = 3.0
    # plausible ranges for the observability check
    range_fx_rel: float = 0.05
    range_u0_rel: float = 0.05  # of the sensor length
    range_distortion: float = 0.5
    range_offset_rel: float = 0.05  # c_z (along the optical axis), of board.distance_mm
    range_offset_x_mm: float = 5.0  # c_x (sideways): a lens mount centred on the pan axis
    range_turntable_deg: float = 0.01
    band_points: int = 50
    max_iterations: int = 30  # Levenberg-Marquardt iterations per stage-B solve
    max_nfev: int = 100  # least_squares evaluations (`solvers.trf`)
    stage_a_max_observations: int = 60_000  # stage A fits every n-th capture beyond this
    # the global search over the board yaw (`search`), where psi_s is free (elsewhere the
    # yaw has no effect worth searching): auto where the data fix the common yaw of the
    # stripes worse than search_yaw_sigma_deg, always, or never
    global_search: str = "auto"  # auto | always | never
    search_yaw_sigma_deg: float = 0.5
    search_yaw_range_deg: float = 10.0  # the grid spans +- this about the start
    search_yaw_points: int = 11
    search_max_observations: int = 40_000  # every n-th capture beyond this
    search_polish_chi2: float = 25.0  # stage B polishes the profile's minima this close
    search_polish_max: int = 3
    # the split-half cross-validation (`crossval`): odd against even stripes
    cross_validation: bool = True
    cv_threshold_sigma: float = 3.0  # flagged where the halves differ by more
    cv_points: int = 101  # pixels across the sensor where the projections are compared
    # a mount's joint fit (`mount`): each session's stated board.distance_mm is a prior
    mount_distance_sigma_mm: float = 5.0
    # ... and ties each session's bearings and distance to board.layout_mm (`board`)
    use_board_layout: bool = True
    board_layout_sigma_mm: float = 0.01  # each printed edge position, 1-sigma
    # tilts logged differently per stripe, no turntable.head stated (`linecal.head`): widen
    # (the bias a pan_over_tilt head would leave, `fit.unstated_head_bias`, which the
    # answer of record is widened by) | warn (the paper's plane, as in revision 2)
    unstated_head: str = "widen"

    @classmethod
    def from_mapping(cls, values: Mapping | None) -> FitSettings:
        """Settings from a config mapping; unknown keys raise ValueError."""
        values = dict(values or {})
        unknown = sorted(set(values) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown mrcal_fit setting(s): {', '.join(unknown)}")
        if "turntable_periods_deg" in values:
            values["turntable_periods_deg"] = tuple(
                float(v) for v in values["turntable_periods_deg"] or ()
            )
        s = cls(**values)
        if s.lensmodel not in LENSMODELS:
            raise ValueError(f"lensmodel {s.lensmodel!r}: use one of {', '.join(LENSMODELS)}")
        for name in ("fit_axis_offset_z", "fit_axis_offset_x"):
            if getattr(s, name) not in ("auto", "fit", "hold"):
                raise ValueError(f"{name} must be auto, fit or hold")
        if s.global_search not in ("auto", "always", "never"):
            raise ValueError("global_search must be auto, always or never")
        if s.search_yaw_points < 1 or s.cv_points < 2:
            raise ValueError("search_yaw_points must be >= 1 and cv_points >= 2")
        if s.pan_noise not in ("auto", "none"):
            raise ValueError("pan_noise must be auto or none")
        if not isinstance(s.systematic_pan_estimate, bool) and s.systematic_pan_estimate != "auto":
            raise ValueError(
                f"systematic_pan_estimate is {s.systematic_pan_estimate!r}: use auto, true or false"
            )
        if s.unstated_head not in ("warn", "widen"):
            raise ValueError("unstated_head must be warn or widen")
        if any(p <= 0 for p in s.turntable_periods_deg):
            raise ValueError("turntable_periods_deg must be positive")
        return s


def pan_error_sigma_rad(accuracy_deg: float | None, settings: FitSettings) -> float | None:
    """Prior sigma (rad) of the per-capture pan errors delta_k, or None: not modelled.

    The one decision "per-capture pan noise on?" of the fit and of its bound:
    on when the session states turntable.accuracy_deg and pan_noise is auto.
    """
    if accuracy_deg is not None and settings.pan_noise == "auto":
        return math.radians(accuracy_deg)
    return None


def estimates_shapes(settings: FitSettings, meta: Mapping) -> bool:
    """Does the fit of session `meta` (session.yaml) estimate the smooth turntable error's
    Legendre amplitudes (mrcal_fit systematic_pan_estimate), where it states
    turntable.accuracy_deg (`Problem.from_session`)?

    The one decision of the session fit, the mount's sessions, the bound and the planner:
    true or false as set; auto on where session.yaml states turntable.head: pan_over_tilt
    (the head's model, data contract revision 3: docs/benchmarks/accuracy.md "The smooth
    error's amplitudes estimated"), off elsewhere (format-1 and revision-2 sessions, and a
    tilt_over_pan head's, the paper's plane, fitted as before).
    """
    if isinstance(settings.systematic_pan_estimate, bool):
        return settings.systematic_pan_estimate
    return Head.from_meta(meta).cone


def for_session(settings: FitSettings, meta: Mapping) -> FitSettings:
    """`settings` with systematic_pan_estimate decided for session `meta` (`estimates_shapes`):
    what a fit of the same edges under another hypothesis of its head keeps
    (`fit.unstated_head_cone_fit`, `mount.with_unstated_head_mount`: the plane's decision)."""
    return replace(settings, systematic_pan_estimate=estimates_shapes(settings, meta))
