"""What Snakemake's freshness cannot see: a result changed after its job wrote it.

    altered = altered_results("results", ".snakemake/linecal/intact.json")   # {path: why}
    expire(altered)   # older than any input: Snakemake reruns the job that writes it

Snakemake decides what to rerun from modification times, params, code and
software environments, and it never reads an output back. A result edited
after its job (an `fx_px` changed in calibration.yaml), truncated or left
without its provenance sidecar is newer than its inputs: its own job would not
rerun, and the jobs that read it would rerun *from it*. Every result linecal
writes records its own digest (linecal.provenance: embedded, or in a sidecar),
so rules/common.smk calls `altered_results` when the DAG is built and
`expire`s what it finds: the file's modification time is set to the epoch,
and Snakemake's own mtime trigger reruns the job that writes it before any job
that reads it, in a dry run (`make plan`) as in a run. A deleted result needs
nothing: Snakemake reruns the job of a missing output itself.

A file is read only when its size or modification time changed since it was
last found intact (the cache, one JSON file in Snakemake's folder), so a run
with nothing to do costs a `stat` per result. The files a run's jobs wrote are
entered as intact when the run ends (`mark_written`, from the onsuccess and
onerror hooks) without being read back: a result edited while the run that
wrote it was still going is taken as written.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from linecal import provenance

# the folders of results/ that hold rules' outputs with provenance (a failure result
# too, linecal.workflow.failure; failed/ holds the failure records of older versions,
# logs/ and benchmarks/ no results, audit/ and report/ are remade on every audit and
# report)
CHECKED = ("sessions", "mounts", "tables", "figures", "drift")
CACHE = ".snakemake/linecal/intact.json"


def _results(results_dir: Path):
    for top in CHECKED:
        folder = results_dir / top
        if not folder.is_dir():
            continue
        for path in sorted(folder.rglob("*")):
            name = path.name
            if name.startswith(".") or name.endswith(provenance.SIDECAR_SUFFIX):
                continue  # a writer's temporary; a sidecar is checked with its target
            if path.is_file():
                yield path


def _why(found: provenance.Inspection) -> str:
    if found.kind is None:
        return "it carries no provenance (truncated, or its sidecar is missing)"
    if found.recorded is None:
        return "its provenance records no digest of it"
    return "its content no longer matches the digest its provenance records"


def altered_results(results_dir, cache_path: str | Path | None = CACHE) -> dict[Path, str]:
    """{result: why} of the results under `results_dir` whose content no longer matches
    the digest their provenance records (edited, truncated), or with no provenance.
    With `cache_path`, a file found intact is not read again until its size or
    modification time changes."""
    results_dir = Path(results_dir)
    cache = _load(cache_path)
    intact, altered = {}, {}
    for path in _results(results_dir):
        try:
            st = path.stat()
        except OSError:
            continue
        key = os.path.abspath(path)
        stamp = [st.st_size, st.st_mtime_ns]
        if cache.get(key) == stamp:
            intact[key] = stamp
            continue
        found = provenance.inspect(path)
        if found.ok:
            intact[key] = stamp
        else:
            altered[path] = _why(found)
    if cache_path is not None and intact != cache:
        _save(cache_path, intact)
    return altered


def mark_written(results_dir, since_ns: int, cache_path: str | Path = CACHE) -> int:
    """Enter the results modified at or after `since_ns` (this run's start) in the cache
    as intact, unread: this run's jobs wrote them. The number entered."""
    cache = _load(cache_path)
    entered = 0
    for path in _results(Path(results_dir)):
        try:
            st = path.stat()
        except OSError:
            continue
        if st.st_mtime_ns >= since_ns:
            cache[os.path.abspath(path)] = [st.st_size, st.st_mtime_ns]
            entered += 1
    if entered:
        _save(cache_path, cache)
    return entered


def expire(paths) -> None:
    """Set each file's modification time to the epoch: older than any of its inputs."""
    for path in paths:
        with contextlib.suppress(OSError):
            os.utime(path, ns=(0, 0))


def _load(cache_path) -> dict:
    if cache_path is None:
        return {}
    try:
        data = json.loads(Path(cache_path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _save(cache_path, intact: dict) -> None:
    path = Path(cache_path)
    with contextlib.suppress(OSError):  # a cache only: a read-only folder costs time
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(intact, sort_keys=True))
        os.replace(tmp, path)
