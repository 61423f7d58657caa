"""Atomic, group-readable output (linecal.fileio).

- a result gets the mode a plain `open` would give it under the process's
  umask (0664 under 002, 0644 under 022, 0600 under 077), not the 0600 of the
  temporary it was written to; so do files written through a path (mrcal's
  cameramodel.write) and generated sessions (session.write_session);
- a writer that fails leaves neither the file nor its temporary behind;
- YAML is the text of PyYAML's Python emitter, whichever emitter writes it (libyaml's
  writes result-like data; hostile strings, which libyaml writes otherwise, are not its).
"""

import math
import os
import stat

import numpy as np
import pytest
import yaml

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


def python_emitter(data) -> str:
    """The text PyYAML's Python emitter writes with dump_yaml's options (the reference)."""
    return yaml.safe_dump(
        fileio.to_plain(data), sort_keys=False, default_flow_style=False, allow_unicode=True,
        width=100,
    )  # fmt: skip


RESULT_LIKE = {
    "stage": "fit_mrcal",
    "intrinsics": np.array([1653.6, 801.02, -0.0987, 0.2437]),
    "sigma_px": [np.float64(0.128), math.nan, math.inf, -math.inf, -0.0, 1e300, 5e-324],
    "counts": {"observations": np.int64(239204), "big": 2**70, "ok": np.bool_(True)},
    "none": None,
    "quoted": ["null", "1.0", "yes", "~", ": x", "#x", "it's", 'say "hi"', " lead", "tail "],
    "note": " ".join(["a long sentence that wraps"] * 12),
    "k" * 140: "a key longer than a simple key may be",
    "path": "results/sessions/synthetic/06mm/s01/calibration.yaml",
}

HOSTILE = [
    {"é" * 60 + " " + "é" * 60: "ü " * 70},  # widths in characters, not bytes
    {"lens": "35 mm \N{DEGREE SIGN} \U0001f600 \u2028 \x85 \ufeff"},
    {"": "an empty key"},
    {"tab": "a\tb", "newline": "a\nb\n", "control": "\x01\x1b\x7f"},
    {"long": "\x01" + "x" * 130 + " y" * 20},
]


@pytest.mark.parametrize("data", [RESULT_LIKE, *HOSTILE], ids=["result", *map(str, range(5))])
def test_yaml_text_is_the_python_emitters(data):
    text = fileio.dump_yaml(data)
    assert text == python_emitter(data)
    assert yaml.safe_load(text) == yaml.safe_load(python_emitter(data))


@pytest.mark.skipif(fileio._C_DUMPER is None, reason="PyYAML built without libyaml")
def test_libyaml_writes_result_like_data_only(monkeypatch):
    used = []

    class Spy(yaml.CSafeDumper):
        def __init__(self, *args, **kwargs):
            used.append(True)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(fileio, "_C_DUMPER", Spy)
    fileio.dump_yaml(RESULT_LIKE)
    assert used == [True]
    used.clear()
    for data in HOSTILE:
        fileio.dump_yaml(data)
    assert used == []
    # the hostile strings are ones libyaml writes otherwise (so the guard is needed)
    libyaml = [yaml.dump(fileio.to_plain(d), Dumper=yaml.CSafeDumper, sort_keys=False,
                         default_flow_style=False, allow_unicode=True, width=100)
               for d in HOSTILE]  # fmt: skip
    assert sum(a != python_emitter(d) for a, d in zip(libyaml, HOSTILE, strict=True)) >= 3


def test_yaml_without_libyaml_is_the_same(monkeypatch):
    monkeypatch.setattr(fileio, "_C_DUMPER", None)
    assert fileio.dump_yaml(RESULT_LIKE) == python_emitter(RESULT_LIKE)
