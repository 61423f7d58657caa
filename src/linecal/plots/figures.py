"""Figures of a calibration, per session and per lens, as PNG files (matplotlib, Agg).

    cal = read_calibration("calibration.yaml")         # linecal.calibration
    res = paper_residuals(edge_table, cal.paper)        # edge_table: columns of edges.vnl
    residuals_figure("residuals.png", res, mrcal_res)   # mrcal_res: columns of residuals.vnl
    distortion_figure("distortion.png", 1436, cal.paper, cal.mrcal)
    convergence_figure("convergence.png", cal.paper)
    sweep_figure("sweep.png", image, stripe, pan_deg, reference_row, observations, 717.5)
    repeatability_figure("repeatability.png", sessions)  # [session_summary(cal), ...]
    applicability_figure("applicability.png", sessions)

Every `*_figure` takes arrays or plain dicts and an output path, writes one PNG
atomically (a temporary name beside it, then renamed) and returns nothing. The
same input gives byte-identical files: no timestamp or software tag is written.
The four session figures are each made once per process and layout and given each
session's data (a figure job draws a lens's sessions one after another; their axes
and ticks are most of a figure's cost): the PNG is the one a figure of its own draws.
Where the mrcal fit is missing (None) the paper's method is drawn alone and the
legend says so. The module reads no files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator, NullFormatter, ScalarFormatter

from linecal import fileio, lensmodel
from linecal.edges import EDGE_VARIANTS, solver_edges
from linecal.record import Calibration

PAPER = "tab:blue"
MRCAL = "tab:orange"
REJECTED = "tab:purple"
DPI = 110
RC = {
    "font.size": 9,
    "axes.titlesize": 9.5,
    "axes.labelsize": 9,
    "legend.fontsize": 7.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "svg.hashsalt": "linecal",
    "path.simplify": True,
}
NO_MRCAL = "mrcal fit: none for this session (paper method only)"

# The paper's rig (Section 3.3): a 1436-pixel, 3.2 um sensor, a 0.0129 deg turntable step.
PAPER_PIXELS = 1436
PAPER_PITCH_UM = 3.2
PAPER_ALPHA_DEG = 0.0129

# the edges.vnl columns the residuals figure reads (both edge variants)
EDGE_COLUMNS = ("stripe", "in_reference", *(c for v in EDGE_VARIANTS.values() for c in v))


# zlib level of the PNGs: a fast one (PIL's default, 6, spends more time for slightly
# smaller files); the pixels are the same
PNG_COMPRESS_LEVEL = 2


@dataclass(frozen=True)
class Margins:
    """A fixed layout, in inches: from the figure's edges to its axes (left, right,
    bottom, top) and between its rows and columns of axes (hgap, wgap), each wide
    enough for the figure's own titles, labels and tick labels. The session figures
    are drawn four per session in every run: constrained layout would measure their
    text before drawing it, a cost per figure this layout does not pay."""

    left: float = 0.75
    right: float = 0.15
    bottom: float = 0.45
    top: float = 0.55
    hgap: float = 0.0
    wgap: float = 0.0

    def gridspec(self, width: float, height: float, rows: int, cols: int) -> dict:
        """fig.subplots' gridspec_kw: the margins as fractions of the figure, the gaps
        as fractions of the mean axes height and width (matplotlib's hspace, wspace)."""
        axes_h = (height - self.top - self.bottom - (rows - 1) * self.hgap) / rows
        axes_w = (width - self.left - self.right - (cols - 1) * self.wgap) / cols
        return {
            "left": self.left / width,
            "right": 1.0 - self.right / width,
            "bottom": self.bottom / height,
            "top": 1.0 - self.top / height,
            "hspace": self.hgap / axes_h,
            "wspace": self.wgap / axes_w,
        }


# An axes title at the top of its axes, placed (as matplotlib places it by itself when no
# text is above the axes): given to the axes whose y axis has no offset text, the plain
# formatter's (`_plain_axis`) or fixed tick labels, it spares the draw a measure of
# every y tick label that the title's place does not depend on.
TITLE_Y = 1.0


def _figure(width: float, height: float, fixed: bool = False) -> Figure:
    """A figure with constrained layout, or with none (`fixed`: `_subplots` places its
    axes by Margins)."""
    return Figure(figsize=(width, height), dpi=DPI, layout=None if fixed else "constrained")


def _subplots(fig: Figure, rows: int, cols: int, margins: Margins, **kw):
    """fig.subplots(rows, cols) placed by `margins` (a figure made with fixed=True)."""
    width, height = fig.get_size_inches()
    grid = {**(kw.pop("gridspec_kw", None) or {}), **margins.gridspec(width, height, rows, cols)}
    return fig.subplots(rows, cols, gridspec_kw=grid, **kw)


def _save(fig: Figure, path: str | Path) -> None:
    with fileio.atomic_open(path, "wb") as f:
        fig.savefig(
            f,
            format="png",
            dpi=DPI,
            metadata={"Software": None},
            pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL},
        )


def failed_figure(path, title: str, lines: Sequence[str]) -> None:
    """A session figure of a session that failed: no plot, the failure's lines (stage,
    file, problem, fix) in words."""
    with matplotlib.rc_context(RC):
        fig = _figure(7.0, 1.5)
        fig.suptitle(title)
        fig.text(0.02, 0.85, "\n".join(lines), va="top", ha="left", wrap=True)
        _save(fig, path)


def _note(text: str) -> Line2D:
    """A legend entry with no marker: a remark such as 'no mrcal fit'."""
    return Line2D([], [], linestyle="none", marker="none", label=text)


def _plain_axis(ax, axis: str = "y") -> None:
    fmt = ScalarFormatter(useOffset=False)
    fmt.set_scientific(False)
    (ax.yaxis if axis == "y" else ax.xaxis).set_major_formatter(fmt)


# ------------------------------------------------------------- computations -----


def paper_residuals(edge_table: Mapping[str, np.ndarray], block: Mapping) -> dict[str, np.ndarray]:
    """Per-edge residuals u_i minus the paper's model (eqs. 6, 15) at its solution.

    edge_table: columns of edges.vnl (EDGE_COLUMNS, as floats); block: the
    `paper:` block of calibration.yaml (fx_px, u0_px, k1, k2, tan_theta0,
    edges_variant). Returns {"u_px", "residual_px", "stripe"}: (N,) over the
    reference edges that reach u_m, the edges the solver used.
    """
    variant = block.get("edges_variant", "subpixel")
    u_col, th_col = EDGE_VARIANTS[variant]
    use = solver_edges(edge_table, variant)
    u, th = np.asarray(edge_table[u_col], float)[use], np.asarray(edge_table[th_col], float)[use]
    x = np.tan(np.radians(th) + math.atan(block["tan_theta0"]))
    model = lensmodel.project_x(x, block["fx_px"], block["u0_px"], block["k1"], block["k2"])
    return {"u_px": u, "residual_px": u - model, "stripe": np.asarray(edge_table["stripe"])[use]}


def distortion_displacement(u_px, fx: float, u0: float, k1: float, k2: float) -> np.ndarray:
    """lensmodel.displacement_px, NaN everywhere where the model cannot be inverted over
    `u_px` (not monotonic): a curve that is not drawn."""
    try:
        return lensmodel.displacement_px(u_px, fx, u0, k1, k2)
    except ValueError:
        return np.full_like(np.asarray(u_px, float), np.nan)


def beta_deg(focal_mm, pixels: int = PAPER_PIXELS, pitch_um: float = PAPER_PITCH_UM):
    """Section 3.3: field of view per pixel (deg) of a centred pinhole sensor."""
    half = pixels * pitch_um / 2000.0
    return np.degrees(2.0 * np.arctan(half / np.asarray(focal_mm, float))) / pixels


def limit_focal_mm(alpha_deg: float, pixels: int = PAPER_PIXELS, pitch_um: float = PAPER_PITCH_UM):
    """The focal length at which beta equals the turntable step alpha (Section 3.3)."""
    half = pixels * pitch_um / 2000.0
    return half / math.tan(math.radians(alpha_deg * pixels) / 2.0)


def session_summary(cal: Calibration) -> dict:
    """What the per-lens figures need from one calibration.yaml (mrcal None when absent)."""
    p, m = cal.paper, cal.mrcal
    mrcal = None
    if m is not None:
        mrcal = {k: m.get(k) for k in ("fx_px", "u0_px", "fx_sigma_px", "u0_sigma_px")}
    appl = cal.applicability
    return {
        "lens": cal.lens,
        "session": cal.session,
        "nominal_focal_length_mm": cal.nominal_focal_length_mm,
        "pixels": cal.pixels,
        "pixel_pitch_um": cal.pixel_pitch_um,
        "paper": {"fx_px": p["fx_px"], "u0_px": p["u0_px"]},
        "mrcal": mrcal,
        "focal_mm": p["fx_px"] * cal.pixel_pitch_um / 1000.0,
        "alpha_deg": appl.get("alpha_deg"),
        "beta_deg": appl.get("beta_deg"),
        "ok": appl.get("ok"),
    }


# ------------------------------------------------------------- per session -----


# the residuals figure of this process, one per layout (with the mrcal fit or not,
# titled or not): its axes, ticks and fixed texts made once (residuals_figure)
_RESIDUALS: dict = {}
MRCAL_BINS = 48  # the bins of u of the mrcal residuals' mean and rms


def residuals_figure(
    path,
    paper: Mapping[str, np.ndarray],
    mrcal: Mapping[str, np.ndarray] | None = None,
    pixels: int | None = None,
    title: str = "",
) -> None:
    """(a) Residuals against u: the paper's per-edge ones and mrcal's per observation.

    paper: {"u_px", "residual_px"} (see `paper_residuals`); mrcal: columns of
    residuals.vnl ({"u_px", "residual_px", "rejected"}), None when there is no fit.
    With `pixels` the figure is made once per process and layout and given each
    session's data (its axes and ticks are most of its cost); each PNG is what a
    figure made for it alone would draw.
    """
    have_mrcal = mrcal is not None and len(mrcal["u_px"]) > 0
    with matplotlib.rc_context(RC):
        fig, top, paper_line, low = _residuals_layout(have_mrcal, bool(title), bool(pixels))
        r = np.asarray(paper["residual_px"], float)
        rms = float(np.sqrt(np.mean(r**2))) if r.size else float("nan")
        paper_line.set_data(np.asarray(paper["u_px"], float), r)
        paper_line.set_label(f"paper method: {r.size} reference edges, rms {rms:.3f} px")
        handles = [paper_line] + ([] if have_mrcal else [_note(NO_MRCAL)])
        top.relim(visible_only=True)  # the line at 0 and the paper's residuals, then raised
        top.set_autoscaley_on(True)
        top.autoscale_view(scalex=False)
        _headroom(top, 0.35 if have_mrcal else 0.45)
        top.legend(handles=handles, loc="upper right")
        if have_mrcal:
            _mrcal_residuals(low, mrcal)
        if pixels:
            fig.axes[-1].set_xlim(-0.5, pixels - 0.5)
        if title:
            fig.suptitle(f"{title}: residuals")
        _save(fig, path)


def _residuals_layout(have_mrcal: bool, titled: bool, keep: bool):
    """(figure, paper axes, paper residuals' line, mrcal axes and lines or None) of the
    residuals figure, made at the first call of this process for the layout and kept
    (`keep`), or made anew and not kept (no `pixels`: the x limits autoscaled)."""
    key = (have_mrcal, titled)
    if keep and key in _RESIDUALS:
        return _RESIDUALS[key]
    fig = _figure(9.0, 5.6 if have_mrcal else 3.2, fixed=True)
    FigureCanvasAgg(fig)  # its own canvas, kept: savefig draws on it, not on a new one
    margins = Margins(top=0.55 if titled else 0.3, hgap=0.35)
    axes = _subplots(fig, 2 if have_mrcal else 1, 1, margins, sharex=True, squeeze=False)[:, 0]
    top = axes[0]
    top.axhline(0.0, color="0.4", lw=0.8)
    (paper_line,) = top.plot([], [], "o", ms=3, color=PAPER, alpha=0.8)
    top.set_ylabel("$u_i$ − model (px)")
    top.set_title("paper method (Sections 2.2-2.4): edges of the reference captures")
    low = None
    if have_mrcal:
        ax = axes[1]
        ax.axhline(0.0, color="0.4", lw=0.8)
        low = {
            "axes": ax,
            "used": ax.plot([], [], ".", ms=1.0, color=MRCAL, alpha=0.25, rasterized=True)[0],
            "mean": ax.plot([], [], color="black", lw=1.0, label=f"mean in {MRCAL_BINS} bins of u")[
                0
            ],
            "plus": ax.plot([], [], color="black", lw=0.7, ls="--", label="mean ± rms")[0],
            "minus": ax.plot([], [], color="black", lw=0.7, ls="--")[0],
            "rejected": ax.plot([], [], "x", ms=3.5, color=REJECTED)[0],
        }
        ax.set_ylabel("$u$ − model (px)")
        ax.set_title("mrcal line-projection fit: every observation of every capture")
    axes[-1].set_xlabel("u (px)")
    made = (fig, top, paper_line, low)
    if keep:
        _RESIDUALS[key] = made
    return made


def _mrcal_residuals(low: Mapping, mrcal: Mapping[str, np.ndarray]) -> None:
    """The mrcal fit's residuals on the lower axes of the residuals figure (`low`: the
    axes and its lines, _residuals_layout)."""
    ax = low["axes"]
    u = np.asarray(mrcal["u_px"], float)
    r = np.asarray(mrcal["residual_px"], float)
    rej = np.asarray(mrcal["rejected"]) != 0
    used = ~rej & np.isfinite(r)
    rms = float(np.sqrt(np.mean(r[used] ** 2))) if used.any() else float("nan")
    low["used"].set_data(u[used], r[used])
    handles = [
        Line2D(
            [],
            [],
            ls="none",
            marker=".",
            ms=7,
            color=MRCAL,
            label=f"mrcal fit: {int(used.sum())} observations, rms {rms:.3f} px",
        )
    ]
    binned = used.sum() > 200
    if binned:
        centres, mean, rms_bin = _binned(u[used], r[used], MRCAL_BINS)
        low["mean"].set_data(centres, mean)
        low["plus"].set_data(centres, mean + rms_bin)
        low["minus"].set_data(centres, mean - rms_bin)
        handles += [low["mean"], low["plus"]]
    for name in ("mean", "plus", "minus"):
        low[name].set_visible(binned)
    lim = 1.15 * float(np.max(np.abs(r[used]))) if used.any() else 1.0
    low["rejected"].set_visible(bool(rej.any()))
    if rej.any():
        off = int(np.sum(np.abs(r[rej]) > lim))
        low["rejected"].set_data(u[rej], np.clip(r[rej], -lim, lim))
        low["rejected"].set_label(
            f"rejected: {int(rej.sum())}" + (f" ({off} off scale, at the edge)" if off else "")
        )
        handles.append(low["rejected"])
    ax.relim(visible_only=True)  # the x limits, where autoscaled (no `pixels`), of both axes
    ax.autoscale_view(scaley=False)
    ax.set_ylim(-1.05 * lim, 1.05 * lim)
    _headroom(ax, 0.55)
    ax.legend(handles=handles, loc="upper right")


def _headroom(ax, fraction: float) -> None:
    """Raise the top of the y axis by `fraction` of its span: room for the legend."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + fraction * (hi - lo))


def _binned(u, r, n_bins: int):
    """Bin centres, mean and rms about the mean of r in `n_bins` equal bins of u."""
    edges = np.linspace(u.min(), u.max(), n_bins + 1)
    k = np.clip(np.searchsorted(edges, u, side="right") - 1, 0, n_bins - 1)
    count = np.bincount(k, minlength=n_bins).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(k, r, n_bins) / count
        var = np.bincount(k, r * r, n_bins) / count - mean**2
    return 0.5 * (edges[:-1] + edges[1:]), mean, np.sqrt(np.maximum(var, 0.0))


def distortion_figure(
    path, pixels: int, paper: Mapping, mrcal: Mapping | None = None, title: str = ""
) -> None:
    """(b) Distortion displacement u_distorted - u_pinhole (px) across the sensor, both methods.

    paper: the `paper:` block (fx_px, u0_px, k1, k2); mrcal: the `mrcal:` block,
    whose `distortion_band` ({u_px, displacement_px, sigma_px}) gives its curve and
    1-sigma band; None when there is no fit.
    """
    band = (mrcal or {}).get("distortion_band") if isinstance(mrcal, Mapping) else None
    have_band = bool(band) and len(band.get("u_px", [])) > 1
    u = np.linspace(0.0, pixels - 1.0, 600)
    args = (paper["fx_px"], paper["u0_px"], paper["k1"], paper["k2"])
    d = distortion_displacement(u, *args)
    with matplotlib.rc_context(RC):
        fig, top, lines, low = _distortion_layout(have_band, bool(title))
        lines["u0"].set_xdata([paper["u0_px"]] * 2)
        lines["paper"].set_data(u, d)
        lines["paper"].set_label(f"paper method: k1 {paper['k1']:.4f}, k2 {paper['k2']:.4f}")
        if have_band:
            bu = np.asarray(band["u_px"], float)
            bd = np.asarray(band["displacement_px"], float)
            bs = np.asarray(band["sigma_px"], float)
            lines["mrcal"].set_data(bu, bd)
            lines["mrcal"].set_label(f"mrcal fit ({mrcal['lensmodel']})")
            low["diff"].set_data(bu, distortion_displacement(bu, *args) - bd)
        for (
            ax
        ) in fig.axes:  # the last session's bands gone, the lines' limits; the bands add theirs
            for band_of_last_session in ax.collections[:]:
                band_of_last_session.remove()
            ax.relim()
        handles = [lines["u0"], lines["paper"]]
        if have_band:
            fill = top.fill_between(bu, bd - bs, bd + bs, color=MRCAL, alpha=0.3, lw=0)
            fill.set_label("mrcal 1σ")
            handles += [fill, lines["mrcal"]]
            low_fill = low["axes"].fill_between(bu, -bs, bs, color=MRCAL, alpha=0.3, lw=0)
            low_fill.set_label(f"mrcal 1σ (at most {bs.max():.2g} px)")
            low["axes"].legend(handles=[low_fill, low["diff"]], loc="upper right")
        if mrcal is None:
            handles.append(_note(NO_MRCAL))
        elif not have_band:
            handles.append(_note("mrcal fit: no distortion_band in calibration.yaml"))
        for ax in fig.axes:
            ax.set_autoscaley_on(True)
            ax.autoscale_view()
        fig.axes[-1].set_xlim(-0.5, pixels - 0.5)
        top.legend(handles=handles, loc="best")
        if title:
            fig.suptitle(f"{title}: distortion across the sensor")
        _save(fig, path)


# the distortion figure of this process, one per layout (with mrcal's band or not, titled
# or not): its axes, ticks and fixed texts made once (distortion_figure)
_DISTORTION: dict = {}


def _distortion_layout(have_band: bool, titled: bool):
    """(figure, upper axes, its lines {u0, paper, mrcal}, lower axes and its line or None)
    of the distortion figure, made at the first call of this process for the layout."""
    key = (have_band, titled)
    if key in _DISTORTION:
        return _DISTORTION[key]
    fig = _figure(9.0, 5.6 if have_band else 3.4, fixed=True)
    FigureCanvasAgg(fig)  # its own canvas, kept: savefig draws on it, not on a new one
    axes = _subplots(
        fig,
        2 if have_band else 1,
        1,
        Margins(top=0.55 if titled else 0.3, hgap=0.15),
        sharex=True,
        squeeze=False,
        gridspec_kw={"height_ratios": [3, 2]} if have_band else None,
    )[:, 0]
    top = axes[0]
    top.axhline(0.0, color="0.4", lw=0.8)
    u0 = Line2D([0.0, 0.0], [0.0, 1.0], color=PAPER, ls=":", lw=0.9, label="u0 (paper method)")
    u0.set_transform(top.get_xaxis_transform(which="grid"))  # axvline's line
    top.add_line(u0)
    lines = {"u0": u0, "paper": top.plot([], [], color=PAPER, lw=1.8)[0]}
    low = None
    if have_band:
        lines["mrcal"] = top.plot([], [], "--", color=MRCAL, lw=1.5)[0]
        ax = axes[1]
        ax.axhline(0.0, color=MRCAL, lw=1.0, ls="--")
        low = {"axes": ax, "diff": ax.plot([], [], color=PAPER, lw=1.5, label="paper − mrcal")[0]}
        ax.set_ylabel("difference (px)")
    top.set_ylabel("u distorted − u pinhole (px)")
    axes[-1].set_xlabel("u (px)")
    top.set_title("distortion of each method, against its own pinhole (fx, u0)")
    _DISTORTION[key] = (fig, top, lines, low)
    return _DISTORTION[key]


CONVERGENCE_PANELS = (
    ("fx_px", "fx (px)"),
    ("u0_px", "u0 (px)"),
    ("tan_theta0", "tan θ0"),
    ("k1", "k1"),
    ("k2", "k2"),
)
# the Table 2 and Table 3 series of each convergence panel: (history key, name, colour, marker)
CONVERGENCE_SERIES = (
    ("intrinsics", "Table 2: Section 2.2 loop", PAPER, "o"),
    ("joint", "Table 3: Section 2.4 loop", "tab:green", "s"),
)

# the convergence figure of this process, one per layout (titled or not): its axes,
# ticks and fixed texts made once, each session's data set on them (convergence_figure)
_CONVERGENCE: dict = {}


def convergence_figure(path, paper: Mapping, title: str = "") -> None:
    """(c) Tables 2 and 3 as plots: fx, u0, tan(theta0), k1, k2 against the iteration.

    paper: the `paper:` block with `history.intrinsics` (Table 2, the Section 2.2
    loop), `history.joint` (Table 3, the Section 2.4 loop) and `stop_rule` (the
    round where the paper's 0.5 % rule was met, if it was; reported, not decisive).
    The figure is made once per process and layout and given each session's data
    (its axes and ticks are most of its cost); each PNG is what a figure made for it
    alone would draw.
    """
    rule = paper.get("stop_rule") or {}
    hist = paper.get("history") or {}
    t3 = hist.get("joint") or []
    series = {
        key: [
            np.array([(r["iteration"], r[key]) for r in hist.get(which) or [] if key in r], float)
            for which, *_ in CONVERGENCE_SERIES
        ]
        for key, _ in CONVERGENCE_PANELS
    }
    # a panel without data keeps the limits it has: such a session gets a figure of its
    # own (the unit limits of a new axes, as a figure made for it alone), not kept
    keep = all(any(pts.size for pts in s) for s in series.values())
    with matplotlib.rc_context(RC):
        fig, panels, text = _convergence_layout(bool(title), keep)
        for ax, key, lines, vline in panels:
            for line, pts in zip(lines, series[key], strict=True):
                it, val = pts.reshape(-1, 2).T
                line.set_data(it, val)
                line.set_visible(bool(pts.size))
            met = bool(t3 and key in t3[0] and rule.get("met") and rule.get("round") is not None)
            vline.set_xdata([rule["round"]] * 2 if met else [0.0, 0.0])
            vline.set_visible(met)
            if any(pts.size for pts in series[key]):
                ax.relim(visible_only=True)
                ax.autoscale_view()
        state = "least squares reached" if paper.get("converged") else "NO least-squares result"
        met = (
            f"stop rule met at round {rule.get('round')}"
            if rule.get("met")
            else f"stop rule not met in {rule.get('rounds_run', '?')} rounds"
        )
        text.set_text(
            f"{state};\n{met}\n(reported only);\nthe least-squares result:\n"
            f"fx = {paper['fx_px']:.2f} px\nu0 = {paper['u0_px']:.2f} px\n"
            f"tan θ0 = {paper['tan_theta0']:.5f}\nk1 = {paper['k1']:.4f}\nk2 = {paper['k2']:.4f}"
        )
        if title:
            fig.suptitle(f"{title}: convergence of the paper's iterations (Tables 2-3)")
        _save(fig, path)


def _convergence_layout(titled: bool, keep: bool = True):
    """(figure, [(axes, key, its series' lines, its stop-rule line)], result text) of the
    convergence figure: five panels (CONVERGENCE_PANELS), the legend and the result's
    text in the sixth; made at the first call of this process for the layout and kept
    (`keep`), or made anew and not kept. Its lines are added without a request to
    autoscale (as ax.plot and ax.axvline make): convergence_figure scales the panels
    it gives data."""
    if keep and titled in _CONVERGENCE:
        return _CONVERGENCE[titled]
    fig = _figure(9.0, 5.4, fixed=True)
    FigureCanvasAgg(fig)  # its own canvas, kept: savefig draws on it, not on a new one
    margins = Margins(top=0.55 if titled else 0.3, hgap=0.75, wgap=0.75)
    grid = _subplots(fig, 2, 3, margins).ravel()
    panels = []
    for ax, (key, label) in zip(grid, CONVERGENCE_PANELS, strict=False):
        lines = [
            ax.add_line(Line2D([], [], marker=marker, ms=3.5, lw=1.2, color=colour, label=name))
            for _, name, colour, marker in CONVERGENCE_SERIES
        ]
        # axvline's line: x in data, y across the axes
        vline = Line2D([0.0, 0.0], [0.0, 1.0], color="0.4", ls=":", lw=1.0, visible=False)
        vline.set_transform(ax.get_xaxis_transform(which="grid"))
        ax.add_line(vline)
        ax.set_xlabel("iteration")
        ax.set_title(label, y=TITLE_Y)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        _plain_axis(ax)
        panels.append((ax, key, lines, vline))
    ax = grid[-1]
    ax.axis("off")
    handles = [
        Line2D([], [], marker=marker, ms=3.5, color=colour, label=name)
        for _, name, colour, marker in CONVERGENCE_SERIES
    ]
    handles.append(Line2D([], [], ls=":", color="0.4", label="the paper's stop rule met"))
    ax.legend(handles=handles, loc="upper left", frameon=False, fontsize=8.5)
    text = ax.text(
        -0.05, 0.62, "", transform=ax.transAxes, va="top", fontsize=8.5, family="monospace"
    )
    if keep:
        _CONVERGENCE[titled] = (fig, panels, text)
    return fig, panels, text


def sweep_rows(stripe_of_row, pan_deg_of_row, reference_row: int, max_rows: int = 300):
    """Rows of the reference's stripe sorted by pan, a window of `max_rows` around the reference.

    Returns (rows, index of the reference in rows, captures of the stripe).
    """
    stripe_of_row = np.asarray(stripe_of_row)
    pan = np.asarray(pan_deg_of_row, float)
    rows = np.flatnonzero(stripe_of_row == stripe_of_row[reference_row])
    rows = rows[np.lexsort((rows, pan[rows]))]
    k = int(np.flatnonzero(rows == reference_row)[0])
    start = min(max(k - max_rows // 2, 0), max(rows.size - max_rows, 0))
    window = rows[start : start + max_rows]
    return window, k - start, rows.size


def sweep_figure(
    path,
    image: np.ndarray,
    stripe_of_row,
    pan_deg_of_row,
    reference_row: Mapping[int, int],
    observations: Mapping[str, np.ndarray],
    u_m_px: float,
    stripe: int | None = None,
    max_rows: int = 300,
    title: str = "",
) -> None:
    """(d) One sweep: captures of one stripe as an image, the detected edges drawn over it.

    image: (captures, pixels) PNG samples (uint8/uint16; rows up to the last shown
    suffice, `pngfile.decode_rows`); stripe_of_row,
    pan_deg_of_row: (captures,); reference_row: stripe -> its reference row;
    observations: columns row, u_px, polarity (observations.vnl); stripe: the
    one to show (default: the first); up to `max_rows` captures around the
    reference, sorted by pan.
    """
    stripe = min(reference_row) if stripe is None else int(stripe)
    ref = int(reference_row[stripe])
    rows, k_ref, n_stripe = sweep_rows(stripe_of_row, pan_deg_of_row, ref, max_rows)
    pan_rel = np.asarray(pan_deg_of_row, float)[rows] - float(pan_deg_of_row[ref])
    img = np.asarray(image)[rows]
    full = np.iinfo(img.dtype).max if img.dtype.kind in "ui" else 1.0
    index = np.full(int(np.max(rows)) + 1, -1)
    index[rows] = np.arange(rows.size)
    obs_row = np.asarray(observations["row"]).astype(np.int64)
    keep = (obs_row <= rows.max()) & np.isfinite(np.asarray(observations["u_px"], float))
    keep[keep] &= index[obs_row[keep]] >= 0
    y = index[obs_row[keep]]
    u = np.asarray(observations["u_px"], float)[keep]
    pol = np.asarray(observations["polarity"])[keep]
    pixels = img.shape[1]
    with matplotlib.rc_context(RC):
        fig, ax, art = _sweep_layout(bool(title))
        art["image"].set_data(img)
        art["image"].set_clim(0, full)
        art["image"].set_extent((-0.5, pixels - 0.5, -0.5, rows.size - 0.5))
        for sign, name in ((1, "dark → bright edges"), (-1, "bright → dark edges")):
            m = pol == sign
            art[sign].set_data(u[m], y[m])
            art[sign].set_label(f"{name} ({int(m.sum())} detections)")
        art["centre"].set_xdata([u_m_px] * 2)
        art["centre"].set_label(f"image centre u_m = {u_m_px:g}")
        art["reference"].set_ydata([k_ref] * 2)
        ax.set_xlim(-0.5, pixels - 0.5)
        ax.set_ylim(-0.5, rows.size - 0.5)
        ticks = MaxNLocator(8).tick_values(pan_rel.min(), pan_rel.max())
        ticks = ticks[(ticks >= pan_rel.min()) & (ticks <= pan_rel.max())]
        ax.set_yticks(
            np.interp(ticks, pan_rel, np.arange(rows.size)),
            [f"{t:+g}" if t else "0" for t in ticks],
        )
        handles = [art[1], art[-1], art["centre"], art["reference"]]
        leg = ax.legend(handles=handles, loc="upper right", markerscale=5, framealpha=0.85)
        leg.set_zorder(5)
        ax.set_title(
            f"stripe {stripe}: {rows.size} of its {n_stripe} captures, sorted by pan "
            f"(one row per capture)",
            y=TITLE_Y,
        )
        if title:
            fig.suptitle(f"{title}: one sweep and its detected edges")
        _save(fig, path)


# the sweep figure of this process, one per layout (titled or not): its axes, ticks and
# fixed texts made once (sweep_figure)
_SWEEP: dict = {}


def _sweep_layout(titled: bool):
    """(figure, axes, its artists {image, 1 and -1: the edges of each polarity, centre,
    reference}) of the sweep figure, made at the first call of this process for the
    layout; sweep_figure sets every limit it draws."""
    if titled in _SWEEP:
        return _SWEEP[titled]
    fig = _figure(9.0, 6.0, fixed=True)
    FigureCanvasAgg(fig)  # its own canvas, kept: savefig draws on it, not on a new one
    ax = _subplots(fig, 1, 1, Margins(left=0.7, top=0.55 if titled else 0.3))
    ax.grid(False)
    art = {
        "image": ax.imshow(
            np.zeros((1, 1), np.uint8),
            cmap="gray",
            vmin=0,
            vmax=1,
            aspect="auto",
            interpolation="nearest",
            origin="lower",
        )
    }
    for sign, colour in ((1, "tab:red"), (-1, "tab:cyan")):
        art[sign] = ax.plot([], [], ".", ms=1.6, color=colour, rasterized=True)[0]
    art["centre"] = ax.axvline(0.0, color="yellow", ls="--", lw=0.9)
    art["reference"] = ax.axhline(0.0, color="tab:green", lw=0.9, label="reference capture")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("pan − reference pan (deg)")
    _SWEEP[titled] = (fig, ax, art)
    return _SWEEP[titled]


# ----------------------------------------------------------------- per lens -----


def _lens_order(sessions: Sequence[Mapping]) -> list[str]:
    first = {}
    for s in sessions:
        first.setdefault(s["lens"], (s.get("nominal_focal_length_mm") or 0.0, s["lens"]))
    return sorted(first, key=first.get)


def repeatability_figure(path, sessions: Sequence[Mapping], title: str = "") -> None:
    """(e) fx and u0 of every session of each lens, both methods, with mean and +-1 sd band.

    sessions: `session_summary` dicts (lens, session, paper, mrcal or None). One
    row of panels per lens; values are drawn relative to the paper method's mean.
    """
    lenses = _lens_order(sessions)
    with matplotlib.rc_context(RC):
        fig = _figure(9.0, 0.6 + 2.5 * max(len(lenses), 1))
        axes = fig.subplots(max(len(lenses), 1), 2, squeeze=False)
        for row, lens in zip(axes, lenses, strict=False):
            group = sorted((s for s in sessions if s["lens"] == lens), key=lambda s: s["session"])
            for ax, key, name in zip(row, ("fx_px", "u0_px"), ("fx", "u0"), strict=True):
                _repeat_panel(ax, group, key, name, lens)
        fig.suptitle(
            title
            or "Repeatability across sessions (the paper's Tables 1 and 4): lines the mean, "
            "bands ± 1 sd, bars mrcal's 1σ"
        )
        _save(fig, path)


def _repeat_panel(ax, group, key: str, name: str, lens: str) -> None:
    x = np.arange(len(group), dtype=float)
    p = np.array([s["paper"][key] for s in group], float)
    ref = float(p.mean())
    handles = []
    for values, sigmas, xs, colour, marker, who in (
        (p, None, x - 0.08, PAPER, "o", "paper"),
        *_mrcal_series(group, key, x + 0.08),
    ):
        have = np.isfinite(values)
        v = values[have]
        mean = float(v.mean())
        sd = float(v.std(ddof=1)) if v.size > 1 else float("nan")
        if np.isfinite(sd):
            ax.axhspan(mean - ref - sd, mean - ref + sd, color=colour, alpha=0.12, lw=0)
        ax.axhline(mean - ref, color=colour, lw=1.0, ls="-" if who == "paper" else "--")
        err = None if sigmas is None else sigmas[have]
        ax.errorbar(
            xs[have],
            v - ref,
            yerr=err,
            fmt=marker,
            ms=4.5,
            color=colour,
            capsize=2,
            lw=1,
        )
        sd_text = f"sd {sd:.3g} px" if np.isfinite(sd) else "one session"
        if v.size < values.size:
            sd_text += f" ({v.size} of {values.size} sessions)"
        handles.append(
            Line2D([], [], marker=marker, color=colour, label=f"{who}: mean {mean:.2f}, {sd_text}")
        )
    if not any(s["mrcal"] for s in group):
        handles.append(_note("mrcal fit: none (paper method only)"))
    ax.set_xticks(x, [s["session"] for s in group])
    ax.set_xlim(-0.5, len(group) - 0.5)
    ax.set_ylabel(f"{name} − paper mean (px)")
    ax.set_title(f"{lens}: {name}", y=TITLE_Y)  # its y axis plain (below)
    ax.margins(y=0.15)
    lo, hi = ax.get_ylim()
    if hi - lo < 0.01:  # identical values: show +-0.005 px, not 1e-13
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.005, mid + 0.005
    ax.set_ylim(lo, hi + 0.5 * (hi - lo))
    ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    _plain_axis(ax)


def _mrcal_series(group, key: str, xs):
    blocks = [s["mrcal"] for s in group]
    if not any(blocks):
        return []
    sig_key = key.replace("_px", "_sigma_px")
    v = np.array([b[key] if b else np.nan for b in blocks], float)
    s = np.array([(b.get(sig_key) if b else None) or 0.0 for b in blocks], float)
    return [(v, s, xs, MRCAL, "s", "mrcal")]


def applicability_figure(path, sessions: Sequence[Mapping], title: str = "") -> None:
    """(f) Section 3.3: beta (field of view per pixel) against focal length, sessions on it.

    Draws beta(f) for the paper's 1436-px, 3.2 um sensor (and any other sensor
    among `sessions`), the turntable step alpha = 0.0129 deg (and any other
    step), and each session at f = fx pitch with its applicability block's beta.
    """
    sensors = {(PAPER_PIXELS, PAPER_PITCH_UM)} | {
        (s["pixels"], s["pixel_pitch_um"]) for s in sessions
    }
    alphas = {PAPER_ALPHA_DEG} | {float(s["alpha_deg"]) for s in sessions if s.get("alpha_deg")}
    focal = [s["focal_mm"] for s in sessions] or [6.0]
    f = np.geomspace(min(2.0, 0.7 * min(focal)), max(50.0, 1.4 * max(focal)), 300)
    with matplotlib.rc_context(RC):
        fig = _figure(8.0, 5.2)
        ax = fig.subplots()
        _applicability_limits(ax, f, sensors, alphas)
        _applicability_sessions(ax, sessions)
        handles = ax.get_legend_handles_labels()[0]
        handles += [
            Line2D([], [], marker="o", mfc="tab:green", mec="black", ls="none", label="ok"),
            Line2D([], [], marker="o", mfc="tab:red", mec="black", ls="none", label="not ok"),
        ]
        ax.legend(handles=handles, loc="upper right")
        _applicability_axes(ax, f, sessions, min(alphas))
        ax.set_title(title or "Applicability of the angle-measurement method (Section 3.3)")
        _save(fig, path)


def _applicability_limits(ax, f, sensors, alphas) -> None:
    """beta(f) of each sensor, each turntable step alpha and the focal length where they meet."""
    for i, (pixels, pitch) in enumerate(sorted(sensors)):
        ax.plot(
            f,
            beta_deg(f, pixels, pitch),
            color="0.15",
            lw=1.5,
            ls=("-", "-.", ":")[i % 3],
            label=f"β = field of view / N: N = {pixels} px, {pitch:g} µm pixels",
        )
    ax.axhspan(1e-6, min(alphas), color="tab:red", alpha=0.07, lw=0)
    for a in sorted(alphas):
        ax.axhline(a, color="tab:red", lw=1.2, ls="--", label=f"turntable step α = {a:g}°")
        fl = limit_focal_mm(a)
        ax.axvline(fl, color="tab:red", lw=0.8, ls=":")
        ax.annotate(
            f"β = α at f = {fl:.1f} mm",
            (fl, a),
            xytext=(4, -8),
            textcoords="offset points",
            color="tab:red",
            fontsize=8,
            rotation=90,
            va="top",
        )
    ax.text(
        0.02,
        0.03,
        "β < α: the turntable cannot resolve one pixel (outside Section 3.3)",
        transform=ax.transAxes,
        color="tab:red",
        fontsize=8,
    )


def _applicability_sessions(ax, sessions: Sequence[Mapping]) -> None:
    """Each lens's sessions at (f, beta), green where beta > alpha, red where not."""
    markers = "osD^vP*X"
    for i, lens in enumerate(_lens_order(sessions)):
        group = [s for s in sessions if s["lens"] == lens and s.get("beta_deg") is not None]
        if not group:
            continue
        fx = np.array([s["focal_mm"] for s in group])
        by = np.array([s["beta_deg"] for s in group], float)
        ok = np.array([bool(s.get("ok")) for s in group])
        n_ok = int(ok.sum())
        for sel, colour in ((ok, "tab:green"), (~ok, "tab:red")):
            if sel.any():
                ax.plot(
                    fx[sel],
                    by[sel],
                    markers[i % len(markers)],
                    ms=7,
                    mfc=colour,
                    mec="black",
                    mew=0.6,
                    alpha=0.85,
                    ls="none",
                )
        ax.plot(
            [],
            [],
            markers[i % len(markers)],
            mfc="white",
            mec="black",
            ls="none",
            label=f"{lens}: {len(group)} sessions, {n_ok} with β > α",
        )
        ax.annotate(
            lens,
            (float(np.median(fx)), float(np.median(by))),
            xytext=(8, 6),
            textcoords="offset points",
            fontsize=8.5,
        )


def _applicability_axes(ax, f, sessions: Sequence[Mapping], lowest_alpha: float) -> None:
    """Log-log axes over the focal lengths and betas shown, with plain tick labels."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(f[0], f[-1])
    betas = [s["beta_deg"] for s in sessions if s.get("beta_deg")]
    ymin = min([float(beta_deg(f[-1])), lowest_alpha, *betas]) / 1.5
    ymax = max([float(beta_deg(f[0])), *betas]) * 1.2
    ax.set_ylim(ymin, ymax)
    for axis in (ax.xaxis, ax.yaxis):
        fmt = ScalarFormatter()
        fmt.set_scientific(False)
        axis.set_major_formatter(fmt)
        axis.set_minor_formatter(NullFormatter())
    ax.set_xticks([t for t in (2, 3, 4, 6, 8, 10, 16, 25, 35, 50) if f[0] <= t <= f[-1]])
    yt = (0.002, 0.003, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15)
    ax.set_yticks([t for t in yt if ymin <= t <= ymax])
    ax.set_xlabel("focal length f = fx · pixel pitch (mm)")
    ax.set_ylabel("β, field of view per pixel (deg)")
