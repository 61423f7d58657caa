"""Failure as data past the session's stages (linecal.workflow.failure).

Proves, on failure results written as a failed stage writes them:
- a mount whose session failed gets a calibration.yaml and camera.cameramodel that
  carry that session's failure (no joint fit is tried), and a certificate that says
  the mount has no result and why;
- a failed session's figures (rule session_figures) say it failed, each with a
  sidecar recording the failure;
- the rules across sessions read only results: the tables' split gives each failed
  session's row, and `results_only` leaves failure results out.
"""

from pathlib import Path

import pytest
import yaml

from linecal import LinecalError, provenance
from linecal.failresult import Failure
from linecal.workflow import failure

MADE = Failure("extract_edges", "data/lab/b/captures.png", "truncated PNG", "copy it again")


def failed(path: Path, made: Failure = MADE) -> Path:
    """`path` written as a failure result, with provenance from a stand-in input."""
    path.parent.mkdir(parents=True, exist_ok=True)
    source = path.parent / "session.yaml"
    source.write_text("session: s01\n")
    failure.form(path)(path, made, provenance.record("x", {"session_yaml": source}), None)
    return path


def test_a_mount_with_a_failed_session_carries_its_failure(tmp_path):
    from linecal.certificate import write_mount_certificate
    from linecal.workflow import mounts

    obs = failed(tmp_path / "sessions" / "lab" / "b" / "observations.vnl.gz")
    out = tmp_path / "mounts" / "rig1"
    mounts.fit_mount(
        [obs.parent / "session.yaml"],
        [obs],
        out / "calibration.yaml",
        out / "camera.cameramodel",
        ["lab/b"],
    )
    assert failure.read(out / "calibration.yaml") == MADE
    assert failure.read(out / "camera.cameramodel") == MADE
    assert provenance.inspect(out / "camera.cameramodel").ok
    write_mount_certificate(out / "calibration.yaml", out / "certificate.html")
    page = (out / "certificate.html").read_text()
    assert "This mount failed" in page and "truncated PNG" in page and "copy it again" in page


def test_a_failed_sessions_figures_say_so(tmp_path):
    from linecal.plots import SESSION_FIGURES
    from linecal.plots.figure_files import write_lens_figures

    cal = failed(tmp_path / "sessions" / "lab" / "b" / "calibration.yaml")
    outputs = {n: tmp_path / "figures" / f"{n}.png" for n in SESSION_FIGURES}
    write_lens_figures([{"calibration": cal, "outputs": outputs}])
    for png in outputs.values():
        assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
        side = yaml.safe_load(Path(f"{png}.provenance.yaml").read_text())
        assert side["failed"] == MADE.fields()
        assert provenance.inspect(png).ok


def test_the_rules_across_sessions_read_results_only(tmp_path):
    ok = tmp_path / "a" / "calibration.yaml"
    ok.parent.mkdir()
    provenance.write_yaml_with_provenance(ok, {"format": 1}, provenance.record("c", {}))
    bad = failed(tmp_path / "b" / "calibration.yaml")
    done, rows = failure.split_calibrations({"lab/a": str(ok), "lab/b": str(bad)})
    assert done == {"lab/a": str(ok)}
    assert rows == [{"session_path": "lab/b", **MADE.fields()}]
    assert failure.results_only([str(ok), str(bad)]) == [str(ok)]
    from linecal.record import read_calibration

    with pytest.raises(LinecalError, match="holds no result: extract_edges failed: data/lab/b"):
        read_calibration(bad)
