"""The simulator writes valid, deterministic sessions that match their own truth.

- every session it writes passes the session reader (the data contract);
- the same seeds give byte-identical files, other sessions differ;
- pan readings are whole multiples of the turntable step, one reference per stripe;
- the reference capture shows each board edge where truth.yaml says (checked
  on the rendered image with a simple independent half-level crossing).
"""

from __future__ import annotations

import numpy as np
import pytest

from linecal import session, simulate


@pytest.fixture
def written(tmp_path, small_simulation):
    spec, seeds = simulate.session_spec(small_simulation, "06mm", 1)
    sim = simulate.simulate_session(spec, seeds)
    session.write_session(tmp_path / "s01", sim.meta, sim.image, sim.turntable, sim.truth)
    return tmp_path / "s01", sim


def test_written_session_is_valid(written):
    directory, sim = written
    s = session.load_session_files(
        directory / "session.yaml", directory / "captures.png", directory / "turntable.vnl"
    )
    assert s.image.shape == (len(sim.turntable["row"]), 1436)
    assert sorted(s.reference_row) == [1, 2, 3]
    assert (directory / "truth.yaml").exists()


def test_deterministic(tmp_path, small_simulation):
    files = []
    for name, index in (("a", 1), ("b", 1), ("c", 2)):
        spec, seeds = simulate.session_spec(small_simulation, "06mm", index)
        sim = simulate.simulate_session(spec, seeds)
        session.write_session(tmp_path / name, sim.meta, sim.image, sim.turntable, sim.truth)
        files.append({f.name: f.read_bytes() for f in (tmp_path / name).iterdir()})
    assert files[0] == files[1]
    assert files[0]["captures.png"] != files[2]["captures.png"]


def test_turntable_whole_steps(written):
    _, sim = written
    steps = sim.turntable["pan_deg"] / 0.0129
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    for s in (1, 2, 3):
        assert sim.turntable["reference"][sim.turntable["stripe"] == s].sum() == 1


def test_reference_edges_where_truth_says(written):
    _, sim = written
    row = sim.image[0].astype(float)
    st = sim.truth["geometry"]["stripes"][0]
    # independent check: linear interpolation of the half-level crossing near each true edge
    errs = []
    for u in st["u_ref_px"]:
        j = round(u)
        if j < 20 or j > 1415:
            continue
        local = row[j - 6 : j + 7]
        mid = 0.5 * (np.sort(local)[-3:].mean() + np.sort(local)[:3].mean())
        seg = row[j - 3 : j + 4] - mid
        k = np.nonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))[0]
        assert k.size >= 1, f"no crossing near u = {u:.2f}"
        k = k[np.argmin(np.abs(k - 3))]
        errs.append(j - 3 + k + seg[k] / (seg[k] - seg[k + 1]) - u)
    # a half-level crossing is not a precise estimator (noise, 8-bit); it only has to land near
    assert len(errs) > 20
    assert np.max(np.abs(errs)) < 0.3, errs
    assert abs(np.mean(errs)) < 0.05
