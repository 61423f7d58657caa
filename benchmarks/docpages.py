"""The generated regions of the docs: measured tables filled from results files.

    python -m benchmarks.docpages --results results --record results/logs/docs/regions.md
    make docs        # the same through rule docs (snakemake docs)

A page marks a region by name; what is between the marks is made from files under
results/ (the prose around it stays hand-written):

    <!-- generated: NAME (make docs; do not edit) -->
    ...
    <!-- /generated -->

BLOCKS declares every region once: its page, its name, the results file it is made
from and how (`quote`: the file, or one of its sections; or a function of the file: a
table, or a sentence of the prose whose figures are measured). A source with a `*` is
a pattern (e.g. every session's paper.yaml), its files made into one region.
Each region opens with the line naming its file and the commit that file was made at
(its provenance's git commit; a file without provenance: the checkout's commit when
the region was made, said so); a file made with uncommitted changes is flagged there
in bold (and in the record): no commit reproduces it. A region whose file does not
exist is left as it is, and the record says so: `make docs` refreshes what results/
holds, it runs nothing.
The realism suite writes its region with the same `write_block` (realism.py --doc).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import statistics
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from linecal import provenance, safeyaml
from linecal.errors import LinecalError
from linecal.fileio import write_text_atomic
from linecal.workflow import failure

ROOT = Path(__file__).resolve().parents[1]
BEGIN = "<!-- generated: {name} (make docs; do not edit) -->"
END = "<!-- /generated -->"
_BEGIN_RE = re.compile(r"<!-- generated: (?P<name>[\w.-]+)(?: \([^)]*\))? -->")


def _region(body: str, name: str) -> tuple[int, int] | None:
    """(start, end) of region `name` in `body`, marks included; None if absent."""
    starts = [m for m in _BEGIN_RE.finditer(body) if m.group("name") == name]
    if not starts:
        return None
    if len(starts) > 1:
        raise LinecalError(None, f"region {name!r} is marked twice", "keep one pair of marks")
    end = body.find(END, starts[0].end())
    if end < 0:
        raise LinecalError(None, f"region {name!r} has no end mark {END}", f"add {END}")
    return starts[0].start(), end + len(END)


def replace_block(body: str, name: str, text: str) -> str:
    """`body` with region `name` holding `text` (the region appended at the end if absent)."""
    block = f"{BEGIN.format(name=name)}\n{text.rstrip()}\n{END}"
    span = _region(body, name)
    if span is None:
        return body.rstrip("\n") + "\n\n" + block + "\n"
    return body[: span[0]] + block + body[span[1] :]


def summary_commit(git) -> str:
    """'made at commit <12 hex digits>', with ' with uncommitted changes' where the tree
    was dirty (`linecal.provenance.git_state`): in a benchmark summary's first line, where
    `made_at` reads it back."""
    dirty = " with uncommitted changes" if git["dirty"] else ""
    return f"made at commit {str(git['commit'])[:12]}{dirty}"


def write_summary(out: Path, text: str, doc=None, region: str | None = None) -> None:
    """A benchmark's `text` as out/summary.md and, with `doc`, as its region `region`."""
    from linecal.fileio import write_text_atomic

    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "summary.md", text)
    if doc is not None:
        write_block(doc, region, text)


def write_block(page: str | Path, name: str, text: str) -> None:
    """Replace region `name` of `page` with `text` (atomically; see `replace_block`)."""
    page = Path(page)
    try:
        body = page.read_text()
        new = replace_block(body, name, text)
    except LinecalError as e:
        raise LinecalError(page, e.problem, e.fix) from None
    if new != body:
        write_text_atomic(page, new)


# ------------------------------------------------------------------- sources -----


def section(text: str, heading: str) -> str:
    """The section of markdown `text` under the heading line `heading` (e.g. "### Scale"),
    to the next heading of its level or above, the heading itself left out."""
    level = len(heading) - len(heading.lstrip("#"))
    lines = text.splitlines()
    try:
        start = lines.index(heading) + 1
    except ValueError:
        raise LinecalError(None, f"no heading {heading!r}", "fix BLOCKS or the file") from None
    end = next(
        (
            i
            for i in range(start, len(lines))
            if lines[i].startswith("#") and len(lines[i]) - len(lines[i].lstrip("#")) <= level
        ),
        len(lines),
    )
    return "\n".join(lines[start:end]).strip("\n") + "\n"


def quote(heading: str | None = None) -> Callable[[Path], str]:
    """A maker: the file's text, or its section under `heading`."""

    def make(path: Path) -> str:
        text = path.read_text()
        return text if heading is None else section(text, heading)

    return make


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _num(value: str) -> float:
    try:
        return float(value)
    except ValueError:
        return math.nan


def _mean_sd(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return "-"
    sd = statistics.stdev(v) if len(v) > 1 else math.nan
    return f"{statistics.fmean(v):+.3g} +- {sd:.2g}"


def truth_by_lens(path: Path) -> str:
    """Per lens, from accuracy_vs_truth.csv: the mean +- sd over its sessions of each
    method's fx and u0 error, the generalised fit's mean stated sigma (error / its
    error in sigmas), and the largest distortion error of either."""
    rows = _rows(path)
    lenses = list(dict.fromkeys(r["lens"] for r in rows))
    out = [
        "| lens | sessions | paper fx error, px | paper u0 error, px | fit fx error, px "
        "(mean stated sigma) | fit u0 error, px (mean stated sigma) | largest distortion "
        "error, px: fit (paper) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]

    def sigma(rs, err, z):
        s = [_num(r[err]) / _num(r[z]) for r in rs if _num(r[z]) not in (0.0,)]
        s = [abs(x) for x in s if math.isfinite(x)]
        return f"{statistics.fmean(s):.2g}" if s else "-"

    def worst(rs, col):
        v = [_num(r[col]) for r in rs if math.isfinite(_num(r[col]))]
        return f"{max(v):.3g}" if v else "-"

    for lens in lenses:
        rs = [r for r in rows if r["lens"] == lens]
        cells = [
            lens,
            str(len(rs)),
            _mean_sd([_num(r["fx_err_px"]) for r in rs]),
            _mean_sd([_num(r["u0_err_px"]) for r in rs]),
            f"{_mean_sd([_num(r['mrcal_fx_err_px']) for r in rs])} "
            f"({sigma(rs, 'mrcal_fx_err_px', 'mrcal_fx_err_sigma')})",
            f"{_mean_sd([_num(r['mrcal_u0_err_px']) for r in rs])} "
            f"({sigma(rs, 'mrcal_u0_err_px', 'mrcal_u0_err_sigma')})",
            f"{worst(rs, 'mrcal_distortion_err_px')} ({worst(rs, 'distortion_err_px')})",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def speed_floor(path: Path) -> str:
    """From the speed benchmark's floor.csv: every run against the floor on its sessions."""
    out = [
        "| run | sessions | s per session | floor, s per session | x the floor | CPU x the "
        "floor | load |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in _rows(path):
        cells = [r["run"], r["sessions"], r["workflow_per_session_s"]]
        cells += [r["floor_per_session_s"], f"**{r['ratio']}**", r["cpu_ratio"], r["load"]]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _cells(values: list[float], fmt: str = "+.3g") -> str:
    return ", ".join("no result" if not math.isfinite(v) else f"{v:{fmt}}" for v in values)


def beyond_by_lens(path: Path) -> str:
    """Per lens, from a run's accuracy_vs_truth.csv and the crosscheck.csv beside it
    (config/beyond.yaml's run): each session's paper fx error, the fit's fx error (in its
    stated sigmas), u0 error and projection-centre offset c_z (+- its mean sigma)."""
    rows = _rows(path)
    offsets = {r["path"]: r for r in _rows(path.with_name("crosscheck.csv"))}
    out = [
        "| lens | paper fx error, px | fit fx error, px (in its sigmas) | fit u0 error, px "
        "| fit offset c_z, mm |",
        "|---|---|---|---|---|",
    ]
    for lens in dict.fromkeys(r["lens"] for r in rows):
        rs = [r for r in rows if r["lens"] == lens]
        cz = [offsets.get(r["path"], {}) for r in rs]
        cz_sigma = [_num(c.get("axis_offset_z_sigma_mm", "")) for c in cz]
        cz_sigma = [v for v in cz_sigma if math.isfinite(v)]
        cells = [
            lens,
            _cells([_num(r["fx_err_px"]) for r in rs]),
            f"{_cells([_num(r['mrcal_fx_err_px']) for r in rs])} "
            f"({_cells([_num(r['mrcal_fx_err_sigma']) for r in rs], '+.1f')})",
            _cells([_num(r["mrcal_u0_err_px"]) for r in rs]),
            _cells([_num(c.get("axis_offset_z_mm", "")) for c in cz], ".3g")
            + (f" +- {statistics.fmean(cz_sigma):.1g}" if cz_sigma else ""),
        ]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def mount_table(path: Path) -> str:
    """From the mount benchmark's <variant>.csv (benchmarks.bench_mount.SUMMARY_COLUMNS):
    per lens and offset, the joint fit's spread over its bound, stated sigma, RMS error
    and coverage, and the better single session's sigma."""
    out = [
        "| lens | c_z | converged | fx spread / bound | u0 spread / bound | fx sigma, px (%) "
        "| single fx sigma, px (%) | fx error RMS, px (%) | u0 error RMS, px "
        "| within 2 sigma (fx, u0) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]

    def px_pct(r, key):
        return f"{_num(r[key + '_px']):.3g} ({_num(r[key + '_pct']):.2g} %)"

    for r in _rows(path):
        n = r["converged"]
        cells = [
            r["lens"],
            f"{_num(r['c_z_mm']):g} mm",
            f"{n}/{r['seeds']}",
            f"{_num(r['fx_spread_over_bound']):.2f}",
            f"{_num(r['u0_spread_over_bound']):.2f}",
            px_pct(r, "fx_sigma"),
            px_pct(r, "single_fx_sigma"),
            px_pct(r, "fx_err_rms"),
            f"{_num(r['u0_err_rms_px']):.3g}",
            f"{r['fx_within_2sigma']}/{n}, {r['u0_within_2sigma']}/{n}",
        ]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def handover_round_trip(path: Path) -> str:
    """The workflow's hand-over files of one session (`path` its pixel_to_angle.vnl)
    against mrcal's projection of its camera.cameramodel: the table's angles, the LUT's
    pinhole rays, opencv.yaml through cv2.projectPoints, and linecal.load's round trip
    pixel(angle(u)) - u; the largest difference of each over the line, in px."""
    import cv2
    import mrcal
    import numpy as np

    from linecal.tools import handover

    folder = path.parent
    results = folder.parent
    cal = handover.load(results)
    intrinsics = mrcal.cameramodel(str(results / "camera.cameramodel")).intrinsics()

    def projected(angle_rad):
        rays = np.stack([np.sin(angle_rad), 0 * angle_rad, np.cos(angle_rad)], 1)
        return mrcal.project(rays, *intrinsics)[:, 0]

    table = np.loadtxt(folder / handover.FILES["table"])
    lut = np.loadtxt(folder / handover.FILES["lut"])
    inside = lut[:, 2] > 0
    pinhole = np.arctan((lut[inside, 0] - cal.u0_px) / cal.fx_px)
    fs = cv2.FileStorage(str(folder / handover.FILES["opencv"]), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    x = np.tan(np.radians(table[:, 1]))
    points = np.stack([x, 0 * x, 1 + 0 * x], 1).reshape(-1, 1, 3)
    q, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, dist)
    u = table[:, 0]
    rows = (
        (
            "pixel_to_angle.vnl: mrcal.project at angle_deg - u_px",
            projected(np.radians(table[:, 1])) - u,
        ),
        (
            "resample_lut.vnl: mrcal.project of the pinhole ray - u_source_px",
            projected(pinhole) - lut[inside, 1],
        ),
        ("opencv.yaml: cv2.projectPoints - u_px", q[:, 0, 0] - u),
        ("linecal.load: pixel(angle(u)) - u", cal.pixel(cal.angle(u)) - u),
    )
    name = "/".join(results.parts[-3:])
    out = [
        f"The workflow's hand-over files of `{name}` (rule handover; no refit) against",
        "mrcal's projection of its camera.cameramodel, over every pixel of the line:",
        "",
        "| file: check | largest difference, px |",
        "|---|---:|",
    ]
    out += [f"| {label} | {float(np.max(np.abs(d))):.1e} |" for label, d in rows]
    sigma = cal.sigma_angle(u)
    out += [
        "",
        f"sigma_angle over the line: {float(sigma.min()):.4f}-{float(sigma.max()):.4f} deg.",
    ]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------- sentences -----
# The prose's measured figures, made from the file they are measured in.


def _mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and its standard error (sd / sqrt(n)) of the finite `values`."""
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return math.nan, math.nan
    se = statistics.stdev(v) / math.sqrt(len(v)) if len(v) > 1 else math.nan
    return statistics.fmean(v), se


def crosscheck_verdicts(path: Path) -> str:
    """From a run's crosscheck.csv (and the failed_sessions.csv beside it): the sessions
    calibrated and failed, the method each calibration recommends, and in how many the
    two methods agree within crosscheck.LIMIT_SIGMA and the fit's split halves agree."""
    from linecal.crosscheck import LIMIT_SIGMA

    failed_csv = path.with_name("failed_sessions.csv")
    failed = {r["session_path"] for r in _rows(failed_csv)} if failed_csv.is_file() else set()
    rows = [r for r in _rows(path) if r["path"] not in failed]
    n = len(rows)
    chosen = Counter(r["recommended"] or "none" for r in rows)
    agree = sum(r["verdict"] == "agree" for r in rows)
    halves = [r["cv_ok"].lower() for r in rows if r["cv_ok"].lower() in ("true", "false")]
    methods = ", ".join(f"{m} in {k}" for m, k in sorted(chosen.items()))
    return (
        f"{n} sessions calibrated and {len(failed)} failed (`{failed_csv.name}`); the "
        f"recommended method: {methods or 'none'}; the two methods agree within "
        f"{LIMIT_SIGMA:g} sigma in {agree} of {n} (verdict `agree`); the fit's split halves "
        f"agree in {halves.count('true')} of the {len(halves)} sessions split.\n"
    )


def paper_rule(paths: list[Path]) -> str:
    """From each session's paper.yaml: per lens folder, the sessions where the paper's
    stop rule (`stop_rule.met`: every parameter changing by less than `rel_tol` within
    `max_rounds` rounds, Sections 2.2 and 2.4) was met; the thresholds from the files'
    provenance (config `paper_solver`)."""
    met: dict[str, list[bool]] = {}
    rules = set()
    for p in paths:
        doc = safeyaml.read_mapping(p, "a paper result")
        rule = (doc.get("paper") or {}).get("stop_rule") or {}
        met.setdefault(p.parent.parent.name, []).append(rule.get("met") is True)
        solver = ((doc.get("provenance") or {}).get("config") or {}).get("paper_solver") or {}
        rules.add((solver.get("rel_tol"), solver.get("max_rounds")))
    n = sum(len(v) for v in met.values())
    k = sum(sum(v) for v in met.values())
    said = "; ".join(
        f"{100 * tol:g} % within {rounds} rounds" if tol is not None else "not recorded"
        for tol, rounds in sorted(rules, key=str)
    )
    per_lens = ", ".join(f"{lens} {sum(v)} of {len(v)}" for lens, v in sorted(met.items()))
    return f"The paper's stop rule ({said}) is met in {k} of {n} sessions: {per_lens}.\n"


def paper_u0_bias(path: Path) -> str:
    """From accuracy_vs_truth.csv: per lens, the mean u0 error of the paper's method and of
    the fit, each +- its standard error over the sessions; the lenses where it is beyond
    twice that (a bias beyond the sessions' noise)."""
    rows = _rows(path)
    parts, biased = [], {"paper": [], "fit": []}
    for lens in dict.fromkeys(r["lens"] for r in rows):
        rs = [r for r in rows if r["lens"] == lens]
        cells = []
        for method, col in (("paper", "u0_err_px"), ("fit", "mrcal_u0_err_px")):
            mean, se = _mean_se([_num(r[col]) for r in rs])
            cells.append(f"{method} {mean:+.3g} +- {se:.2g} px")
            if math.isfinite(se) and abs(mean) > 2 * se:
                biased[method].append(lens)
        parts.append(f"{lens} {', '.join(cells)}")
    beyond = "; ".join(f"the {m}'s at {', '.join(v) or 'no lens'}" for m, v in biased.items())
    return (
        f"Mean `u0` error +- its standard error over the sessions: {'; '.join(parts)}. "
        f"Beyond twice its standard error: {beyond}.\n"
    )


def mount_summary(path: Path, targets: bool = True) -> str:
    """From a mount benchmark's <variant>.csv: the joint fits converged, their spread over
    the joint bound, their coverage, fx's sigma against the better single session's per
    lens; with `targets`, issue 12's figures to beat (benchmarks.targets)."""
    from benchmarks.targets import MOUNT_FIGURES_TO_BEAT

    rows = _rows(path)
    conv = sum(int(r["converged"]) for r in rows)
    seeds = sum(int(r["seeds"]) for r in rows)

    def span(values, fmt=".2f"):
        v = [x for x in values if math.isfinite(x)]
        low, high = (f"{min(v):{fmt}}", f"{max(v):{fmt}}") if v else ("-", "-")
        return low if low == high else f"{low}-{high}"

    spread = {q: span([_num(r[f"{q}_spread_over_bound"]) for r in rows]) for q in ("fx", "u0")}
    within = {q: sum(int(r[f"{q}_within_2sigma"]) for r in rows) for q in ("fx", "u0")}
    gains = []
    for lens in dict.fromkeys(r["lens"] for r in rows):
        rs = [r for r in rows if r["lens"] == lens]
        ratio = span([_num(r["single_fx_sigma_px"]) / _num(r["fx_sigma_px"]) for r in rs], ".3g")
        sigma = span([_num(r["fx_sigma_px"]) for r in rs], ".2g")
        pct = span([_num(r["fx_sigma_pct"]) for r in rs], ".2g")
        gains.append(f"{lens} {ratio}x ({sigma} px, {pct} %)")
    out = (
        f"{conv} of {seeds} joint fits converged; their `fx` and `u0` spread are "
        f"{spread['fx']} and {spread['u0']} of the joint Cramer-Rao bound; within 2 sigma "
        f"(95 % expected): `fx` {within['fx']}, `u0` {within['u0']} of {conv}; `fx`'s sigma "
        f"is smaller than the better single session's by: {'; '.join(gains)}."
    )
    if targets:
        figures = []
        for lens, what, checks in MOUNT_FIGURES_TO_BEAT:
            rs = [r for r in rows if r["lens"] == lens]
            if not rs:
                continue
            worst = {k: max(_num(r[k]) for r in rs) for k, _ in checks}
            ok = all(worst[k] < limit for k, limit in checks)
            said = ", ".join(f"{k} at most {worst[k]:.2g}" for k, _ in checks)
            figures.append(f"{what}: {said} ({'met' if ok else 'missed'})")
        out += " Issue 12's figures to beat: " + "; ".join(figures) + "."
    return out + "\n"


def drift_table(paths: list[Path]) -> str:
    """From each lens label's drift.json (rule drift; in the labels' numeric order): its
    verdict, its sessions, and the newest session against the reference (the first by
    captured date) and the pair farthest apart in combined sigmas: largest |diff|, in
    sigmas, the fitted pan turn."""
    out = [
        "| lens | verdict | sessions | pair | largest \\|diff\\|, px | in combined sigmas "
        "| turn, deg |",
        "|---|---|---:|---|---:|---:|---:|",
    ]

    def cell(value, fmt):
        return "-" if value is None else f"{value:{fmt}}"

    def label_order(path):  # 6mm before 16mm
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.parent.name)]

    for p in sorted(paths, key=label_order):
        failed = failure.read(p)  # every session of the label failed
        if failed is not None:
            out.append(f"| {p.parent.name} | failed: {failed.problem} | - | - | - | - | - |")
            continue
        doc = json.loads(p.read_text())
        diffs = doc.get("diffs") or []
        pairs = {"newest": diffs[-1]} if diffs else {}
        far = max(diffs, key=lambda d: d.get("max_sigmas") or 0.0) if diffs else None
        if far is not None and far is not diffs[-1]:
            pairs["farthest"] = far
        n = len((doc.get("history") or {}).get("sessions") or [])
        if not pairs:
            out.append(f"| {doc['lens']} | {doc['verdict']} | {n} | - | - | - | - |")
        for kind, d in pairs.items():
            cells = [
                doc["lens"],
                doc["verdict"],
                str(n),
                f"{kind}: {d['session']} against {d['against']}",
                cell(d.get("max_abs_diff_px"), ".3g"),
                cell(d.get("max_sigmas"), ".2g"),
                cell(d.get("rotation_deg"), "+.3g"),
            ]
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


@dataclass(frozen=True)
class Block:
    """One generated region: `page` relative to the repository's root, `source` to the
    results folder (config results_dir): a file (`make` takes its path) or, with a `*`,
    a pattern (`make` takes the list of its files, sorted)."""

    page: str
    name: str
    source: str
    make: Callable[[Path], str]
    commit_in: str | None = None  # a file without provenance: the file stating its commit
    config: str | None = None  # made by a run of this config file: `source` in its results_dir

    def folder(self, results: str | Path) -> Path:
        """The results folder `source` is in: `results`, or that of `config`'s run."""
        if self.config is None:
            return Path(results)
        return Path(safeyaml.read_mapping(ROOT / self.config, "the config")["results_dir"])

    @property
    def pattern(self) -> bool:
        return "*" in self.source

    def files(self, results: str | Path) -> list[Path]:
        """The source files that exist in `results` (none: the region is kept)."""
        folder = self.folder(results)
        if self.pattern:
            return sorted(p for p in folder.glob(self.source) if p.is_file())
        path = folder / self.source
        return [path] if path.is_file() else []


TABLES = "tables"
# the head benchmark's regions (issue 22): its default run, then one per open target
HEAD_REGIONS = (
    "head",
    "head-stated",
    "head-row-stated",
    "head-row-unstated",
    "head-coverage",
    "head-iid",
    "head-tilt-over-pan",
    "head-mount",
    "head-cx",  # the projection centre's sideways offset drawn per seed (--axis-offset-x-sd-mm)
    "head-cx-iid",
    "head-cx-prior",  # head-cx with the held globals' prior in the bound (the Bayesian bound)
    "head-prior",  # the same without the drawn c_x (head-stated's sessions)
    "head-cx-refit",  # head-cx at 6/8 mm, the allowance the refit's where psi_s is free
    "head-cx-refit-iid",
    "head-cx-refit-contract",  # with c_x drawn, the allowance's own error (--systematic 3)
    "head-cx-contract",  # the same at 6-35 mm with the yaw branch's share, --recommend
    "head-cx-contract-08",  # its 8 mm row: every seed's answer of record, converged or not
    "head-cx-contract-shapes",  # head-cx-contract, the shapes estimated (--estimate-shapes)
    "head-cx-contract-shapes-yaw",  # the same, the board's common yaw drawn (--board-yaw-sd-deg)
    "head-cx-contract-rendered",  # head-cx-contract's seeds rendered through the edge stage
    "head-cx-contract-rendered-shapes",  # the same, the shapes estimated (--estimate-shapes)
    "head-mount-contract",  # the two-distance mount on the allowance's own error model
    "head-mount-contract-shapes",  # the same, the shapes estimated (--estimate-shapes)
    "head-mount-board",  # the mount after the board rows' per-stripe normal distance
    "allowance-contract",
    "allowance-split",
    "allowance-iid",
    "allowance-contract-shapes",  # allowance-contract and -iid, the shapes estimated
    "allowance-iid-shapes",
    "allowance-decision",  # benchmarks/psi_decision.py: the psi_s decision, diagnosed
    "allowance-decision-before",
    "allowance-gear",
    "head-unstated",  # benchmarks/unstated_head.py: the head left out
)
ACCURACY = "benchmarks/accuracy"
SPEED = "benchmarks/speed"
MOUNT = "benchmarks/mount"
BLOCKS = (
    Block("docs/results.md", "default-data", f"{TABLES}/accuracy_vs_truth.csv", truth_by_lens),
    Block(
        "docs/results.md", "default-data-verdicts", f"{TABLES}/crosscheck.csv", crosscheck_verdicts
    ),
    Block("docs/results.md", "table4", f"{TABLES}/table4.md", quote()),
    Block("docs/results.md", "paper-rule", "sessions/**/paper.yaml", paper_rule),
    Block("docs/results.md", "paper-u0-bias", f"{TABLES}/accuracy_vs_truth.csv", paper_u0_bias),
    # the speed benchmark's summary.md states its commit (its Configuration line)
    Block("docs/results.md", "speed", f"{SPEED}/floor.csv", speed_floor, f"{SPEED}/summary.md"),
    Block(
        "docs/benchmarks/speed.md",
        "speed-summary",
        f"{SPEED}/summary.md",
        quote(),
        f"{SPEED}/summary.md",
    ),
    *(
        Block("docs/benchmarks/accuracy.md", f"accuracy-{name}", f"{ACCURACY}/{file}", quote())
        for name, file in (
            ("sessions", "sessions.md"),
            ("fixed-pattern", "fixed_pattern.md"),
            ("mount", "mount.md"),
            ("head-factor", "head.md"),
            ("targets", "targets.md"),
        )
    ),
    Block(
        "docs/benchmarks/accuracy.md",
        "realism",
        "benchmarks/realism/summary.md",
        quote(),
    ),
    Block(
        "docs/results.md",
        "beyond",
        f"{TABLES}/accuracy_vs_truth.csv",
        beyond_by_lens,
        config="config/beyond.yaml",
    ),
    Block(
        "docs/results.md",
        "beyond-verdicts",
        f"{TABLES}/crosscheck.csv",
        crosscheck_verdicts,
        config="config/beyond.yaml",
    ),
    Block("docs/results.md", "mount-summary", f"{MOUNT}/two-distances.csv", mount_summary),
    # benchmarks/bench_mount.py --out: one file per variant
    *(
        Block("docs/benchmarks/mount.md", f"mount-{name}", f"{MOUNT}/{name}.csv", mount_table)
        for name in ("two-distances", "rendered", "one-distance")
    ),
    *(
        Block("docs/benchmarks/mount.md", f"mount-{name}-reading", f"{MOUNT}/{name}.csv", make)
        for name, make in (
            ("two-distances", mount_summary),
            ("rendered", mount_summary),
            ("one-distance", partial(mount_summary, targets=False)),
        )
    ),
    *(  # benchmarks/head.py --region NAME: its summary.md under benchmarks/NAME
        Block("docs/benchmarks/accuracy.md", name, f"benchmarks/{name}/summary.md", quote())
        for name in HEAD_REGIONS
    ),
    Block(
        "docs/tools.md",
        "handover",
        "sessions/synthetic/16mm/s01/handover/pixel_to_angle.vnl",
        handover_round_trip,
    ),
    Block("docs/tools.md", "drift", "drift/*/drift.json", drift_table),
    Block(
        "docs/tools.md",
        "verify",
        "benchmarks/verify/summary.md",
        quote(),
        "benchmarks/verify/summary.md",
    ),
    Block(
        "docs/tools.md",
        "plan",
        "benchmarks/plan/summary.md",
        quote(),
        "benchmarks/plan/summary.md",
    ),
)


_STATED_COMMIT = re.compile(r"\bcommit ([0-9a-f]{7,40})( with uncommitted changes)?")
# a source made with uncommitted changes: said in bold in its region's first line
DIRTY = "**with uncommitted changes: no commit reproduces it; rerun it at a clean commit**"


def made_at(source: Path, commit_in: Path | None = None) -> str:
    """The commit `source` was made at: its provenance's, else the one `commit_in` states
    ("commit <sha>"), else said to be unrecorded (with the checkout's, for reference)."""
    git = (provenance.inspect(source).block or {}).get("git") or {}
    if git.get("commit"):
        dirty = f" {DIRTY}" if git.get("dirty") else ""
        return f"made at commit {str(git['commit'])[:7]}{dirty} (its provenance)"
    stated = _STATED_COMMIT.search(commit_in.read_text()) if commit_in else None
    if stated:
        dirty = f" {DIRTY}" if stated.group(2) else ""
        return f"made at commit {stated.group(1)[:7]}{dirty} ({commit_in.name})"
    here = provenance.git_state(ROOT)
    dirty = " with uncommitted changes" if here["dirty"] else ""
    return f"its commit not recorded (the docs made at {str(here['commit'])[:7]}{dirty})"


def made_at_all(paths: list[Path]) -> str:
    """`made_at` of a pattern's files: one phrase if they agree, else each with its count."""
    said = Counter(made_at(p).replace(" (its provenance)", "") for p in paths)
    if len(said) == 1:
        return f"{next(iter(said))} (their provenance)"
    return "; ".join(f"{n} {what}" for what, n in sorted(said.items())) + " (their provenance)"


def sources(results: str | Path, blocks=BLOCKS) -> list[str]:
    """The source files of `blocks` that exist in `results` (rule docs' inputs)."""
    return [str(p) for b in blocks for p in b.files(results)]


def generate(results: str | Path, root: Path = ROOT, blocks=BLOCKS) -> list[str]:
    """Fill every region of `blocks` whose source exists in `results` (pages under
    `root`); a line per region saying what was done. Every page is made before any is
    written: a source that cannot be read, or a page's broken marks, leaves every page
    as it was."""
    done, texts = [], {}
    for b in blocks:
        source = b.folder(results) / b.source
        files = b.files(results)
        if not files:
            done.append(f"- {b.page} `{b.name}`: kept as it is ({source} does not exist)")
            continue
        try:
            text = b.make(files) if b.pattern else b.make(source)
        except (LinecalError, KeyError, ValueError, TypeError) as e:
            mine = isinstance(e, LinecalError)
            problem = e.problem if mine else f"cannot be read: {e!r}"
            fix = e.fix if mine else "rerun what writes it"
            raise LinecalError((e.path if mine else None) or source, problem, fix) from None
        commit_in = b.folder(results) / b.commit_in if b.commit_in else None
        if b.pattern:
            where, named = made_at_all(files), f"`{source}` ({len(files)} files)"
        else:
            where = made_at(source, commit_in if commit_in and commit_in.is_file() else None)
            named = f"`{source}`"
        texts[b] = f"_Generated by `make docs` from {named}, {where}._\n\n{text}"
        flag = "WARNING, made with uncommitted changes: " if DIRTY in where else ""
        done.append(f"- {b.page} `{b.name}`: {flag}from {named}, {where}")
    pages: dict[Path, tuple[str, str]] = {}  # page: (its text now, its text to be)
    for b, text in texts.items():
        page = root / b.page
        body = pages[page][1] if page in pages else page.read_text()
        try:
            pages[page] = (pages.get(page, (body,))[0], replace_block(body, b.name, text))
        except LinecalError as e:
            raise LinecalError(page, e.problem, e.fix) from None
    for page, (old, new) in pages.items():
        if new != old:
            write_text_atomic(page, new)
    return done


def record_text(done: list[str]) -> str:
    return "# Generated regions of the docs (make docs)\n\n" + "\n".join(done) + "\n"


def write_docs(results: str | Path, record: str | Path, root: Path = ROOT) -> None:
    """Rule docs: `generate` from `results` into the pages under `root`, and its record
    (what was done per region) written to `record`."""
    write_text_atomic(record, record_text(generate(results, root)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=ROOT / "results")
    ap.add_argument("--record", type=Path, default=None, help="write what was done here")
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    text = record_text(generate(args.results))
    print(text)
    if args.record is not None:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.record, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
