"""The generated regions of the docs: measured tables filled from results files.

    python -m benchmarks.docpages --results results --record results/logs/docs/regions.md
    make docs        # the same through rule docs (snakemake docs)

A page marks a region by name; what is between the marks is made from files under
results/ (the prose around it stays hand-written):

    <!-- generated: NAME (make docs; do not edit) -->
    ...
    <!-- /generated -->

BLOCKS declares every region once: its page, its name, the results file it is made
from and how (`quote`: the file, or one of its sections; or a function of the file).
Each region opens with the line naming its file and the commit that file was made at
(its provenance's git commit; a file without provenance: the checkout's commit when
the region was made, said so). A region whose file does not exist is left as it is,
and the record says so: `make docs` refreshes what results/ holds, it runs nothing.
The realism suite writes its region with the same `write_block` (realism.py --doc).
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import statistics
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from linecal import provenance, safeyaml
from linecal.errors import LinecalError
from linecal.fileio import write_text_atomic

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


@dataclass(frozen=True)
class Block:
    """One generated region: `page` relative to the repository's root, `source` to the
    results folder (config results_dir)."""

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


TABLES = "tables"
# the head benchmark's regions (issue 22): its default run, then one per open target
HEAD_REGIONS = (
    "head",
    "head-row-stated",
    "head-row-unstated",
    "head-coverage",
    "head-iid",
    "head-tilt-over-pan",
    "head-mount",
)
ACCURACY = "benchmarks/accuracy"
SPEED = "benchmarks/speed"
MOUNT = "benchmarks/mount"
BLOCKS = (
    Block("docs/results.md", "default-data", f"{TABLES}/accuracy_vs_truth.csv", truth_by_lens),
    Block("docs/results.md", "table4", f"{TABLES}/table4.md", quote()),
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
    # benchmarks/bench_mount.py --out: one file per variant
    *(
        Block("docs/benchmarks/mount.md", f"mount-{name}", f"{MOUNT}/{name}.csv", mount_table)
        for name in ("two-distances", "rendered", "one-distance")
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


def made_at(source: Path, commit_in: Path | None = None) -> str:
    """The commit `source` was made at: its provenance's, else the one `commit_in` states
    ("commit <sha>"), else said to be unrecorded (with the checkout's, for reference)."""
    git = (provenance.inspect(source).block or {}).get("git") or {}
    if git.get("commit"):
        dirty = " with uncommitted changes" if git.get("dirty") else ""
        return f"made at commit {str(git['commit'])[:7]}{dirty} (its provenance)"
    stated = _STATED_COMMIT.search(commit_in.read_text()) if commit_in else None
    if stated:
        return f"made at commit {stated.group(1)[:7]}{stated.group(2) or ''} ({commit_in.name})"
    here = provenance.git_state(ROOT)
    dirty = " with uncommitted changes" if here["dirty"] else ""
    return f"its commit not recorded (the docs made at {str(here['commit'])[:7]}{dirty})"


def sources(results: str | Path, blocks=BLOCKS) -> list[str]:
    """The source files of `blocks` that exist in `results` (rule docs' inputs)."""
    paths = [b.folder(results) / b.source for b in blocks]
    return [str(p) for p in paths if p.is_file()]


def generate(results: str | Path, root: Path = ROOT, blocks=BLOCKS) -> list[str]:
    """Fill every region of `blocks` whose source exists in `results` (pages under
    `root`); a line per region saying what was done. Every page is made before any is
    written: a source that cannot be read, or a page's broken marks, leaves every page
    as it was."""
    done, texts = [], {}
    for b in blocks:
        source = b.folder(results) / b.source
        if not source.is_file():
            done.append(f"- {b.page} `{b.name}`: kept as it is ({source} does not exist)")
            continue
        try:
            text = b.make(source)
        except (LinecalError, KeyError, ValueError) as e:
            problem = e.problem if isinstance(e, LinecalError) else f"cannot be read: {e!r}"
            fix = e.fix if isinstance(e, LinecalError) else "rerun what writes it"
            raise LinecalError(source, problem, fix) from None
        commit_in = b.folder(results) / b.commit_in if b.commit_in else None
        where = made_at(source, commit_in if commit_in and commit_in.is_file() else None)
        texts[b] = f"_Generated by `make docs` from `{source}`, {where}._\n\n{text}"
        done.append(f"- {b.page} `{b.name}`: from {source}, {where}")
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
