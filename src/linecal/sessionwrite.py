"""Writing a session directory in the contract's form (docs/session-format.md).

write_session("data/6mm/s01", meta, image, turntable, truth, flat=flat, dark=dark)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from linecal import fileio
from linecal.pngfile import encode_png
from linecal.sessionmeta import validate_session_meta
from linecal.turntable import format_turntable


def write_session(
    directory: str | Path,
    meta: dict,
    image: np.ndarray,
    turntable: dict,
    truth: dict | None = None,
    flat: np.ndarray | None = None,
    dark: np.ndarray | None = None,
) -> list[Path]:
    """Write a session directory in the contract's form; each file atomically.

    flat.png / dark.png are written when given and removed when not (a stale
    flat from an earlier run must not correct new captures)."""
    directory = Path(directory)
    validate_session_meta(meta, directory / "session.yaml")  # never write an invalid session
    if dark is not None and flat is None:
        raise ValueError("a dark capture needs a flat (dark.png without flat.png is refused)")
    paths = []
    png = directory / "captures.png"
    fileio.write_bytes_atomic(png, encode_png(image))
    paths.append(png)
    for name, samples in (("flat.png", flat), ("dark.png", dark)):
        if samples is None:
            (directory / name).unlink(missing_ok=True)
            continue
        fileio.write_bytes_atomic(directory / name, encode_png(samples))
        paths.append(directory / name)
    vnl = directory / "turntable.vnl"
    fileio.write_text_atomic(vnl, format_turntable(turntable, ["pan readings in degrees"]))
    paths.append(vnl)
    if truth is not None:
        t = directory / "truth.yaml"
        fileio.write_yaml_atomic(
            t,
            truth,
            header="parameters this synthetic session was made with; no solver reads this file",
        )
        paths.append(t)
    yml = directory / "session.yaml"  # last: its presence marks a complete session
    fileio.write_yaml_atomic(yml, meta)
    paths.append(yml)
    return paths
