"""Audit every result against its provenance: are its inputs and its own bytes unchanged?

    findings = audit("results", root=".")             # one Finding per result file
    write_audit("results", "audit.md", "audit.csv", data_dir="data")   # the report and CSV
    verdict("results/audit/audit.csv")                # 0 when every result is ok, else 1

Read-only on the results folder. One verdict per result file (everything
under it except logs/, failed/, the timings in benchmarks/rules/ and
benchmarks/speed/, the audit's own outputs, *.provenance.yaml sidecars and
.*.tmp files):

- ok:       its digest and every recorded input's SHA-256 still match;
- stale:    an input's SHA-256 differs from the recorded one, or a result it
            was made from is stale;
- orphaned: a recorded input no longer exists (or a result it was made from
            is orphaned);
- altered:  the file no longer matches its own digest (edited after writing);
- unknown:  the file carries no provenance (no block, no comment line, no sidecar).

When several apply, altered > orphaned > stale. Relative input paths are
resolved against `root` (where Snakemake runs). With a data folder, the
report also lists the data sessions that no result was made from.
`state_digest` is the stat-only digest of both trees that reruns the
audit_report rule exactly when a file changed. `CurrentCheck` asks the same of
single results and the chain they were made from, adding the settings each
stage was run with (the tables after a partial run use it).
"""

import csv
import hashlib
import io
import json
import logging
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from linecal import fileio, provenance

LOG = logging.getLogger(__name__)

VERDICTS = ("ok", "stale", "orphaned", "altered", "unknown")
SEVERITY = {"ok": 0, "stale": 1, "orphaned": 2, "altered": 3, "unknown": 4}
PROPAGATED = ("stale", "orphaned")  # verdicts a result passes on to those made from it


@dataclass
class Finding:
    """The verdict on one result file; `reasons` are (verdict, text), worst first."""

    path: Path
    rel: str
    inspection: provenance.Inspection
    reasons: list[tuple[str, str]] = field(default_factory=list)
    upstream: list[Path] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        if self.inspection.kind is None:
            return "unknown"
        return max((v for v, _ in self.reasons), key=SEVERITY.get, default="ok")

    @property
    def reason(self) -> str:
        ordered = sorted(self.reasons, key=lambda r: -SEVERITY[r[0]])
        return "; ".join(text for _, text in ordered)


# folders of the results that hold no results: job logs, failure records
# (results/failed/<session>/<stage>.yaml), the audit's own reports, and timings,
# which differ run to run (the rules' benchmark: files, the speed benchmark;
# results/benchmarks/accuracy holds results with provenance and is audited)
NOT_RESULTS = ("logs", "failed", "audit", "benchmarks/rules", "benchmarks/speed")
_NOT_RESULTS_PARTS = tuple(tuple(p.split("/")) for p in NOT_RESULTS)


def _in_not_results(rel_parts: tuple[str, ...]) -> bool:
    """Whether a path (parts relative to the results folder) lies in a NOT_RESULTS folder."""
    return any(rel_parts[: len(d)] == d for d in _NOT_RESULTS_PARTS)


def _short(digest: str | None) -> str:
    return (digest or "none")[:12]


def _skip(rel_parts: tuple[str, ...]) -> bool:
    name = rel_parts[-1]
    return (
        _in_not_results(rel_parts)
        or rel_parts == ("report.html",)  # snakemake --report: a view of the results
        or name.endswith(provenance.SIDECAR_SUFFIX)
        or (name.startswith(".") and name.endswith(".tmp"))
    )


def _walk(directory: Path):
    """Every file below `directory` as (path, parts relative to it), in sorted order."""
    for dirpath, dirnames, filenames in os.walk(directory):
        dirnames.sort()
        for name in sorted(filenames):
            path = Path(dirpath) / name
            yield path, path.relative_to(directory).parts


def result_files(results_dir: str | Path, exclude=()) -> list[Path]:
    """The files under `results_dir` that the audit judges, sorted."""
    skip = {os.path.abspath(p) for p in exclude}
    return [
        path
        for path, parts in _walk(Path(results_dir))
        if not _skip(parts) and os.path.abspath(path) not in skip
    ]


class Hasher:
    """SHA-256 of files by absolute path, each file read once; None if not a file."""

    def __init__(self):
        self.cache: dict[str, str | None] = {}

    def __call__(self, path: Path) -> str | None:
        key = os.path.abspath(path)
        if key not in self.cache:
            try:
                self.cache[key] = provenance.sha256_file(key) if os.path.isfile(key) else None
            except OSError:
                self.cache[key] = None
        return self.cache[key]


def _check(path: Path, rel: str, root: Path, hasher: Hasher) -> Finding:
    f = Finding(path, rel, provenance.inspect(path))
    i = f.inspection
    if i.kind is None:
        f.reasons.append(("unknown", "no provenance (no block, no comment line, no sidecar)"))
        return f
    where = {"yaml": "its provenance block", "text": "its ## result-sha256 line"}.get(
        i.kind, f"its sidecar {provenance.sidecar_path(path).name}"
    )
    if not i.block:
        f.reasons.append(("altered", f"{where}: provenance unreadable"))
    elif not i.ok:
        f.reasons.append(
            (
                "altered",
                f"edited after it was written: {where} records {_short(i.recorded)}, "
                f"content is now {_short(i.actual)}",
            )
        )
    inputs = i.block.get("inputs") if i.block else None
    for entry in inputs if isinstance(inputs, list) else []:
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            f.reasons.append(("altered", "a recorded input entry is malformed"))
            continue
        name, given = entry.get("name", "?"), entry["path"]
        resolved = Path(given) if Path(given).is_absolute() else root / given
        f.upstream.append(resolved)
        now = hasher(resolved)
        if now is None:
            f.reasons.append(("orphaned", f"input {name} ({given}) no longer exists"))
        elif now != entry.get("sha256"):
            f.reasons.append(
                (
                    "stale",
                    f"input {name} ({given}) changed: recorded "
                    f"{_short(entry.get('sha256'))}, now {_short(now)}",
                )
            )
    return f


def _propagate(findings: list[Finding]) -> None:
    """A result made from a stale or orphaned result is stale or orphaned too."""
    by_path = {os.path.abspath(f.path): f for f in findings}
    done: dict[str, str] = {}

    def verdict(f: Finding, seen: frozenset) -> str:
        key = os.path.abspath(f.path)
        if key in done:
            return done[key]
        for up in f.upstream:
            g = by_path.get(os.path.abspath(up))
            if g is None or os.path.abspath(up) in seen:
                continue
            v = verdict(g, seen | {key})
            if v in PROPAGATED:
                f.reasons.append((v, f"made from {g.rel}, which is {v}"))
        done[key] = f.verdict
        return done[key]

    for f in findings:
        verdict(f, frozenset())


def audit(results_dir: str | Path, root: str | Path = ".", exclude=()) -> list[Finding]:
    """Verdicts on every result under `results_dir`, sorted by path."""
    results_dir, root = Path(results_dir), Path(root)
    hasher = Hasher()
    findings = [
        _check(p, p.relative_to(results_dir).as_posix(), root, hasher)
        for p in result_files(results_dir, exclude)
    ]
    _propagate(findings)
    return findings


def _same_config(recorded, expected) -> bool:
    """Whether two configuration blocks are equal as plain data (key order aside)."""
    plain = lambda v: json.dumps(fileio.to_plain(v), sort_keys=True)  # noqa: E731
    return plain(recorded) == plain(expected)


class CurrentCheck:
    """Whether results are current: made from the files and settings as they are now.

    A result is current when its own digest and every recorded input's SHA-256
    match, each input that is itself a result (under `results_dir`) is current,
    and, for a stage named in `settings` ({stage: config block as the rule passes
    it}), its recorded configuration equals that block. `why(path)` is "" for a
    current result, else the first reason it is not (files read once each).
    """

    def __init__(self, results_dir, root=".", settings: dict | None = None):
        self.results_dir = os.path.abspath(results_dir)
        self.root = Path(root)
        self.settings = settings or {}
        self.hasher = Hasher()
        self.memo: dict[str, str] = {}

    def _inside(self, path: Path) -> bool:
        return os.path.abspath(path).startswith(self.results_dir + os.sep)

    def why(self, path: str | Path) -> str:
        key = os.path.abspath(path)
        if key not in self.memo:
            self.memo[key] = "part of a provenance cycle"
            self.memo[key] = self._why(Path(path))
        return self.memo[key]

    def _why(self, path: Path) -> str:
        if not path.exists():
            return f"{path} does not exist"
        f = _check(path, path.as_posix(), self.root, self.hasher)
        if f.verdict != "ok":
            return f"{path.name} is {f.verdict}: {f.reason}"
        block = f.inspection.block or {}
        stage = block.get("stage")
        if stage in self.settings and not _same_config(block.get("config"), self.settings[stage]):
            return f"{path.name} was made with other {stage} settings than the config's"
        for up in f.upstream:
            if self._inside(up):
                reason = self.why(up)
                if reason:
                    return f"made from {Path(up).name}, which is not current ({reason})"
        return ""


def unused_sessions(data_dir: str | Path, findings: list[Finding]) -> list[str]:
    """Data sessions (folders with a session.yaml) whose files no result names as input."""
    used = {os.path.abspath(p) for f in findings for p in f.upstream}
    files = list(_walk(Path(data_dir)))
    sessions = {"/".join(parts[:-1]) for _, parts in files if parts[-1] == "session.yaml"}
    sessions.discard("")
    fed = set()
    for path, parts in files:
        if os.path.abspath(path) in used:
            fed.update("/".join(parts[:k]) for k in range(1, len(parts)))
    return sorted(sessions - fed)


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def format_report(
    findings: list[Finding], results_dir, data_dir=None, unused: list[str] | None = None
) -> str:
    """The human-readable Markdown report."""
    counts = Counter(f.verdict for f in findings)
    lines = [f"# Provenance audit of `{Path(results_dir).as_posix()}`", ""]
    if not findings:
        lines += ["No result files found.", ""]
    else:
        summary = ", ".join(f"{counts[v]} {v}" for v in VERDICTS if counts[v])
        lines += [f"{len(findings)} result files: {summary}.", ""]
        lines += ["| verdict | results |", "| --- | ---: |"]
        lines += [f"| {v} | {counts[v]} |" for v in VERDICTS]
        lines.append("")
    bad = [f for f in findings if f.verdict != "ok"]
    if bad:
        lines += ["## Results that are not ok", "", "| result | verdict | reason |"]
        lines.append("| --- | --- | --- |")
        lines += [f"| `{_md(f.rel)}` | {f.verdict} | {_md(f.reason)} |" for f in bad]
        lines.append("")
    elif findings:
        lines += ["Every result matches its recorded inputs and digest.", ""]
    code = Counter()
    for f in findings:
        b = f.inspection.block or {}
        git, sw = b.get("git"), b.get("software")
        if isinstance(git, dict):
            state = {True: "modified", False: "clean", None: "state unknown"}.get(git.get("dirty"))
            sw_text = ", ".join(f"{k} {v}" for k, v in sorted(sw.items())) if sw else ""
            code[(str(git.get("commit")), str(state), sw_text)] += 1
    if code:
        lines += ["## Code and software of record", "", "| commit | tree | software | results |"]
        lines.append("| --- | --- | --- | ---: |")
        for (commit, state, sw_text), n in sorted(code.items()):
            lines.append(f"| `{commit[:12]}` | {state} | {_md(sw_text)} | {n} |")
        lines.append("")
    if data_dir is not None and unused is not None:
        where = f"`{Path(data_dir).as_posix()}`"
        if unused:
            lines += [f"## Sessions in {where} that no result was made from", ""]
            lines += [f"- `{s}`" for s in unused]
        else:
            lines.append(f"Every session in {where} fed at least one result.")
        lines.append("")
    return "\n".join(lines)


def format_csv(findings: list[Finding]) -> str:
    """path,verdict,reason: one row per result file."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["path", "verdict", "reason"])
    for f in findings:
        w.writerow([f.rel, f.verdict, f.reason])
    return buf.getvalue()


def state_digest(results_dir: str | Path, data_dir: str | Path | None = None, exclude=()) -> str:
    """SHA-256 over (relative path, size, mtime_ns) of every file of both trees; stat only.

    Leaves out what the audit ignores and changes on its own: logs/, .*.tmp and
    `exclude` (the audit's outputs), so an unchanged tree gives the same digest.
    """
    skip = {os.path.abspath(p) for p in exclude}
    h = hashlib.sha256()
    for tag, top in (("results", results_dir), ("data", data_dir)):
        if top is None:
            continue
        top = Path(top)
        h.update(f"{tag}\t{'dir' if top.is_dir() else 'missing'}\n".encode())
        for path, parts in _walk(top):
            name = parts[-1]
            if (tag == "results" and _in_not_results(parts)) or (
                name.startswith(".") and name.endswith(".tmp")
            ):
                continue
            if os.path.abspath(path) in skip:
                continue
            try:
                st = path.stat()
            except OSError:
                continue
            h.update(f"{tag}\t{'/'.join(parts)}\t{st.st_size}\t{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def write_audit(
    results_dir: str | Path,
    report: str | Path,
    table: str | Path,
    data_dir: str | Path | None = None,
    root: str | Path = ".",
) -> list[Finding]:
    """Audit `results_dir`, write the Markdown report and the CSV (atomically); the findings."""
    findings = audit(results_dir, root, exclude=(report, table))
    unused = unused_sessions(data_dir, findings) if data_dir is not None else None
    fileio.write_text_atomic(report, format_report(findings, results_dir, data_dir, unused))
    fileio.write_text_atomic(table, format_csv(findings))
    counts = Counter(f.verdict for f in findings)
    LOG.info(
        "%d results: %s",
        len(findings),
        ", ".join(f"{counts[v]} {v}" for v in VERDICTS if counts[v]) or "none",
    )
    return findings


def all_ok(findings: list[Finding]) -> bool:
    return all(f.verdict == "ok" for f in findings)


# the results folder's part that the report writes (linecal.report's pages): only
# `make report` rewrites it, a run does not
REPORT_PAGES = "report"


def next_step(findings: list[Finding]) -> str:
    """The command that brings the results that are not ok back: `make run` for the
    workflow's results, `make report` for the report's pages, both when both are off
    ("" when every result is ok)."""
    bad = [f for f in findings if f.verdict != "ok"]
    if not bad:
        return ""
    pages = [f for f in bad if Path(f.rel).parts[:1] == (REPORT_PAGES,)]
    if len(pages) == len(bad):
        return "next: make report (rewrites the report's pages), then make audit again"
    if pages:
        return (
            "next: make run (recomputes what changed), then make report (its pages), "
            "then make audit again"
        )
    return "next: make run (recomputes what changed), then make audit again"


def verdict(table_csv: str | Path) -> int:
    """Exit status of an audit from its CSV: 0 when every result is ok, else 1 (rule `audit`)."""
    with open(table_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    bad = [r for r in rows if r["verdict"] != "ok"]
    for r in bad:
        LOG.error("%s: %s: %s", r["verdict"], r["path"], r["reason"])
    report = Path(table_csv).with_suffix(".md")
    LOG.info("%d of %d results ok (report: %s)", len(rows) - len(bad), len(rows), report)
    return 1 if bad or not rows else 0
