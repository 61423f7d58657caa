"""Provenance of results: which inputs, configuration and software made a file.

    prov = provenance.record("solve_paper", {"edges": edges_vnl}, {"solver": solver})
    provenance.write_yaml_with_provenance(out, data, prov, header="...")  # YAML result
    text = provenance.vnlog_text_with_provenance(text, prov)              # vnlog result
    provenance.write_sidecar(table_csv, prov, extra={"rows": rows})       # CSV, PNG, ...

The block (`record`) is deterministic: inputs sorted by name with their
SHA-256 at the time the stage ran, the configuration that shaped the result
with its mapping keys sorted, software versions and the git state; no time.

On-disk forms. In both embedded forms the digest line is the file's last line
and `result_sha256` is the SHA-256 of every byte before that line (for a
`.gz` file: of the decompressed text), so any later edit shows:

- YAML: `provenance:` is the last top-level key; its last line is
  `  result_sha256: <64 hex>`.
- vnlog text: the first line is `## provenance <block as one line of JSON,
  keys sorted>`, the last line is `## result-sha256 <64 hex>`.
- Anything else: a sidecar `<file>.provenance.yaml` holding the block plus
  `target: <file name>` and `result_sha256`: the SHA-256 of the target's bytes.

`inspect(path)` finds a result's provenance whichever way it is kept: an
`Inspection` with its kind, the block (`None` when the file carries none, `{}`
when it carries one that cannot be read) and whether the digest matches (`ok`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata
import importlib.util
import json
import os
import platform
import re
import subprocess
import warnings
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from linecal import fileio, safeyaml
from linecal.errors import LinecalError

REPO_ROOT = Path(__file__).resolve().parents[2]
SIDECAR_SUFFIX = ".provenance.yaml"
VNL_PROV_PREFIX = b"## provenance "
VNL_DIGEST_PREFIX = b"## result-sha256 "
YAML_KEY = "provenance"
YAML_DIGEST_PREFIX = b"  result_sha256: "
RESERVED = ("stage", "inputs", "config", "software", "git", "target", "result_sha256")
_HEX64 = re.compile(rb"[0-9a-f]{64}")
_YAML_TAIL = re.compile(rb"(?:\A|\n)provenance:\n")

# (import name, distribution name) of the software recorded in every block.
SOFTWARE = {
    "numpy": ("numpy", "numpy"),
    "scipy": ("scipy", "scipy"),
    "mrcal": ("mrcal", "mrcal"),
    "opencv": ("cv2", "opencv-python-headless"),
    "snakemake": ("snakemake", "snakemake"),
    "pyyaml": ("yaml", "PyYAML"),
    "numba": ("numba", "numba"),  # the compiled edge, fit and vnlog kernels
    "isal": ("isal", "isal"),  # the gzip of *.vnl.gz results
}


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes, read in chunks."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


# ------------------------------------------------------ software and git -----


def _module_version(module: str, dist: str) -> str:
    """The installed version of `dist` (its metadata: nothing is imported), "absent" if missing.

    Reading the metadata instead of importing keeps every job from importing
    mrcal, opencv, scipy and snakemake only to name them (a second per job). A
    module installed without metadata is imported for its `__version__`.
    """
    for name in (dist, module):
        try:
            return importlib.metadata.version(name)
        except (importlib.metadata.PackageNotFoundError, ValueError):
            continue
    try:
        if importlib.util.find_spec(module) is None:
            return "absent"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # mrcal: 'pipes' is deprecated
            mod = importlib.import_module(module)
    except Exception:
        return "absent"
    version = getattr(mod, "__version__", None)
    return version if isinstance(version, str) and version else "unknown"


@functools.cache
def _software_versions() -> tuple[tuple[str, str], ...]:
    found = {"python": platform.python_version()}
    found.update({k: _module_version(*v) for k, v in SOFTWARE.items()})
    return tuple(sorted(found.items()))


def software_versions() -> dict[str, str]:
    """Versions of python and the SOFTWARE packages ("absent" if missing)."""
    return dict(_software_versions())


def _git(root: Path, *args: str) -> str | None:
    try:
        p = subprocess.run(
            ["git", "--no-optional-locks", "-C", str(root), *args],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
            env={**os.environ, "GIT_OPTIONAL_LOCKS": "0", "LC_ALL": "C"},
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return p.stdout if p.returncode == 0 else None


@functools.cache
def _git_state(root: str) -> tuple[str, bool | None]:
    head = _git(Path(root), "rev-parse", "--verify", "HEAD")
    commit = head.strip() if head and re.fullmatch(r"[0-9a-f]{40,64}", head.strip()) else None
    if commit is None:
        return "unknown", None
    status = _git(
        Path(root),
        "status",
        "--porcelain",
        "--untracked-files=no",
        "--",
        ".",
        ":(exclude)results",
        ":(exclude)data/synthetic",
        ":(exclude).snakemake",
    )
    return commit, None if status is None else bool(status.strip())


def git_state(repo_root: str | Path = REPO_ROOT) -> dict:
    """`{"commit": sha or "unknown", "dirty": bool or None}`; never raises, cached."""
    commit, dirty = _git_state(str(Path(repo_root).resolve()))
    return {"commit": commit, "dirty": dirty}


# -------------------------------------------------------------- the block -----


def _sorted_mappings(value):
    """Plain data with every mapping's keys sorted (lists keep their order)."""
    value = fileio.to_plain(value)
    if isinstance(value, dict):
        return {k: _sorted_mappings(value[k]) for k in sorted(value)}
    if isinstance(value, list):
        return [_sorted_mappings(v) for v in value]
    return value


def _input_entries(inputs: Mapping[str, str | Path | Sequence[str | Path]]) -> list[tuple]:
    entries = []
    for name, value in inputs.items():
        if isinstance(value, (str, os.PathLike)):
            entries.append((str(name), value))
        else:
            value = list(value)
            width = len(str(max(len(value) - 1, 0)))
            entries += [(f"{name}[{i:0{width}d}]", p) for i, p in enumerate(value)]
    return sorted(entries)


def record(
    stage: str,
    inputs: Mapping[str, str | Path | Sequence[str | Path]],
    config: Mapping | None = None,
    repo_root: str | Path = REPO_ROOT,
    extra: Mapping | None = None,
) -> dict:
    """The provenance block of one result, hashing `inputs` now.

    `inputs` maps a name to a path (or a list of paths: named `name[i]`);
    paths are kept as given (posix). `config` holds the settings that shaped
    the result. `extra` keys (e.g. `rows` of a table) are added after the
    standard ones, sorted.
    """
    listed = []
    for name, path in _input_entries(inputs):
        p = Path(path)
        if not p.is_file():
            raise LinecalError(p, "input file not found while recording provenance", "rerun")
        listed.append({"name": name, "path": p.as_posix(), "sha256": sha256_file(p)})
    block = {
        "stage": str(stage),
        "inputs": listed,
        "config": _sorted_mappings(dict(config or {})),
        "software": software_versions(),
        "git": git_state(repo_root),
    }
    return _with_extra(block, extra)


def _with_extra(block: dict, extra: Mapping | None) -> dict:
    if not extra:
        return block
    clash = sorted(set(extra) & set(RESERVED))
    if clash:
        raise ValueError(f"extra provenance keys {clash} are reserved")
    block = dict(block)
    for k in sorted(extra, key=str):
        block[str(k)] = fileio.to_plain(extra[k])
    return block


def _strip(prov: Mapping) -> dict:
    if not isinstance(prov, Mapping) or not prov:
        raise ValueError("a provenance block must be a non-empty mapping (see record())")
    return {k: v for k, v in fileio.to_plain(dict(prov)).items() if k != "result_sha256"}


# ------------------------------------------------------------ digest lines -----


def _split_digest(data: bytes, prefix: bytes) -> tuple[bytes, str | None]:
    """(bytes before the last line, the hex digest the last line records, or None)."""
    if not data.endswith(b"\n"):
        return data, None
    start = data.rfind(b"\n", 0, len(data) - 1) + 1
    last = data[start:-1]
    if last.startswith(prefix) and _HEX64.fullmatch(last[len(prefix) :]):
        return data[:start], last[len(prefix) :].decode("ascii")
    return data, None


def _digest_check(data: bytes, prefix: bytes) -> tuple[str | None, str]:
    """(recorded digest or None, the digest of the covered bytes)."""
    body, recorded = _split_digest(data, prefix)
    return recorded, sha256_bytes(body)


# -------------------------------------------------------------------- YAML -----


def yaml_text_with_provenance(data: Mapping, prov: Mapping, header: str = "") -> str:
    """The text of a YAML result: `data`, then `provenance:` with its digest last."""
    data = dict(data)
    if YAML_KEY in data:
        raise ValueError(f"the result already has a top-level {YAML_KEY!r} key")
    block = _strip(prov)
    text = fileio.dump_yaml({**data, YAML_KEY: block})
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text
    body = text.encode("utf-8")
    digest = sha256_bytes(body)
    out = body + YAML_DIGEST_PREFIX + digest.encode() + b"\n"
    check = _inspect_yaml_bytes(out)
    if not check.ok or not _same(check.block, {**block, "result_sha256": digest}):
        raise ValueError("could not lay out the provenance block last in the YAML result")
    return out.decode("utf-8")


def write_yaml_with_provenance(path: str | Path, data: Mapping, prov: Mapping, header="") -> None:
    """Write a YAML result carrying its provenance block (atomically)."""
    fileio.write_text_atomic(path, yaml_text_with_provenance(data, prov, header))


def _same(a, b) -> bool:
    """Equal as data (NaN equals NaN)."""

    def canon(x):
        return json.dumps(x, sort_keys=True, default=str)

    return canon(a) == canon(b)


def _yaml_block(data: bytes) -> dict | None:
    """The `provenance:` block at the end of a YAML text; None if absent, {} if unreadable."""
    found = list(_YAML_TAIL.finditer(data))
    if not found:
        return None
    tail = data[found[-1].start() :].lstrip(b"\n")
    try:
        doc = safeyaml.loads(tail, result=True)
    except LinecalError:
        return {}
    block = doc.get(YAML_KEY) if isinstance(doc, dict) else None
    return block if isinstance(block, dict) else {}


# ------------------------------------------------------------------- vnlog -----


def vnlog_text_with_provenance(text: str, prov: Mapping) -> str:
    """vnlog text with a `## provenance` first line and a `## result-sha256` last line."""
    if text.startswith(VNL_PROV_PREFIX.decode()):
        raise ValueError("the text already carries a provenance line")
    if text and not text.endswith("\n"):
        text += "\n"
    line = json.dumps(_strip(prov), sort_keys=True, ensure_ascii=True, separators=(",", ":"))
    body = (VNL_PROV_PREFIX.decode() + line + "\n" + text).encode("utf-8")
    return (body + VNL_DIGEST_PREFIX + sha256_bytes(body).encode() + b"\n").decode("utf-8")


def read_text_bytes(path: str | Path) -> tuple[bytes, bool]:
    """(bytes, complete): a text result's bytes, decompressed for *.gz; a damaged
    gzip gives what could be decompressed and complete = False."""
    raw = Path(path).read_bytes()
    if Path(path).suffix != ".gz":
        return raw, True
    out, rest = [], raw
    try:
        while rest:
            d = zlib.decompressobj(wbits=31)
            out.append(d.decompress(rest))
            if not d.eof:
                return b"".join(out), False
            rest = d.unused_data
    except zlib.error:
        return b"".join(out), False
    return b"".join(out), bool(raw)


def _text_block(data: bytes) -> dict | None:
    if not data.startswith(VNL_PROV_PREFIX):
        return None
    line = data.split(b"\n", 1)[0][len(VNL_PROV_PREFIX) :]
    try:
        block = json.loads(line)
    except ValueError:
        return {}
    return block if isinstance(block, dict) else {}


# ----------------------------------------------------------------- sidecars -----


def sidecar_path(target: str | Path) -> Path:
    target = Path(target)
    return target.with_name(target.name + SIDECAR_SUFFIX)


def sidecar_text(target: str | Path, prov: Mapping, extra: Mapping | None = None) -> str:
    """The sidecar's YAML for the current bytes of `target`."""
    target = Path(target)
    block = _with_extra(_strip(prov), extra)
    block.pop("target", None)
    block["target"] = target.name
    block["result_sha256"] = sha256_file(target)
    header = f"# provenance of {target.name}; result_sha256 is the SHA-256 of its bytes\n"
    return header + fileio.dump_yaml(block)


def write_sidecar(target: str | Path, prov: Mapping, extra: Mapping | None = None) -> Path:
    """Write `<target>.provenance.yaml` (atomically) for the file as it is now."""
    path = sidecar_path(target)
    fileio.write_text_atomic(path, sidecar_text(target, prov, extra))
    return path


def _read_sidecar(path: Path) -> dict:
    try:
        doc = safeyaml.load(path, result=True)
    except (OSError, LinecalError):
        return {}
    return doc if isinstance(doc, dict) else {}


# ------------------------------------------------------------- verification -----


@dataclass(frozen=True)
class Inspection:
    """What a result carries: `kind` yaml | text | sidecar | None (no provenance);
    `block` ({} when unreadable); the digest it records and the one it has now."""

    kind: str | None
    block: dict | None
    recorded: str | None
    actual: str | None

    @property
    def ok(self) -> bool:
        return self.recorded is not None and self.recorded == self.actual


NONE = Inspection(None, None, None, None)


def _inspect_yaml_bytes(data: bytes) -> Inspection:
    block = _yaml_block(data)
    if block is None:
        return NONE
    recorded, actual = _digest_check(data, YAML_DIGEST_PREFIX)
    if "result_sha256" not in block:
        recorded = None
    return Inspection("yaml", block, recorded, actual)


def inspect_yaml(path: str | Path) -> Inspection:
    return _inspect_yaml_bytes(Path(path).read_bytes())


def _starts_with_block(path: Path) -> bool:
    """Whether the (decompressed) text begins with the provenance prefix; reads little."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except OSError:
        return False
    if path.suffix == ".gz":
        try:
            head = zlib.decompressobj(wbits=31).decompress(head, len(VNL_PROV_PREFIX))
        except zlib.error:
            return False
    return head.startswith(VNL_PROV_PREFIX)


def inspect_text(path: str | Path) -> Inspection:
    if not _starts_with_block(Path(path)):
        return NONE
    data, complete = read_text_bytes(path)
    block = _text_block(data)
    if block is None:
        return NONE
    recorded, actual = _digest_check(data, VNL_DIGEST_PREFIX)
    return Inspection("text", block, recorded, actual if complete else "damaged gzip")


def inspect_sidecar(target: str | Path) -> Inspection:
    path = sidecar_path(target)
    if not path.is_file():
        return NONE
    block = _read_sidecar(path)
    recorded = block.get("result_sha256")
    try:
        actual = sha256_file(target)
    except OSError:
        actual = None
    return Inspection("sidecar", block, recorded if isinstance(recorded, str) else None, actual)


def inspect(path: str | Path) -> Inspection:
    """The provenance of any result: its sidecar if it has one, else what it embeds."""
    path = Path(path)
    found = inspect_sidecar(path)
    if found.kind is None and path.suffix in (".yaml", ".yml"):
        found = inspect_yaml(path)
    if found.kind is None:
        found = inspect_text(path)
    return found
