"""The accuracy benchmark's figure (results/benchmarks/accuracy/accuracy.png).

accuracy_figure("accuracy.png", summary, bench)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from benchmarks.methods import SESSION_METHODS

METHOD_LABELS = {
    "paper_published": "paper as published (pixel edges, nearest capture, its rounds)",
    "paper_subpixel": "paper block: least squares of eq. 15, sub-pixel edges",
    "mrcal": "generalised mrcal fit (from the tracked edges)",
}


def _error_panel(ax, rows: Sequence[Mapping], key: str, base: Mapping) -> None:
    """key's error (RMS over seeds) against focal length per method, with the bounds."""
    import matplotlib.ticker

    styles = {"paper_published": "s-", "paper_subpixel": "o-", "mrcal": "^-"}
    for method in SESSION_METHODS:
        rs = sorted((r for r in rows if r["method"] == method), key=lambda r: r["focal_mm"])
        f = [r["focal_mm"] for r in rs]
        ax.plot(
            f, [r[f"{key}_err_rms_px"] for r in rs], styles[method], label=METHOD_LABELS[method]
        )
    rs = sorted((r for r in rows if r["method"] == "mrcal"), key=lambda r: r["focal_mm"])
    f = [r["focal_mm"] for r in rs]
    ax.plot(f, [r[f"crb_{key}_px"] for r in rs], "k--", label="Cramer-Rao bound, fit's model")
    ax.plot(f, [r[f"crb_axis_{key}_px"] for r in rs], "k:", label="bound, centre on the axis")
    ls = sorted((r for r in rows if r["method"] == "paper_subpixel"), key=lambda r: r["focal_mm"])
    ax.plot(
        [r["focal_mm"] for r in ls],
        [r[f"crb_ls_{key}_px"] for r in ls],
        "C1:",
        label="least-squares bound, paper's model",
    )
    if not f:  # no baseline scenario in the design
        ax.set_title(f"{key}: no baseline scenario run")
        return
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sorted(set(f)), [f"{v:g}" for v in sorted(set(f))])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("focal length (mm)")
    ax.set_ylabel(f"{key} error, RMS over seeds (px)")
    ax.set_title(
        f"{key}: noise {base['noise']}, offset {float(base['offset_mm']):g} mm, "
        f"every {int(base['stride'])} steps"
    )
    ax.grid(True, which="both", alpha=0.3)


def _bound_panel(ax, summary: Sequence[Mapping]) -> None:
    """The fit's fx and u0 spread over its bound (95 % interval), every session scenario."""
    fit = [
        r
        for r in summary
        if r["data"] == "observations" and r["kind"] == "session" and r["method"] == "mrcal"
    ]
    fit.sort(key=lambda r: (r["focal_mm"], r["noise"], r["offset_mm"], r["stride"]))
    for i, r in enumerate(fit):
        for key, colour, dx in (("fx", "C2", -0.15), ("u0", "C4", 0.15)):
            v = r[f"{key}_sd_over_crb"]
            lo, hi = r[f"{key}_sd_over_crb_lo95"], r[f"{key}_sd_over_crb_hi95"]
            if not math.isfinite(v):
                continue
            label = f"{key}" if i == 0 else None
            ax.errorbar(
                [i + dx], [v], yerr=[[v - lo], [hi - v]], fmt="o", color=colour, label=label
            )
        ax.annotate(r["scenario"], (i, 0.3), rotation=90, fontsize=5, ha="center")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.5, color="r", ls="--", lw=0.8, label="target 1.5")
    ax.set_yscale("log")  # the target lines are positive: never an empty log axis
    ax.set_xticks([])
    ax.set_ylabel("fit's spread / Cramer-Rao bound (95 % interval)")
    ax.set_title("generalised fit, every session scenario (observations)")
    ax.legend(fontsize=7)


def _fixed_pattern_panel(ax, fixed: Sequence[Mapping]) -> None:
    """The paper block's u0 error (mean +- 2 standard errors) raw and flat-corrected."""
    rows = [r for r in fixed if r["method"] == "paper_subpixel"]
    for i, r in enumerate(rows):
        for view, colour, dx in (("raw", "C3", -0.1), ("corrected", "C0", 0.1)):
            m, se = r[f"{view}_u0_err_mean_px"], r[f"{view}_u0_err_se_px"]
            if math.isfinite(m):
                label = view if i == 0 else None
                ax.errorbar([i + dx], [m], yerr=[2 * se], fmt="o", color=colour, label=label)
    ax.set_xticks(range(len(rows)), [f"{r['lens']}\nPRNU {r['prnu_pct']:g} %" for r in rows])
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("paper block u0 error, mean +- 2 SE (px)")
    ax.set_title("fixed pattern: one camera's PRNU, raw vs flat-field corrected")
    if rows:
        ax.legend(fontsize=7)


def accuracy_figure(path, summary: Sequence[Mapping], fixed: Sequence[Mapping], bench: Mapping):
    """fx and u0 error (RMS over seeds, px) against focal length per method, baseline
    scenarios, with the bounds; the fit's spread over its bound in every session
    scenario; the paper's u0 bias from a camera's PRNU, raw and flat-field corrected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = bench["baseline"]
    rows = [
        r
        for r in summary
        if r["data"] == "observations"
        and r["kind"] == "session"
        and (r["noise"], r["offset_mm"], r["stride"])
        == (base["noise"], float(base["offset_mm"]), int(base["stride"]))
    ]
    fig, axes = plt.subplots(2, 2, figsize=(14, 10))
    for ax, key in zip(axes[0], ("fx", "u0"), strict=True):
        _error_panel(ax, rows, key, base)
    axes[0, 0].legend(fontsize=7)
    _bound_panel(axes[1, 0], summary)
    _fixed_pattern_panel(axes[1, 1], fixed)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
