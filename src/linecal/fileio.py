"""Atomic, deterministic file output.

Every result is written to a temporary name in its destination folder and
renamed into place, so a failure (or a kill) never leaves a partial file that
looks like a result. The file gets the mode a plain `open` would give it
(0o666 less the umask: readable by a lab group with umask 002 or 022), not
the 0600 of a temporary file. YAML is dumped with a fixed key order and float format so
the same numbers give byte-identical files.

Input files are opened by `open_regular`: anything but a regular file (a FIFO,
a device, a folder) is refused before it is opened, so no reader can block on a
pipe or read a device forever.
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np
import yaml

from linecal.errors import LinecalError


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside `path`; rename it to `path` on success.

    On an exception the temporary file is removed and `path` is untouched.
    """
    remove_stale_temporaries(path)
    with atomic_path(path) as tmp, open(tmp, mode) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path beside `path` (`.NAME.*<suffix>`), for a writer that takes a
    file name (mrcal's cameramodel.write); renamed to `path`, with the mode a plain
    `open` would give it, on success, and removed on an exception."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, default_mode())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def default_mode() -> int:
    """The mode `open(path, "w")` gives a new file: 0o666 less the umask."""
    return 0o666 & ~current_umask()


def remove_stale_temporaries(path: str | Path) -> None:
    """Remove temporaries of `path` left by a killed writer (`.NAME.*.tmp` beside it)."""
    path = Path(path)
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(FileNotFoundError):
            stale.unlink()


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_open(path, "wb") as f:
        f.write(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def to_plain(value, nan_as_none: bool = False):
    """Numpy scalars and arrays, tuples and Paths to plain YAML-able Python.

    With `nan_as_none`, non-finite floats become None (YAML null).
    """
    if isinstance(value, dict):
        return {str(k): to_plain(v, nan_as_none) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v, nan_as_none) for v in value]
    if isinstance(value, np.ndarray):
        return [to_plain(v, nan_as_none) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return None if nan_as_none and not math.isfinite(value) else value
    if isinstance(value, Path):
        return str(value)
    return value


# libyaml's emitter (PyYAML's C extension, where it is built) writes the text of
# PyYAML's own Python emitter several times faster when every string is printable ASCII
# and no key is empty, as in the workflow's results. On other strings the two differ
# (libyaml counts a line's width in bytes, has its own set of printable characters, and
# writes an empty key in another style), and the Python emitter writes them as before.
_C_DUMPER = getattr(yaml, "CSafeDumper", None)


def _printable_ascii(value, key: bool = False) -> bool:
    """Whether every string in plain YAML data `value` is printable ASCII, no key empty."""
    if isinstance(value, str):
        return value.isascii() and value.isprintable() and bool(value or not key)
    if isinstance(value, dict):
        return all(_printable_ascii(k, True) and _printable_ascii(v) for k, v in value.items())
    if isinstance(value, list):
        return all(map(_printable_ascii, value))
    return True


def dump_yaml(data) -> str:
    """YAML text with keys in insertion order (deterministic for equal input): the same
    text by libyaml's emitter where it writes what the Python emitter writes."""
    plain = to_plain(data)
    fast = _C_DUMPER is not None and _printable_ascii(plain)
    return yaml.dump(
        plain,
        Dumper=_C_DUMPER if fast else yaml.SafeDumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=100,
    )


def write_yaml_atomic(path: str | Path, data, header: str = "") -> None:
    text = dump_yaml(data)
    if header:
        text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines()) + text
    write_text_atomic(path, text)


_FILE_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a named pipe (FIFO)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(path: Path, mode: int, what: str) -> LinecalError:
    kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a regular file")
    return LinecalError(
        path,
        f"{what} is {kind}, not a regular file",
        f"put the {what} file itself there (reading a pipe or a device could block or never end)",
    )


def open_regular(path: str | Path, what: str | None = None) -> IO[bytes]:
    """`path` opened for binary reading, after checking that it is a regular file
    (followed through symlinks; checked again on the open descriptor). A missing file
    raises FileNotFoundError for the caller's own message; anything else is a
    LinecalError naming the file."""
    path = Path(path)
    what = what or path.name
    mode = os.stat(path).st_mode  # FileNotFoundError passes
    if not stat.S_ISREG(mode):
        raise _not_regular(path, mode, what)
    try:  # O_NONBLOCK: a file swapped for a FIFO after the stat cannot block the open
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | os.O_CLOEXEC)
    except PermissionError:
        raise LinecalError(
            path,
            f"{what} cannot be read (permission denied)",
            f"make it readable (chmod a+r {path})",
        ) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise _not_regular(path, mode, what)
    return os.fdopen(fd, "rb")


def read_regular(path: str | Path, what: str, max_bytes: int, too_large_fix: str) -> bytes:
    """The bytes of the regular file `path` (`open_regular`), refused unread when it has
    more than `max_bytes`."""
    with open_regular(path, what) as f:
        size = os.fstat(f.fileno()).st_size
        if size > max_bytes:
            raise LinecalError(
                path, f"{size} bytes is far too large for {what} (limit {max_bytes})", too_large_fix
            )
        return f.read()
