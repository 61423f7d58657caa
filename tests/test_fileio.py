"""Atomic, group-readable output (linecal.fileio).

- a result gets the mode a plain `open` would give it under the process's
  umask (0664 under 002, 0644 under 022, 0600 under 077), not the 0600 of the
  temporary it was written to; so do files written through a path (mrcal's
  cameramodel.write) and generated sessions (session.write_session);
- a writer that fails leaves neither the file nor its temporary behind.
"""

import os
import stat

import numpy as np
import pytest

from linecal import fileio, session


@pytest.fixture
def umask():
    """Set the umask for one test; restored after it."""
    saved = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(saved)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize(("mask", "expected"), [(0o002, 0o664), (0o022, 0o644), (0o077, 0o600)])
def test_results_respect_the_umask(tmp_path, umask, mask, expected):
    umask(mask)
    fileio.write_text_atomic(tmp_path / "a.txt", "x\n")
    fileio.write_yaml_atomic(tmp_path / "b.yaml", {"k": 1})
    with fileio.atomic_path(tmp_path / "c.cameramodel", ".cameramodel") as tmp:
        tmp.write_text("model\n")
    for name in ("a.txt", "b.yaml", "c.cameramodel"):
        assert mode(tmp_path / name) == expected, name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.yaml", "c.cameramodel"]


def test_generated_sessions_respect_the_umask(tmp_path, umask):
    umask(0o002)
    meta = {
        "format": 1,
        "lens": "6mm",
        "session": "s01",
        "nominal_focal_length_mm": 6,
        "sensor": {"pixels": 16, "pixel_pitch_um": 3.2},
        "turntable": {"step_deg": 0.0129},
        "board": {"stripe_height_mm": 5, "segment_lengths_mm": [10, 20, 30]},
        "source": "synthetic",
    }
    turntable = {
        "row": np.arange(2),
        "stripe": np.zeros(2, dtype=int),
        "pan_deg": np.array([0.0, 0.0129]),
        "reference": np.array([1, 0]),
    }
    paths = session.write_session(tmp_path, meta, np.zeros((2, 16), np.uint8), turntable)
    assert paths and all(mode(p) == 0o664 for p in paths)


def test_a_failing_writer_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), fileio.atomic_open(tmp_path / "a.txt") as f:
        f.write("partial")
        raise RuntimeError("killed")
    with pytest.raises(RuntimeError), fileio.atomic_path(tmp_path / "m.cameramodel") as tmp:
        tmp.write_text("partial")
        raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
