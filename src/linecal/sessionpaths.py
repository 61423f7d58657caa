"""Session paths: the name rules and the discovery of sessions below a data root.

    paths = discover_sessions("data")               # ["synthetic/06mm/s01", ...]
    check_session_path("lab/s01", "data")           # refused: '..', spaces, links out of the root

Session paths are confined to the data root (no `..`, no symlink that leaves it)
and made of letters, digits, `.`, `_`, `-`, so no name can smuggle anything into
a shell command or a path.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from linecal.errors import LinecalError

COMPONENT = re.compile(r"[A-Za-z0-9._-]+")  # a whole name: COMPONENT.fullmatch
SESSION_PATH = r"[A-Za-z0-9._-]+(?:/[A-Za-z0-9._-]+)*"


def check_session_path(rel: str, data_root: str | Path | None = None) -> str:
    """Validate a session path relative to the data root; return it in posix form."""
    parts = rel.split("/")
    for part in parts:
        if part in ("", ".", "..") or not COMPONENT.fullmatch(part):
            raise LinecalError(
                rel,
                f"session path component {part!r} is not allowed",
                "name session folders with letters, digits, '.', '_' and '-' only "
                "(no '..', no spaces)",
            )
    if data_root is not None:
        root = Path(data_root).resolve()
        real = (Path(data_root) / rel).resolve()
        if root != real and root not in real.parents:
            raise LinecalError(
                Path(data_root) / rel,
                f"the session resolves to {real}, outside the data root {root}",
                "copy the session into the data root instead of linking to it",
            )
    return rel


def check_inside(path: str | Path, root: str | Path, root_name: str, fix: str) -> None:
    """Refuse a file whose real path (symlinks resolved) is not below `root`."""
    real, top = Path(path).resolve(), Path(root).resolve()
    if top not in real.parents:
        raise LinecalError(
            path, f"{Path(path).name} resolves to {real}, outside {root_name} {top}", fix
        )


def discover_sessions(data_root: str | Path) -> list[str]:
    """Sorted paths (relative to `data_root`) of every folder holding a session.yaml.

    Symbolic links are followed so that a session linked from outside the data
    root is refused loudly rather than skipped.
    """
    root = Path(data_root)
    if not root.is_dir():
        return []
    found, seen = [], set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:  # a link cycle
            dirnames.clear()
            continue
        seen.add(real)
        dirnames.sort()
        if "session.yaml" not in filenames:
            continue
        rel = Path(dirpath).relative_to(root).as_posix()
        if rel == ".":
            raise LinecalError(
                Path(dirpath) / "session.yaml",
                "a session.yaml sits directly in the data root",
                "put each session in its own folder below the data root, e.g. data/mylens/s01/",
            )
        found.append(check_session_path(rel, root))
    return sorted(found)
