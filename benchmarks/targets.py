"""The Done-when targets of issues 11 and 12 (and the earlier accuracy targets), one row
each: target, measured, met ("yes", "no" or "not measured", with the reason).

    targets(summary, sessions, fixed_pattern, bench)

Every figure comes from the benchmark's summary and tables; targets that only a
workflow run can measure (config/beyond.yaml, byte-identical format-1 results,
the README) are listed as not measured here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from benchmarks.mount import JOINT_METHOD

NOT_MEASURED = "not measured"
SPREAD_OVER_BOUND_MAX = 1.5
SIGMA_COVER = (0.7, 1.4)
PAPER_U0_OVER_BOUND_MAX = 1.1
PAPER_U0_SENSITIVITY_MAX = 20.0  # px of u0 per px of common crossing offset


def fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"


def _met(ok: bool | None) -> str:
    return NOT_MEASURED if ok is None else ("yes" if ok else "no")


def _row(target: str, measured: str, ok: bool | None) -> dict:
    return {"target": target, "measured": measured, "met": _met(ok)}


def _label(r: Mapping) -> str:
    board = f" at {r['board_mm']} mm" if r["kind"] == "mount" else ""
    data = (
        ""
        if r["data"] == "observations"
        else f" ({r['data']}{' ' + r['flat_field'] if r['flat_field'] else ''})"
    )
    return f"{r['scenario']}{board}{data}"


def _fits(summary, kind="session", method="mrcal", data="observations"):
    return [
        r
        for r in summary
        if r["kind"] == kind and r["method"] == method and (data is None or r["data"] == data)
    ]


def _ratio_target(rows, key: str, lo: float, hi: float, what: str) -> dict:
    """Every row's `key` within [lo, hi]: counts, the worst, the failures."""
    vals = [(r[key], r) for r in rows if math.isfinite(r[key])]
    bad = [(v, r) for v, r in vals if not lo <= v <= hi]
    worst = max(
        vals, key=lambda vr: max(vr[0] / hi, lo / vr[0] if vr[0] > 0 else math.inf), default=None
    )
    measured = (
        f"{len(vals) - len(bad)} of {len(rows)} scenarios within "
        f"({len(rows) - len(vals)} without a figure)"
    )
    if worst:
        measured += f"; worst {fmt(worst[0])} ({_label(worst[1])})"
    if bad:
        measured += "; outside: " + ", ".join(f"{_label(r)} {fmt(v)}" for v, r in bad[:12])
        measured += " ..." if len(bad) > 12 else ""
    return _row(what, measured, bool(rows) and len(vals) == len(rows) and not bad)


def calibration_for_every_session(sessions: Sequence[Mapping]) -> dict:
    """Issue 11: every rendered session (lens x stride) has a fit; the paper block a
    result wherever the crossings exist."""
    rend = [r for r in sessions if r["data"] == "rendered"]
    n = sum(r["sessions"] for r in rend)
    fit = sum(r["fit_produced"] for r in rend)
    cross = sum(r["with_crossings"] for r in rend)
    paper_ok = sum(r["paper_result"] for r in rend)
    short = [
        f"{r['lens']} x{r['stride']}: fit {r['fit_produced']}/{r['sessions']}, paper "
        f"{r['paper_result']}/{r['with_crossings']}"
        for r in rend
        if r["fit_produced"] < r["sessions"] or r["paper_result"] < r["with_crossings"]
    ]
    measured = (
        f"{len(rend)} lens x stride cells, {n} rendered sessions: fit result in {fit}; "
        f"{cross} with crossings (>= min_edges), paper block result in {paper_ok}"
    )
    measured += ("; short: " + "; ".join(short)) if short else ""
    ok = None if not n else (fit == n and paper_ok == cross)
    return _row(
        "issue 11: every rendered session (6-35 mm x every 1/4/8/16 steps) gets an mrcal "
        "result; the paper block has one wherever the crossings exist",
        measured,
        ok,
    )


def wrong_minima(summary: Sequence[Mapping]) -> dict:
    rows = [r for r in summary if r["method"] == "mrcal"]
    wrong = sum(int(r["wrong"]) for r in rows)
    flagged = sum(int(r["wrong_flagged"]) for r in rows)
    cv_run = sum(int(r["cv_run"]) for r in rows)
    used = sum(int(r["used"]) for r in rows)
    worst = [
        f"{_label(r)}: {int(r['wrong'])} ({int(r['wrong_flagged'])} flagged)"
        for r in rows
        if r["wrong"]
    ]
    measured = (
        f"{wrong} wrong minima (|error| > 5 stated sigmas) in {used} fits, {flagged} of "
        f"them flagged; cross-validation run on {cv_run} fits, "
        f"{sum(int(r['cv_flagged']) for r in rows)} flagged in all"
    )
    measured += ("; " + "; ".join(worst[:12])) if worst else ""
    return _row(
        "issue 11: no wrong minimum in the seeds of any scenario, or each one flagged by the "
        "split-half cross-validation",
        measured,
        bool(rows) and wrong == flagged,
    )


def paper_at_16mm(summary: Sequence[Mapping], bench: Mapping) -> list[dict]:
    """The paper block at 16 mm (centre on the axis, paper-like noise): u0 spread over
    the least-squares bound, and u0's sensitivity to a common crossing offset."""
    base = bench["baseline"]
    rows = [
        r
        for r in _fits(summary, method="paper_subpixel")
        if r["lens"] == "16mm" and r["noise"] == base["noise"] and float(r["offset_mm"]) == 0.0
    ]
    rows.sort(key=lambda r: r["stride"])
    spread = [
        f"every {r['stride']} steps: {fmt(r['u0_sd_over_crb_ls'])} "
        f"[{fmt(r['u0_sd_over_crb_ls_lo95'])}, {fmt(r['u0_sd_over_crb_ls_hi95'])}] "
        f"(u0 sd {fmt(r['u0_err_sd_px'])} px, bound "
        f"{fmt(r['crb_ls_u0_px'])} px, {r['used']}/{r['runs']} converged)"
        for r in rows
    ]
    ratios = [r["u0_sd_over_crb_ls"] for r in rows]
    sens = [
        f"every {r['stride']} steps: {fmt(r['u0_per_px'])} (fx {fmt(r['fx_per_px'])})" for r in rows
    ]
    s_vals = [abs(r["u0_per_px"]) for r in rows]
    return [
        _row(
            "issue 11: paper block (least squares) at 16 mm, u0 spread <= 1.1x the least-squares "
            "bound of the paper's model",
            "; ".join(spread) or "16 mm not run",
            _all_below(ratios, PAPER_U0_OVER_BOUND_MAX, inclusive=True),
        ),
        _row(
            "issue 11: paper block at 16 mm, |d u0 / d common crossing offset| < 20 px/px "
            "(median over seeds)",
            "; ".join(sens) or "16 mm not run",
            _all_below(s_vals, PAPER_U0_SENSITIVITY_MAX),
        ),
    ]


def _all_below(vals: Sequence[float], limit: float, inclusive: bool = False) -> bool | None:
    """Every value below `limit`; None (not measured) without values or with a NaN."""
    if not vals or not all(math.isfinite(v) for v in vals):
        return None
    return all(v <= limit if inclusive else v < limit for v in vals)


def _two_distances(r: Mapping) -> bool:
    return len(set(r["board_mm"].split("+"))) > 1


def _two_distance_singles(summary) -> list[Mapping]:
    """The single-session fits (observation-level) of the mounts at two distances."""
    rows = _fits(summary, "mount", "mrcal")
    boards: dict[str, set] = {}
    for r in rows:
        boards.setdefault(r["scenario"], set()).add(r["board_mm"])
    return [r for r in rows if len(boards[r["scenario"]]) > 1]


def _singles(summary, joint: Mapping) -> list[Mapping]:
    """The single-session fits of the mounts of `joint`'s scenario, by board distance."""
    rows = _fits(summary, "mount", "mrcal", joint["data"])
    return sorted(
        (r for r in rows if r["scenario"] == joint["scenario"]), key=lambda r: r["board_mm"]
    )


def _mount_figures(summary, r: Mapping, key: str = "fx") -> str:
    """ "<scenario>: joint fx sd ... px (...%), single at 1000 mm ..." for one joint row."""
    parts = [f"joint {key} sd {fmt(r[f'{key}_err_sd_px'])} px"]
    if key == "fx":
        parts[0] += f", RMS {fmt(r['fx_err_rms_pct'])} %"
    for s in _singles(summary, r):
        parts.append(
            f"single at {s['board_mm']} mm {fmt(s[f'{key}_err_sd_px'])} px"
            + (f" (RMS {fmt(s['fx_err_rms_pct'])} %)" if key == "fx" else "")
        )
    return f"{r['scenario']}: " + ", ".join(parts)


def mount_targets(summary: Sequence[Mapping], joint_missing: str) -> list[dict]:
    """Issue 12: the joint fit against its bound, and the figures to beat."""
    joint = [r for r in _fits(summary, "mount", JOINT_METHOD, None) if _two_distances(r)]
    used = [r for r in joint if r["used"]]
    why = joint_missing or ("" if used else "no joint fit produced a result")
    offset = [r for r in used if float(r["offset_mm"]) in (5.0, 10.0)]
    rows = []
    if why:
        singles = [
            r for r in _fits(summary, "mount", "mrcal") if r["scenario"].endswith(("+2000",))
        ]
        context = "; ".join(
            f"{r['scenario']} at {r['board_mm']} mm: single fit fx sd {fmt(r['fx_err_sd_px'])} px "
            f"(RMS {fmt(r['fx_err_rms_pct'])} %), u0 sd {fmt(r['u0_err_sd_px'])} px"
            for r in singles
        )
        rows.append(
            _row(
                "issue 12: joint fit's fx and u0 spread within 1.5x the joint bound and its "
                "sigmas covering, 16/25/35 mm, 5 and 10 mm offset",
                f"{why}. Single-distance fits on the same sessions: {context or 'not run'}",
                None,
            )
        )
    else:
        for key in ("fx", "u0"):
            rows.append(
                _ratio_target(
                    offset,
                    f"{key}_sd_over_crb",
                    0.0,
                    SPREAD_OVER_BOUND_MAX,
                    f"issue 12: joint fit's {key} spread within 1.5x the joint bound",
                )
            )
            rows.append(
                _ratio_target(
                    offset,
                    f"{key}_sd_over_sigma",
                    *SIGMA_COVER,
                    f"issue 12: joint fit's {key} sigma covering (spread / sigma 0.7-1.4)",
                )
            )
        rows[0]["measured"] += ". " + "; ".join(_mount_figures(summary, r) for r in offset)
    rows += _mount_figures_to_beat(summary, used, why)
    return rows


# issue 12's mount figures to beat: (lens, the target, ((summary column, its limit), ...));
# benchmarks.docpages reads them too (the mount benchmark's sentence)
MOUNT_FIGURES_TO_BEAT = (
    (
        "35mm",
        "35 mm mount fx error (RMS) < 0.02 % with the offset unknown",
        (("fx_err_rms_pct", 0.02),),
    ),
    (
        "16mm",
        "16 mm mount fx error (RMS) < 0.1 px and u0 < 0.25 px",
        (("fx_err_rms_px", 0.1), ("u0_err_rms_px", 0.25)),
    ),
)


def _mount_figures_to_beat(summary, used: Sequence[Mapping], why: str) -> list[dict]:
    out = []
    for lens, what, checks in MOUNT_FIGURES_TO_BEAT:
        rs = [r for r in used if r["lens"] == lens]
        if why or not rs:
            out.append(_row(f"issue 12: {what}", why or f"{lens} mounts not run", None))
            continue
        ok = all(r[k] < lim for r in rs for k, lim in checks)
        measured = "; ".join(
            f"{r['scenario']}: " + ", ".join(f"{k} {fmt(r[k])}" for k, _ in checks) for r in rs
        )
        out.append(_row(f"issue 12: {what}", measured, ok))
    return out


def fixed_pattern_target(fixed: Sequence[Mapping]) -> dict:
    """Issue 12: with a 2 % PRNU, the paper's u0 at 8 and 16 mm unbiased once corrected."""
    rows = [r for r in fixed if r["method"] == "paper_subpixel" and r["prnu_pct"] == 2.0]
    parts = [
        f"{r['lens']} (PRNU 2 %, {r['seeds']} seeds): raw {fmt(r['raw_u0_err_mean_px'])} +- "
        f"{fmt(r['raw_u0_err_se_px'])} px (beyond noise: {r['raw_biased']}), corrected "
        f"{fmt(r['corrected_u0_err_mean_px'])} +- {fmt(r['corrected_u0_err_se_px'])} px "
        f"({r['corrected_biased']}); raw - corrected {fmt(r['raw_minus_corrected_u0_mean_px'])} "
        f"+- {fmt(r['raw_minus_corrected_u0_se_px'])} px; the crossings' common position "
        f"error {fmt(r['raw_crossing_bias_px'])} +- {fmt(r['raw_crossing_bias_se_px'])} px raw, "
        f"{fmt(r['corrected_crossing_bias_px'])} +- {fmt(r['corrected_crossing_bias_se_px'])} px "
        f"corrected, a u0 bias of {fmt(r['raw_u0_from_crossing_bias_px'])} and "
        f"{fmt(r['corrected_u0_from_crossing_bias_px'])} px"
        for r in rows
    ]
    lenses = {r["lens"] for r in rows}
    ok = (
        None if not {"08mm", "16mm"} <= lenses else all(r["corrected_biased"] == "no" for r in rows)
    )
    return _row(
        "issue 12: 2 % PRNU shared by a camera's sessions: the paper's u0 at 8 and 16 mm has "
        "no bias beyond its noise once flat-field corrected (mean +- standard error)",
        "; ".join(parts) or "not run",
        ok,
    )


def fit_targets(summary: Sequence[Mapping]) -> list[dict]:
    """Issue 11: the fit's spread within 1.5x its bound and its sigma covering, in every
    observation-level session scenario (rendered seeds are too few to judge: listed in
    the summary)."""
    rows = _fits(summary)
    out = []
    for key in ("fx", "u0"):
        out.append(
            _ratio_target(
                rows,
                f"{key}_sd_over_crb",
                0.0,
                SPREAD_OVER_BOUND_MAX,
                f"issue 11: fit's {key} spread within 1.5x its Cramer-Rao bound, every scenario "
                "(6-35 mm)",
            )
        )
        out.append(
            _ratio_target(
                rows,
                f"{key}_sd_over_sigma",
                *SIGMA_COVER,
                f"issue 11: fit's stated {key} sigma covering (spread / sigma 0.7-1.4), every "
                "scenario",
            )
        )
    return out


def _pick(summary, lens: str, method: str, bench: Mapping, **kw) -> Mapping | None:
    base = bench["baseline"]
    want = {"noise": base["noise"], "offset_mm": float(base["offset_mm"]), **kw}
    for r in _fits(summary, method=method):
        if r["lens"] == lens and all(r[k] == v for k, v in want.items()):
            return r
    return None


def earlier_targets(summary: Sequence[Mapping], bench: Mapping) -> list[dict]:
    """linecal's earlier accuracy targets: the sub-pixel paper >= 3x the published one in
    fx at 16 mm sweeping every step; 35 mm fx < 0.1 % (RMS) on the paper's turntable."""
    strides = sorted({int(r["stride"]) for r in _fits(summary) if r["lens"] == "16mm"})
    parts, met16 = [], None
    for stride in strides:
        pub = _pick(summary, "16mm", "paper_published", bench, stride=stride)
        sub = _pick(summary, "16mm", "paper_subpixel", bench, stride=stride)
        if pub is None or sub is None:
            continue
        ratio = pub["fx_err_rms_px"] / sub["fx_err_rms_px"] if sub["fx_err_rms_px"] else math.nan
        parts.append(
            f"every {stride} steps: published {fmt(pub['fx_err_rms_px'])} px "
            f"({pub['used']}/{pub['runs']} converged), sub-pixel {fmt(sub['fx_err_rms_px'])} px "
            f"({sub['used']}/{sub['runs']}): {fmt(ratio)}x"
        )
        if stride == strides[0]:
            met16 = bool(ratio >= 3) if math.isfinite(ratio) else False
    out = [
        _row(
            "earlier: sub-pixel paper >= 3x more accurate in fx (RMS) than published at 16 mm, "
            "sweeping every step",
            "; ".join(parts) or "16 mm not run",
            met16,
        )
    ]
    parts, met35 = [], None
    for stride in sorted({int(r["stride"]) for r in _fits(summary) if r["lens"] == "35mm"}):
        for method in ("mrcal", "paper_subpixel"):
            r = _pick(summary, "35mm", method, bench, stride=stride)
            if r is None:
                continue
            parts.append(
                f"{method} every {stride} steps: RMS {fmt(r['fx_err_rms_pct'])} % "
                f"({r['converged']}/{r['runs']} converged, {r['used']} used)"
            )
            ok = r["used"] == r["runs"] and r["fx_err_rms_pct"] < 0.1
            met35 = bool(met35) or ok
    out.append(
        _row(
            "earlier: 35 mm lens, fx error < 0.1 % (RMS) on the paper's 0.0129 deg turntable",
            "; ".join(parts) or "35 mm not run",
            met35,
        )
    )
    return out


WORKFLOW_TARGETS = (
    "issue 11: config/beyond.yaml rerun: no session ends in a wrong solution that is not flagged",
    "issue 11: the README's accuracy tables regenerated from the new runs",
    "issue 12: a format-1 session with neither block gives byte-identical results to today's",
)


def targets(
    summary: Sequence[Mapping],
    sessions: Sequence[Mapping],
    fixed: Sequence[Mapping],
    bench: Mapping,
    joint_missing: str,
) -> list[dict]:
    """Every target row, issue 11's first, then issue 12's, the earlier ones, and those
    only a workflow run measures."""
    return [
        calibration_for_every_session(sessions),
        *fit_targets(summary),
        wrong_minima(summary),
        *paper_at_16mm(summary, bench),
        *mount_targets(summary, joint_missing),
        fixed_pattern_target(fixed),
        *earlier_targets(summary, bench),
        *(_row(t, "a workflow run, not this benchmark", None) for t in WORKFLOW_TARGETS),
    ]
