"""The answer of record of a session: which method's result a reader should use, and why.

    rec = recommend(parse_calibration(doc, path))   # a Calibration without `recommended`
    rec.method, rec.reason, rec.flags               # "mrcal" | "paper" | "none"
    rec.to_dict()                                   # calibration.yaml's `recommended:` block

The rule (issue 11.5, made never confidently wrong by issue 20):
- mrcal, the generalised fit, when it converged and its split-half
  cross-validation (odd against even stripes, when it ran) is within 3 sigma:
  it models the projection-centre offset and the pan errors the paper's method
  assumes away;
- when the fit converged but its halves disagree: the paper's method only if it
  converged within Section 3.3's range and agrees with the fit (within
  linecal.crosscheck's 3 sigma, so no offset, yaw or gear error sets them
  apart), its sigmas widened to cover its difference from the fit; else the
  fit, its fx and u0 sigmas widened to cover its halves' difference;
- when the fit has no result: the paper's method when it converged within
  Section 3.3's range (the only witness: flagged), its sigmas widened by fx x
  PAPER_OFFSET_SIGMA_MM / D (D: board.distance_mm; without it fx x
  PAPER_OFFSET_RATIO) for the offset it assumes away;
- else none: a result exists but no method is trustworthy (the blocks stay in
  calibration.yaml, the reason says what is wrong).
A widened sigma is sqrt(sigma^2 + d^2), d the difference it covers: a fallback
never states a sigma that its own evidence contradicts. Where the logged tilt
differs between stripes and session.yaml states no turntable.head (linecal.head's
warning), the answer's fx and u0 sigmas, whichever method gave it, are widened the
same way by the bias a pan_over_tilt head would leave: the answer's distance from
the cone's model refitted on the same edges (mrcal's `unstated_head_cone_px`, which
the fit reports whether it converged or not; `unstated_head_bias`). Where neither
that head's fit nor its refit gave a result, the paper's result is widened by the
closed-form bound of the logged tilts (mrcal's `unstated_head_bound`,
`linecal.headbound`) and the fit's is not used, the plane that frees the offset
taking the cone further than that bound (`_bounded`): the paper's answer, or none.
`flags` lists everything a reader must see whatever the choice: a method
without a result, a lens outside Section 3.3's range, the methods differing
(linecal.crosscheck, > 3 sigma), the split halves disagreeing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from linecal import crosscheck
from linecal import lensmodel as lm
from linecal.record import Calibration

VALUE_KEYS = ("fx_px", "fx_sigma_px", "u0_px", "u0_sigma_px")
# The paper's model has no term for the projection centre's offset c from the pan axis,
# which biases its fx by about fx c_z / D and its u0 by about fx c_x / D: where no fit
# measured c, a few mm (docs/method.md) are taken as one sigma of it.
PAPER_OFFSET_SIGMA_MM = 5.0
PAPER_OFFSET_RATIO = 0.005  # c / D where the session states no board distance (5 mm at 1 m)


@dataclass(frozen=True)
class Recommendation:
    """The recommended method, its values (a copy of its block's) and what to look at."""

    method: str  # mrcal | paper | none
    reason: str
    values: dict  # lensmodel, fx_px, fx_sigma_px, u0_px, u0_sigma_px, k1, k2, ..., k1_sigma, ...
    flags: list[str] = field(default_factory=list)
    model_lensmodel: str = lm.EQ15_LENSMODEL  # camera.cameramodel's
    model_intrinsics: tuple[float, ...] = ()
    model_note: str = ""

    def to_dict(self) -> dict:
        return {"method": self.method, "reason": self.reason, **self.values, "flags": self.flags}


def _copy(block: dict, lensmodel: str) -> dict:
    """The block's values and 1-sigma, in the recommended block's order: the distortion
    coefficients `lensmodel` frees (`lensmodel.describe`), as present."""
    out = {"lensmodel": lensmodel, **{k: block.get(k) for k in VALUE_KEYS}}
    ks = [k for k in lm.describe(lensmodel).distortion if k in block]
    out |= {k: block[k] for k in ks}
    out |= {f"{k}_sigma": block.get(f"{k}_sigma") for k in ks}
    return out


def paper_intrinsics(p: dict) -> tuple[float, ...]:
    """The paper's fx, u0, k1, k2 as LENSMODEL_OPENCV4 intrinsics (fy = fx, cy = 0, p = 0)."""
    return lm.describe(lm.EQ15_LENSMODEL).intrinsics(p)


def _flags(cal: Calibration, row: dict) -> list[str]:
    flags = []
    if not cal.converged:
        flags.append(f"the paper's method gave no result: {cal.paper.get('message', '')}")
    if cal.mrcal is None:
        flags.append(f"the generalised fit gave no result: {cal.mrcal_message}")
    appl = cal.applicability
    if appl and appl.get("ok") is False:
        flags.append(
            f"outside Section 3.3's range: beta {appl['beta_deg']:.5f} deg <= alpha "
            f"{appl['alpha_deg']:.5f} deg (the paper's method makes no claim there)"
        )
    if crosscheck.differs(row):
        flags.append(
            f"the two methods differ by {crosscheck.worst_sigma(row):.1f} sigma: "
            f"{crosscheck.likely_cause(cal.mrcal)}"
        )
    if row["cv_ok"] is False:
        flags.append(
            f"split halves disagree by {row['cv_worst_sigma']:.1f} sigma (odd against even "
            "stripes): the fit may sit in a wrong minimum"
        )
    return flags


def _fit_state(cal: Calibration, row: dict) -> tuple[bool, str]:
    """(whether the generalised fit is the answer, what is said of it)."""
    if cal.mrcal is None:
        return False, f"the generalised fit gave no result ({cal.mrcal_message})"
    if row["cv_ok"] is False:
        return (
            False,
            f"the generalised fit's split halves disagree by {row['cv_worst_sigma']:.1f} sigma",
        )
    cv = (
        f", its split halves agree within {row['cv_worst_sigma']:.1f} sigma" if row["cv_ok"] else ""
    )
    return True, f"the generalised fit converged{cv}"


def _agreement(row: dict) -> str:
    w = crosscheck.worst_sigma(row)
    if not math.isfinite(w):
        return ""
    return (
        f"; the paper's method differs by {w:.1f} sigma"
        if w > crosscheck.LIMIT_SIGMA
        else f"; the paper's method agrees within {w:.1f} sigma"
    )


def _widened(values: dict, differences: dict) -> dict:
    """values with each `<q>_sigma_px` widened to sqrt(sigma^2 + d^2), d = differences[q]."""
    out = dict(values)
    for q, d in differences.items():
        key = f"{q}_sigma_px"
        out[key] = math.hypot(float(out[key]), float(d))
    return out


def _halves_difference(cal: Calibration) -> dict | None:
    """|fx_a - fx_b|, |u0_a - u0_b| of the fit's split halves (None unless both finite)."""
    cv = crosscheck.cross_validation(cal.mrcal)
    halves = (cv or {}).get("halves") or []
    if len(halves) != 2:
        return None
    try:
        d = {
            q: abs(float(halves[0][f"{q}_px"]) - float(halves[1][f"{q}_px"])) for q in ("fx", "u0")
        }
    except (KeyError, TypeError, ValueError):
        return None
    return d if all(math.isfinite(v) for v in d.values()) else None


def _sigma_note(m: dict) -> str:
    """What the fit's stated fx, u0 sigmas carry beyond its covariance (held globals, a
    smooth systematic turntable error), when they carry anything."""
    held = m.get("held_sigma_px") or {}
    free = (m.get("fx_sigma_free_px"), m.get("u0_sigma_free_px"))
    if not (held.get("fx") or held.get("u0")) or None in free:
        return ""
    return (
        f"; its sigmas carry {held.get('fx', 0.0):.3g} px (fx) and {held.get('u0', 0.0):.3g} px "
        "(u0) for what the fit holds and a smooth turntable error of turntable.accuracy_deg "
        f"(the covariance alone: {free[0]:.3g}, {free[1]:.3g} px)"
    )


def recommend(cal: Calibration) -> Recommendation:
    """The answer of record of one session (module docstring), its fx and u0 sigmas
    widened by the bias a pan_over_tilt head that session.yaml does not state would
    leave (`unstated_head_bias`), where the logged tilt differs between stripes and no
    turntable.head is stated."""
    rec = _recommend(cal)
    bias = unstated_head_bias(cal, rec)
    if not bias:  # with the cone's values measured: `rec` is none (or a block before them)
        measured = cal.unstated_head_cone_px or (cal.mrcal or {}).get("unstated_head_px")
        return rec if measured or cal.unstated_head_bound is None else _bounded(cal, rec)
    reason = (
        f"{rec.reason}; its fx and u0 sigmas widened by {bias['fx']:.3g} px and "
        f"{bias['u0']:.3g} px, the bias a pan_over_tilt head would leave (its distance from "
        "that head's model refitted on the same edges: the tilt logged in turntable.vnl "
        "differs between stripes, session.yaml states no turntable.head)"
    )
    values = _widened(rec.values, bias)
    note = f"{rec.method}: {reason}"
    return replace(rec, reason=reason, values=values, model_note=note)


def unstated_head_bias(cal: Calibration, rec: Recommendation) -> dict | None:
    """{fx, u0: px} the answer `rec` may be off on a pan_over_tilt head that session.yaml
    does not state: |its value - the cone's| (mrcal's `unstated_head_cone_px`,
    `linefit.fit.unstated_head_cone`), for the fit's answer, the paper's as a fallback,
    after a fit that did not converge too; without the cone's values (an mrcal.yaml
    before them) the fit's `unstated_head_px` for the fit's answer; else None."""
    if rec.method == "none":
        return None
    cone = cal.unstated_head_cone_px
    if cone:
        return {q: abs(float(rec.values[f"{q}_px"]) - cone[q]) for q in ("fx", "u0")}
    bias = (cal.mrcal or {}).get("unstated_head_px") if rec.method == "mrcal" else None
    return {q: float(bias[q]) for q in ("fx", "u0")} if bias else None


UNBOUNDED = (
    "none usable: its bias on a pan_over_tilt head that session.yaml does not state has no "
    "bound (neither that head's fit nor its refit gave a result, and the closed-form bound "
    "of the tilts does not hold for a fit that frees the projection centre's offset)"
)


def _bounded(cal: Calibration, rec: Recommendation) -> Recommendation:
    """The answer of record where the logged tilt differs between stripes, no
    turntable.head is stated and neither the cone's fit nor its refit gave a result
    (no `unstated_head_bias`): the paper's result widened by the closed-form bound of
    the tilts (mrcal.yaml's unstated_head_bound, `linecal.headbound`), or none. The
    fit's result is no witness (the plane that frees the offset takes the cone further
    than that bound: docs/benchmarks/accuracy.md, region head-unstated): neither the
    answer nor what the paper's is measured against, the paper's taken as where the
    fit has no result."""
    if cal.mrcal is not None:
        refused = _recommend(replace(cal, mrcal=None, mrcal_message=UNBOUNDED))
        rec = replace(refused, flags=[*rec.flags, f"the generalised fit's result: {UNBOUNDED}"])
    if rec.method == "none":
        return rec
    bound = cal.unstated_head_bound.bias_px(rec.values["fx_px"], rec.values["u0_px"], cal.pixels)
    reason = (
        f"{rec.reason}; its fx and u0 sigmas widened by {bound['fx']:.3g} px and "
        f"{bound['u0']:.3g} px, the most a pan_over_tilt head would leave in the paper's "
        f"plane ({cal.unstated_head_bound.describe()}: the tilt logged in turntable.vnl "
        "differs between stripes, session.yaml states no turntable.head, and neither that "
        "head's fit nor its refit gave a result)"
    )
    values = _widened(rec.values, bound)
    return replace(rec, reason=reason, values=values, model_note=f"{rec.method}: {reason}")


def _recommend(cal: Calibration) -> Recommendation:
    row = crosscheck.crosscheck_row(cal)
    flags = _flags(cal, row)
    fit_ok, fit_said = _fit_state(cal, row)
    in_range = cal.applicability.get("ok") is not False
    paper_usable = cal.converged and in_range
    m = cal.mrcal
    if fit_ok:
        reason = f"{fit_said}{_agreement(row)}{_sigma_note(m)}"
        values = _copy(m, m["lensmodel"])
        model = (m["lensmodel"], tuple(m["intrinsics"]))
        return Recommendation("mrcal", reason, values, flags, *model, f"mrcal: {reason}")
    model_of = {"paper": (lm.EQ15_LENSMODEL, paper_intrinsics(cal.paper))}
    agree = not crosscheck.differs(row)
    if m is not None and paper_usable and agree:
        w = crosscheck.worst_sigma(row)
        reason = (
            f"{fit_said}; the paper's method converged within Section 3.3's range and agrees "
            f"with the fit within {w:.1f} sigma: its result, its fx and u0 sigmas widened to "
            "cover its difference from the fit"
        )
        d = {q: abs(row[f"{q}_diff_px"]) for q in ("fx", "u0")}
        values = _widened(_copy(cal.paper, lm.EQ15_LENSMODEL), d)
        return Recommendation(
            "paper", reason, values, flags, *model_of["paper"], f"paper: {reason}"
        )
    halves = _halves_difference(cal) if m is not None else None
    if halves is not None:
        why_not_paper = (
            "the paper's method gave no result"
            if not cal.converged
            else "the paper's method is outside Section 3.3's range"
            if not in_range
            else f"the paper's method differs by {crosscheck.worst_sigma(row):.1f} sigma "
            f"({crosscheck.likely_cause(m)})"
        )
        reason = (
            f"{fit_said}; {why_not_paper}: the fit's result, its fx and u0 sigmas widened to "
            f"cover its halves' difference (fx {halves['fx']:.3g} px, u0 {halves['u0']:.3g} px)"
            f"{_sigma_note(m)}"
        )
        values = _widened(_copy(m, m["lensmodel"]), halves)
        model = (m["lensmodel"], tuple(m["intrinsics"]))
        return Recommendation("mrcal", reason, values, flags, *model, f"mrcal: {reason}")
    if m is None and paper_usable:
        ratio, how = (
            (
                PAPER_OFFSET_SIGMA_MM / cal.board_distance_mm,
                f"fx x {PAPER_OFFSET_SIGMA_MM:g} mm / D",
            )
            if cal.board_distance_mm
            else (PAPER_OFFSET_RATIO, f"fx x {PAPER_OFFSET_RATIO:g}: no board.distance_mm")
        )
        widen = cal.paper["fx_px"] * ratio
        reason = (
            f"{fit_said}; the paper's method converged within Section 3.3's range: its result, "
            f"its fx and u0 sigmas widened by {widen:.3g} px ({how}) for the projection "
            "centre's offset from the pan axis, which it assumes to be 0 and no fit measured"
        )
        values = _widened(_copy(cal.paper, lm.EQ15_LENSMODEL), {"fx": widen, "u0": widen})
        return Recommendation(
            "paper", reason, values, flags, *model_of["paper"], f"paper: {reason}"
        )
    paper_said = (
        "the paper's method converged outside Section 3.3's range"
        if cal.converged and not in_range
        else f"the paper's method differs from the fit by {crosscheck.worst_sigma(row):.1f} sigma"
        if cal.converged
        else "the paper's method gave no result"
    )
    reason = f"no method is trustworthy: {fit_said}; {paper_said}"
    values = {"lensmodel": None, **dict.fromkeys(VALUE_KEYS), **dict.fromkeys(lm.EQ15_DISTORTION)}
    values |= dict.fromkeys(f"{k}_sigma" for k in lm.EQ15_DISTORTION)
    # camera.cameramodel must exist: the fit's values if it has any, else the paper's
    if m is not None:
        lens, intr, whose = m["lensmodel"], tuple(m["intrinsics"]), "the generalised fit's"
    else:
        lens, intr, whose = *model_of["paper"], "the paper's"
    note = f"NOT RECOMMENDED ({reason}); {whose} values"
    return Recommendation("none", reason, values, flags, lens, intr, note)
