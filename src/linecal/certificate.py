"""Calibration certificates: one HTML page per session (and per mount) that states the
result of record the way a metrology report does.

    write_certificate("results/sessions/lab/s01/calibration.yaml", ".../certificate.html")
    write_mount_certificate("results/mounts/rig1/calibration.yaml", ".../certificate.html")
    result = answer_of_record(read_calibration(path), doc)   # also the report's overview
    expanded(4211.053, 0.3607)  ->  "4211.05 ± 0.72"           # U = k * sigma, k = 2

A certificate states the recommended intrinsics with their expanded
uncertainty U = k u (coverage factor k = 2, about 95 % for a normal
distribution; GUM 6.2), rounded to two significant digits of U, in pixels and
in millimetres through the sensor's pixel pitch; the distortion displacement
across the sensor with its k = 2 band (an inline SVG); Section 3.3's
applicability (beta = field of view / pixels against the turntable step
alpha); the cross-check of the paper's method against the generalised fit
and the split-half cross-validation verdicts; the SHA-256 of every input and
the software that made it (from the provenance block). The page has no
script and loads nothing: it is the same file in the report and on disk.

A session that failed gets a certificate that says so
(`failresult.failed_certificate_html`: the stage, the file, the problem and the
fix; no result), from its failure result.

The `recommended` and `mrcal.cross_validation` blocks of calibration.yaml
are optional: without `recommended` the generalised fit is taken (the paper's
method when there is no fit), and the certificate says so.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from linecal import crosscheck, failresult, fileio, lensmodel, provenance, safeyaml, session
from linecal.applicability import NOMINAL, assess
from linecal.errors import LinecalError
from linecal.htmlpage import esc, page, table_html, verdict_html
from linecal.record import Calibration, read_calibration

COVERAGE_K = 2.0  # coverage factor of every expanded uncertainty stated


@dataclass(frozen=True)
class Result:
    """The answer of record of one calibration: a method's intrinsics with their 1-sigma.

    stated: it came from calibration.yaml's `recommended` block (else chosen here).
    """

    method: str  # mrcal | paper | none
    reason: str
    lensmodel: str
    values: dict = field(default_factory=dict)  # fx_px u0_px k1 k2 ... (`quantities`)
    sigmas: dict = field(default_factory=dict)  # the same keys, 1-sigma
    flags: tuple[str, ...] = ()
    stated: bool = False


def _num(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def quantities(block: Mapping) -> tuple[str, ...]:
    """The quantities a certificate states of a result block: fx_px, u0_px and every
    distortion coefficient its lens model frees (`lensmodel.distortion_of`)."""
    return ("fx_px", "u0_px", *lensmodel.distortion_of(block))


def label(q: str) -> str:
    """'fx, px' for fx_px; a unitless coefficient as it is (k1)."""
    return f"{q.removesuffix('_px')}, px" if q.endswith("_px") else q


def sigma_key(q: str) -> str:
    """The key of q's 1-sigma in a result block: fx_sigma_px for fx_px, k1_sigma for k1."""
    return f"{q.removesuffix('_px')}_sigma_px" if q.endswith("_px") else f"{q}_sigma"


def _result(method: str, reason: str, block: Mapping, flags=(), stated=False) -> Result:
    qs = quantities(block)
    return Result(
        method=method,
        reason=reason,
        lensmodel=str(block.get("lensmodel", lensmodel.EQ15_LENSMODEL)),
        values={q: _num(block.get(q)) for q in qs},
        sigmas={q: _num(block.get(sigma_key(q))) for q in qs},
        flags=tuple(str(f) for f in (flags or ())),
        stated=stated,
    )


def recommended_block(cal: Calibration, doc: Mapping) -> Mapping | None:
    """calibration.yaml's `recommended` block (from the reader when it carries it)."""
    block = getattr(cal, "recommended", None) or doc.get("recommended")
    return block if isinstance(block, Mapping) and block else None


def answer_of_record(cal: Calibration, doc: Mapping) -> Result:
    """The `recommended` block; without one, the mrcal fit, else the converged paper solve."""
    rec = recommended_block(cal, doc)
    if rec is not None:
        method = str(rec.get("method", "none"))
        return _result(method, str(rec.get("reason", "")), rec, rec.get("flags") or (), True)
    m = cal.mrcal
    if m is not None and m.get("converged", True):
        why = "the generalised fit uses every observation and states its sigmas"
        return _result("mrcal", why, m)
    if cal.converged:
        return _result(
            "paper",
            "the paper's method: this session has no generalised fit",
            {**cal.paper, "lensmodel": lensmodel.EQ15_LENSMODEL},
        )
    return _result("none", "neither the mrcal fit nor the paper's method converged", {})


def expanded(value: float, sigma: float, k: float = COVERAGE_K) -> str:
    """'value ± U' with U = k sigma rounded to two significant digits, the value to match."""
    if not math.isfinite(value):
        return "not determined"
    u = k * sigma
    if not (math.isfinite(u) and u > 0):
        return f"{value:.6g} (no uncertainty)"
    decimals = max(0, 1 - math.floor(math.log10(u)))
    return f"{value:.{decimals}f} ± {u:.{decimals}f}"


def two_digits(x: float) -> str:
    """x to two significant digits, a trailing zero kept (3.0, not 3)."""
    return f"{x:#.2g}".rstrip(".") if math.isfinite(x) else "-"


def stated_lines(res: Result, pitch_um: float) -> list[str]:
    """The headline statements: 'fx = 4211.05 ± 0.72 px (k = 2)' and its kin."""
    if res.method == "none":
        return []
    v, s, k = res.values, res.sigmas, f"(k = {COVERAGE_K:g})"
    mm = pitch_um / 1000.0 if math.isfinite(pitch_um) and pitch_um > 0 else None

    def in_mm(q: str, what: str) -> str:
        return f", {what}{expanded(v[q] * mm, s[q] * mm)} mm" if mm else ""

    return [
        f"fx = {expanded(v['fx_px'], s['fx_px'])} px {k}" + in_mm("fx_px", "focal length "),
        f"u0 = {expanded(v['u0_px'], s['u0_px'])} px {k}"
        + in_mm("u0_px", "")
        + (" from the centre of pixel 0" if mm else ""),
        *(f"{q} = {expanded(v[q], s[q])} {k}" for q in v if not q.endswith("_px")),
    ]


def _nice_step(span: float, target: int = 5) -> float:
    raw = span / max(target, 1)
    mag = 10 ** math.floor(math.log10(raw)) if raw > 0 else 1.0
    return next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)


def _ticks(lo: float, hi: float) -> list[float]:
    step = _nice_step(hi - lo)
    start = math.ceil(lo / step) * step
    return [start + i * step for i in range(int((hi - start) / step + 1e-9) + 1)]


def distortion_svg(u_px, displacement_px, sigma_px=None, pixels: int | None = None) -> str:
    """Displacement against u as an inline SVG, with the k = 2 band where sigmas are given."""
    u = np.asarray(u_px, float)
    d = np.asarray(displacement_px, float)
    band = None if sigma_px is None else COVERAGE_K * np.asarray(sigma_px, float)
    lo_y = float(np.min(d - band if band is not None else d))
    hi_y = float(np.max(d + band if band is not None else d))
    pad = 0.05 * (hi_y - lo_y or 1.0)
    lo_y, hi_y = lo_y - pad, hi_y + pad
    x0, x1 = 0.0, float(pixels - 1 if pixels else u[-1])
    w, h, ml, mr, mt, mb = 640, 260, 64, 12, 12, 40

    def px(x, y):
        return (
            ml + (x - x0) / (x1 - x0) * (w - ml - mr),
            mt + (hi_y - y) / (hi_y - lo_y) * (h - mt - mb),
        )

    def points(xs, ys):
        return " ".join("{:.1f},{:.1f}".format(*px(x, y)) for x, y in zip(xs, ys, strict=True))

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
        f'viewBox="0 0 {w} {h}" font-size="11" font-family="sans-serif">'
    ]
    parts.append(
        f'<rect x="{ml}" y="{mt}" width="{w - ml - mr}" height="{h - mt - mb}" '
        'fill="none" stroke="#888"/>'
    )
    for t in _ticks(lo_y, hi_y):
        _, y = px(x0, t)
        parts.append(
            f'<line x1="{ml}" y1="{y:.1f}" x2="{w - mr}" y2="{y:.1f}" stroke="#eee"/>'
            f'<text x="{ml - 4}" y="{y + 4:.1f}" text-anchor="end">{t:g}</text>'
        )
    for t in _ticks(x0, x1):
        x, _ = px(t, lo_y)
        parts.append(f'<text x="{x:.1f}" y="{h - mb + 14}" text-anchor="middle">{t:g}</text>')
    if band is not None:
        outline = points(np.r_[u, u[::-1]], np.r_[d + band, (d - band)[::-1]])
        parts.append(f'<polygon points="{outline}" fill="#4c8be0" fill-opacity="0.3"/>')
    parts.append(
        f'<polyline points="{points(u, d)}" fill="none" stroke="#1f4e99" stroke-width="1.5"/>'
    )
    parts.append(
        f'<text x="{(ml + w - mr) / 2}" y="{h - 6}" text-anchor="middle">'
        "u, px (pixel index along the line)</text>"
    )
    parts.append(
        f'<text x="12" y="{(mt + h - mb) / 2}" text-anchor="middle" '
        f'transform="rotate(-90 12 {(mt + h - mb) / 2})">displacement, px</text>'
    )
    parts.append("</svg>")
    return "\n".join(parts)


def distortion_curve(cal: Calibration, res: Result):
    """(u_px, displacement_px, sigma_px or None) of the answer of record across the sensor."""
    band = (cal.mrcal or {}).get("distortion_band")
    if res.method == "mrcal" and isinstance(band, Mapping) and band.get("u_px"):
        return band["u_px"], band["displacement_px"], band.get("sigma_px")
    u = np.linspace(0.0, cal.pixels - 1.0, 50)
    v = res.values
    d = lensmodel.displacement_px(u, v["fx_px"], v["u0_px"], v["k1"], v["k2"])
    sigma = None
    if res.method == "paper" and cal.paper.get("covariance_fx_u0_k1_k2") is not None:
        sigma = [crosscheck.paper_displacement_sigma(cal.paper, float(x)) for x in u]
    return u, d, sigma


def applicability_html(cal: Calibration) -> str:
    """Section 3.3 after the run: the verdict of calibration.yaml's applicability block
    (the fitted fx and u0; the nominal focal length if the paper's solve has no result),
    saying which, and the nominal estimate (linecal-check's) where its verdict differs."""
    app = cal.applicability
    if not app or "beta_deg" not in app:
        return "<p>Not assessed (no applicability block).</p>"
    u_m_px = cal.sensor.get("image_center_px", (cal.pixels - 1) / 2)
    a = assess(
        cal.nominal_focal_length_mm, cal.pixel_pitch_um, cal.pixels, u_m_px, app["alpha_deg"], app
    )
    source = (
        "from the nominal focal length (the paper's solve has no result)"
        if a.uses == NOMINAL
        else f"from the fitted fx and u0 ({a.uses})"
    )
    alpha, beta, ok = _num(app.get("alpha_deg")), _num(app.get("beta_deg")), bool(app.get("ok"))
    text = (
        f"beta = {beta:.5f} deg per pixel (field of view / pixels) "
        f"{'>' if ok else '<='} alpha = {alpha:.5f} deg (turntable step): "
        + ("within the method's reach" if ok else "beyond it: a finer turntable is needed")
    )
    out = f"<p>Section 3.3, {esc(source)}: {verdict_html(ok, text)}.</p>"
    if a.verdicts_differ:
        n = a.nominal
        out += (
            f'\n<p class="note">The nominal focal length {cal.nominal_focal_length_mm:g} mm '
            f"(fx = {n['fx_px']:.1f} px, u0 = u_m, as linecal-check estimates before a run) "
            f"gives beta = {n['beta_deg']:.5f} deg per pixel "
            f"{'>' if n['ok'] else '<='} alpha: the opposite verdict; the fitted one holds.</p>"
        )
    return out


def crosscheck_html(cal: Calibration) -> str:
    if cal.mrcal is None:
        return "<p>Not available: no generalised fit for this session.</p>"
    try:
        row = crosscheck.crosscheck_row(cal)
    except (LinecalError, KeyError) as e:
        return f"<p>Not available: {esc(e)}.</p>"
    verdict = str(row["verdict"])
    text = (
        f"paper minus mrcal: fx {row['fx_diff_px']:+.3f} px ({row['fx_diff_sigma']:+.1f} sigma), "
        f"u0 {row['u0_diff_px']:+.3f} px ({row['u0_diff_sigma']:+.1f} sigma), distortion at "
        f"u = {row['edge_u_px']:.0f} px {row['distortion_diff_px']:+.3f} px: {verdict}"
    )
    return (
        f"<p>{verdict_html(verdict == 'agree', text)} (limit {crosscheck.LIMIT_SIGMA:g} sigma).</p>"
    )


def cross_validation_html(mrcal: Mapping | None) -> str:
    cv = (mrcal or {}).get("cross_validation")
    if not isinstance(cv, Mapping):
        return "<p>Not run: this calibration.yaml has no <code>mrcal.cross_validation</code>.</p>"
    ok, worst = bool(cv.get("ok")), _num(cv.get("worst_sigma"))
    limit, at = _num(cv.get("threshold_sigma", 3.0)), _num(cv.get("worst_u_px"))
    where = f" at u = {at:.0f} px" if math.isfinite(at) else ""
    text = (
        f"odd against even stripes: worst difference {worst:.1f} sigma{where} "
        f"(limit {limit:g} sigma): " + ("the halves agree" if ok else "the halves disagree")
    )
    rows = [
        [
            ", ".join(str(s) for s in h.get("stripes", [])),
            f"{_num(h.get('fx_px')):.2f}",
            f"{_num(h.get('u0_px')):.2f}",
        ]
        for h in cv.get("halves") or []
    ]
    halves = table_html(["stripes", "fx, px", "u0, px"], rows, [False, True, True]) if rows else ""
    return f"<p>{verdict_html(ok, text)}.</p>\n{halves}"


def mount_sessions_html(entries: Sequence) -> str:
    """Each session of a mount: its stated and fitted board distance, how its edges met
    board.layout_mm, and its own fx and u0 against the mount's."""
    rows = []
    for e in entries:
        if not isinstance(e, Mapping):
            continue
        fit_mm, fit_s = _num(e.get("distance_fit_mm")), _num(e.get("distance_fit_sigma_mm"))
        board = e.get("board_layout") or {}
        rms = _num(board.get("rms_mm"))
        rows.append(
            [
                str(e.get("session", "")),
                f"{_num(e.get('distance_mm')):.1f}",
                f"{fit_mm:.3f} ± {fit_s:.3f}" if math.isfinite(fit_s) else f"{fit_mm:.3f}",
                f"{board.get('stripes_matched')} of {board.get('stripes')}, {rms * 1000:.1f} um RMS"
                if board
                else "not used",
                f"{_num(e.get('fx_minus_mount_sigmas')):+.1f}",
                f"{_num(e.get('u0_minus_mount_sigmas')):+.1f}",
                "flagged" if e.get("flagged") else "agrees",
            ]
        )
    if not rows:
        return "<p>No per-session entries recorded.</p>"
    head = [
        "session",
        "stated distance, mm",
        "fitted distance, mm (1 sigma)",
        "board.layout_mm: stripes matched, fit",
        "fx - mount, sigma",
        "u0 - mount, sigma",
        "verdict",
    ]
    return table_html(head, rows, [False, True, True, False, True, True, False])


def provenance_html(prov: Mapping | None, calibration_sha256: str) -> str:
    prov = prov or {}
    inputs = [
        [i.get("name", ""), i.get("path", ""), i.get("sha256", "")]
        for i in prov.get("inputs") or []
    ]
    software = sorted((prov.get("software") or {}).items())
    git = prov.get("git") or {}
    out = [
        "<h2>Inputs</h2>",
        f"<p>This certificate states <code>calibration.yaml</code> "
        f"(SHA-256 <code>{esc(calibration_sha256)}</code>), made from:</p>",
        table_html(["input", "path", "SHA-256"], inputs)
        if inputs
        else "<p>(no inputs recorded)</p>",
        "<h2>Software</h2>",
        table_html(["package", "version"], software) if software else "<p>(not recorded)</p>",
    ]
    if git:
        dirty = " (with uncommitted changes)" if git.get("dirty") else ""
        out.append(f"<p>linecal at commit <code>{esc(git.get('commit'))}</code>{esc(dirty)}.</p>")
    return "\n".join(out)


def head_html(mrcal: Mapping | None) -> list[str]:
    """The turntable head's section (revision 3: mrcal.yaml's `head` block), or none."""
    head = (mrcal or {}).get("head")
    if not head:
        return []
    text = f"turntable.head: <b>{esc(head.get('kind'))}</b>"
    for name, label in (("tilt_offset", "tilt offset (reading's zero + pitch)"), ("roll", "roll")):
        if f"{name}_deg" in head:
            held = " (held)" if head.get(f"{name}_held") else ""
            sigma = head.get(f"{name}_sigma_deg")
            pm = f" +- {two_digits(_num(sigma))}" if sigma is not None else ""
            text += f"; {label} {_num(head[f'{name}_deg']):.4f}{pm} deg{held}"
    return ["<h2>Turntable head</h2>", f"<p>{text}.</p>"]


def result_html(res: Result, pitch_um: float) -> str:
    if res.method == "none":
        return f'<p class="bad">No result of record: {esc(res.reason.rstrip(". "))}.</p>'
    lines = "".join(f'<p class="result">{esc(s)}</p>\n' for s in stated_lines(res, pitch_um))
    origin = "" if res.stated else " Chosen here: calibration.yaml has no recommended block."
    flags = "".join(f'<li class="bad">{esc(f)}</li>' for f in res.flags)
    rows = [
        [
            label(q),
            f"{res.values[q]:.6g}",
            two_digits(res.sigmas[q]),
            two_digits(COVERAGE_K * res.sigmas[q]),
        ]
        for q in res.values
    ]
    return (
        f"{lines}<p>Method: <b>{esc(res.method)}</b> ({esc(res.lensmodel)}): "
        f"{esc(res.reason.rstrip('. '))}.{esc(origin)}</p>\n"
        + (f"<ul>{flags}</ul>\n" if flags else "")
        + table_html(
            [
                "quantity",
                "value",
                "standard uncertainty u (1 sigma)",
                f"expanded uncertainty U (k = {COVERAGE_K:g})",
            ],
            rows,
            [False, True, True, True],
        )
    )


def certificate_html(cal: Calibration, doc: Mapping, calibration_sha256: str) -> str:
    """The certificate of one session's calibration.yaml as an HTML document."""
    res = answer_of_record(cal, doc)
    pitch = cal.pixel_pitch_um
    drawable = res.method != "none" and all(math.isfinite(x) for x in res.values.values())
    u, d, sigma = distortion_curve(cal, res) if drawable else ([], [], None)
    band_note = (
        f"Shaded: the k = {COVERAGE_K:g} band, up to {COVERAGE_K * max(sigma):.2g} px."
        if sigma is not None and len(sigma)
        else "No uncertainty band recorded."
    )
    mount = doc.get("mount") or {}
    body = [
        f"<p>Session <code>{esc(cal.session_path)}</code>, lens {esc(cal.lens)} "
        f"(nominal {cal.nominal_focal_length_mm:g} mm), {esc(doc.get('source', ''))} data; "
        f"sensor {cal.pixels} pixels at {pitch:g} um"
        + (f"; mount <code>{esc(mount.get('id'))}</code>" if mount.get("id") else "")
        + ".</p>",
        "<h2>Result of record</h2>",
        result_html(res, pitch),
        "<h2>Distortion across the sensor</h2>",
        distortion_svg(u, d, sigma, cal.pixels) if len(u) else "<p>No curve.</p>",
        f'<p class="note">Displacement of each pixel from where a pinhole camera of the same '
        f"fx and u0 would image the ray. {esc(band_note)}</p>",
        "<h2>Applicability</h2>",
        applicability_html(cal),
        *head_html(cal.mrcal),  # revision 3: only where session.yaml states a head
        "<h2>Cross-check: the paper's method against the generalised fit</h2>",
        crosscheck_html(cal),
        "<h2>Cross-validation: split halves</h2>",
        cross_validation_html(cal.mrcal),
        provenance_html(doc.get("provenance"), calibration_sha256),
    ]
    return page(f"Calibration certificate: {cal.session_path}", "\n".join(body))


def _write(out, text: str, source, stage: str) -> None:
    fileio.write_text_atomic(out, text)
    provenance.write_sidecar(out, provenance.record(stage, {"calibration": source}))


def write_certificate(calibration_yaml, out) -> None:
    """certificate.html (and its provenance sidecar) of one session's calibration.yaml."""
    cal = read_calibration(calibration_yaml)
    doc = session.read_result_yaml(calibration_yaml, "calibration.yaml")
    digest = provenance.sha256_file(calibration_yaml)
    _write(out, certificate_html(cal, doc, digest), calibration_yaml, "certificate")


def mount_certificate_html(doc: Mapping, calibration_sha256: str) -> str:
    """The certificate of a mount's calibration.yaml (one intrinsics set for its sessions)."""
    mount_id = (doc.get("mount") or {}).get("id") or doc.get("id", "?")
    m = doc.get("mrcal")
    if not isinstance(m, Mapping):
        raise LinecalError(None, f"mount {mount_id}: no mrcal block", "rerun the mount fit")
    res = _result("mrcal", "one intrinsics set fitted to every session of the mount", m)
    pitch = _num((doc.get("sensor") or {}).get("pixel_pitch_um"))
    sessions: Sequence = doc.get("sessions") or []
    off, off_s = doc.get("axis_offset_mm") or [], doc.get("axis_offset_sigma_mm") or []
    offsets = [
        f"{axis} = {expanded(_num(v), _num(s))} mm (k = {COVERAGE_K:g})"
        for axis, v, s in zip(("x", "z"), off, off_s, strict=False)
    ]
    body = [
        f"<p>Mount <code>{esc(mount_id)}</code>: {len(sessions)} sessions "
        + ", ".join(f"<code>{esc(s)}</code>" for s in sessions)
        + ".</p>",
        "<h2>Result of record</h2>",
        result_html(res, pitch),
        "<h2>Projection centre from the pan axis</h2>",
        "<p>" + ("; ".join(esc(o) for o in offsets) or "not recorded") + ".</p>",
        "<h2>Sessions against the mount</h2>",
        mount_sessions_html(m.get("sessions") or []),
        "<h2>Cross-validation: split halves</h2>",
        cross_validation_html(m),
        provenance_html(doc.get("provenance"), calibration_sha256),
    ]
    return page(f"Calibration certificate: mount {mount_id}", "\n".join(body))


def write_mount_certificate(calibration_yaml, out) -> None:
    """certificate.html (and its provenance sidecar) of one mount's calibration.yaml; a
    page that says the mount has no result and why when it is a failure result."""
    failed = failresult.from_doc(safeyaml.read_mapping(calibration_yaml, result=True))
    if failed is not None:
        page_text = failresult.failed_certificate_html(failed, None, of="mount")
        _write(out, page_text, calibration_yaml, "mount_certificate")
        return
    doc = session.read_result_yaml(calibration_yaml, "calibration.yaml")
    digest = provenance.sha256_file(calibration_yaml)
    _write(out, mount_certificate_html(doc, digest), calibration_yaml, "mount_certificate")
