"""The simulator writes valid, deterministic sessions that match their own truth.

- every session it writes passes the session reader (the data contract);
- the same seeds give byte-identical files, other sessions differ;
- pan readings are whole multiples of the turntable step, one reference per stripe;
- the reference capture shows each board edge where truth.yaml says (checked
  on the rendered image with a simple independent half-level crossing);
- rendering in blocks of rows draws the very same session; flat and dark
  captures come from their own stream (the captures do not change), show the
  camera's PRNU, and every session of one camera shows the same pattern;
- mount sessions alternate the board distance, share one prior per mount and
  carry the distances and offset in truth.yaml; a same-layout board shows its
  centre segments at fx * X / (D - c_z) at both distances;
- the 2k-16k sensor presets give the stated beta = pitch / focal length (from
  1.94 alpha down to 0.44, as the paper's and the catalog's lenses), the board
  covers their field, and the 16k session has 3000 captures per stripe or more;
- session.yaml's `captured` is a date, distinct per session and in session order
  (what linecal-drift orders a lens's history by), read back as written.
"""

from __future__ import annotations

import numpy as np
import pytest

from linecal import lensmodel, session, simulate
from linecal.flatfield import FlatField, smooth_shading


def test_written_session_is_valid(written):
    directory, sim = written
    s = session.load_session_files(
        directory / "session.yaml", directory / "captures.png", directory / "turntable.vnl"
    )
    assert s.image.shape == (len(sim.turntable["row"]), 1436)
    assert sorted(s.reference_row) == [1, 2, 3]
    assert (directory / "truth.yaml").exists()


def test_captured_dates_are_distinct_and_in_session_order(written, small_simulation):
    from datetime import date

    directory, _ = written
    assert session.read_session_meta(directory / "session.yaml")["captured"] == "2026-01-05"
    dates = [
        simulate._session_meta(simulate.session_spec(small_simulation, "06mm", i)[0], None)[
            "captured"
        ]
        for i in (1, 2, 3, 12)
    ]
    days = [date.fromisoformat(d) for d in dates]
    assert days == sorted(set(days)) and len(days) == 4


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


# ------------------------------------------- revision 2 and sensor presets -----


def entry(simulation, base="06mm", **changes):
    """A catalog entry: `base` with changes, added to `simulation` under the key 'x'."""
    simulation["catalog"]["x"] = {**simulation["catalog"][base], "label": "x", **changes}
    return "x"


def test_rendering_in_blocks_draws_the_same_session(small_simulation, monkeypatch):
    spec, seeds = simulate.session_spec(small_simulation, "06mm", 1)
    whole = simulate.simulate_session(spec, seeds)
    monkeypatch.setattr(simulate, "BLOCK_SAMPLES", 1436 * 37)  # ~20 blocks per stripe
    blocks = simulate.simulate_session(spec, seeds)
    assert np.array_equal(whole.image, blocks.image)


def test_flat_and_dark_from_their_own_stream(small_simulation):
    spec, seeds = simulate.session_spec(small_simulation, "06mm", 1)
    plain = simulate.simulate_session(spec, seeds)
    key = entry(small_simulation, flat_field={"flat_rows": 32, "dark_rows": 8})
    spec, _ = simulate.session_spec(small_simulation, key, 1)
    _, seeds = simulate.session_spec(small_simulation, "06mm", 1)  # the same session noise
    with_flat = simulate.simulate_session(spec, seeds)
    assert np.array_equal(plain.image, with_flat.image)  # the captures do not change
    assert simulate.flat_files(small_simulation, key) == ("flat.png", "dark.png")
    assert simulate.flat_files(small_simulation, "06mm") == ()
    assert plain.flat is None and with_flat.flat.shape == (32, 1436)
    assert with_flat.dark.shape == (8, 1436)
    assert with_flat.truth["flat_field"] == {"flat_rows": 32, "dark_rows": 8, "white_level": 0.7}
    ff = FlatField.from_samples(with_flat.flat, with_flat.dark)
    # 0.5 % PRNU and the shot noise of a mean of 32 rows at 0.7 x 10000 e- (about 0.2 %)
    assert ff.pixel_variation == pytest.approx(np.hypot(0.005, 0.0021), rel=0.25)
    assert ff.scale == pytest.approx(0.7, rel=0.01)
    assert np.median(with_flat.dark) == 0  # no dark offset by default


def test_dark_offset_in_captures_flat_and_dark(small_simulation):
    key = entry(
        small_simulation,
        imaging={"dark_offset_e": 300.0},
        flat_field={"flat_rows": 8, "dark_rows": 8},
    )
    spec, seeds = simulate.session_spec(small_simulation, key, 1)
    sim = simulate.simulate_session(spec, seeds)
    offset = 300 / 10000 * 255
    assert np.median(sim.dark) == pytest.approx(offset, abs=1)
    assert sim.image.min() >= offset - 3  # even a black capture sits on the offset


def flat_pattern(sim):
    """The flat's pixel-to-pixel pattern: its row mean over the smooth shading, minus 1."""
    level = sim.flat.mean(axis=0)
    return level / smooth_shading(level) - 1


def test_one_prnu_pattern_per_camera(small_simulation):
    small_simulation["board"]["stripes"] = 1
    sensor = {"pixels": 512, "pixel_pitch_um": 7.0, "camera": "camA"}
    common = {"fx_px": 700.0, "u0_px": 260.0, "k1": 0.0, "k2": 0.0, "distance_mm": 600,
              "imaging": {"prnu_pct": 2.0}, "flat_field": {"flat_rows": 64}}  # fmt: skip
    catalog = small_simulation["catalog"]
    catalog["a"] = {**catalog["06mm"], **common, "label": "a", "sensor": sensor}
    catalog["b"] = {**catalog["a"], "label": "b", "nominal_focal_length_mm": 5, "fx_px": 720.0}
    catalog["c"] = {**catalog["a"], "label": "c", "sensor": {**sensor, "camera": "camB"}}
    patterns = {}
    for key in "abc":
        spec, seeds = simulate.session_spec(small_simulation, key, 1)
        patterns[key] = flat_pattern(simulate.simulate_session(spec, seeds))
    same = np.corrcoef(patterns["a"], patterns["b"])[0, 1]
    other = np.corrcoef(patterns["a"], patterns["c"])[0, 1]
    assert same > 0.9  # another lens, another session: the same camera's pattern
    assert abs(other) < 0.2  # another camera
    assert np.std(patterns["a"]) == pytest.approx(0.02, rel=0.2)


def test_mount_sessions(small_simulation):
    key = entry(
        small_simulation,
        base="16mm",
        mount={
            "distances_mm": [1000, 2000],
            "axis_offset_mm": [1.0, 8.0],
            "prior_sigma_mm": [1.0, 2.0],
        },
        board={"same_layout": True},
    )
    sims = []
    for index in (1, 2, 3, 4):
        spec, seeds = simulate.session_spec(small_simulation, key, index)
        sims.append(simulate.simulate_session(spec, seeds, make_image=False))
        assert simulate.mount_id(small_simulation, key, index) == sims[-1].meta["mount"]["id"]
    assert [s.meta["mount"]["id"] for s in sims] == ["x-m01", "x-m01", "x-m02", "x-m02"]
    assert [s.meta["board"]["distance_mm"] for s in sims] == [1000, 2000, 1000, 2000]
    for s, nominal in zip(sims, [1000, 2000, 1000, 2000], strict=True):
        assert abs(s.truth["geometry"]["distance_mm"] - nominal) < 25  # 5 x distance_sigma
        assert s.truth["geometry"]["axis_offset_mm"] == [1.0, 8.0]
        assert s.truth["mount"]["distances_mm"] == [1000, 2000]
        mount = session.Mount.from_meta(session.validate_session_meta(s.meta))
        assert mount.axis_offset_sigma_mm == (1.0, 2.0)
        error = np.subtract(mount.axis_offset_mm, [1.0, 8.0]) / [1.0, 2.0]
        assert np.all(np.abs(error) < 5)
    assert sims[0].meta["mount"] == sims[1].meta["mount"]  # one hand measurement per mount
    assert sims[0].meta["mount"] != sims[2].meta["mount"]


def test_same_layout_board_seen_at_two_distances(small_simulation):
    """Every stripe printed alike and stated; the reference capture sees the centre
    segments at fx * X / (D - c_z): the distances and offset of truth.yaml."""
    key = entry(
        small_simulation,
        base="16mm",
        mount={"distances_mm": [1000, 2000], "axis_offset_mm": [0.0, 8.0]},
        board={"same_layout": True},
    )
    layouts = []
    for index in (1, 2):
        spec, seeds = simulate.session_spec(small_simulation, key, index)
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        layout = np.array(sim.meta["board"]["layout_mm"])
        layouts.append(layout)
        assert np.allclose(layout, -layout[::-1])  # symmetric about the centre edge
        for st, sweep in zip(sim.truth["geometry"]["stripes"], sim.sweeps, strict=True):
            assert st["layout_mm"] == layout.tolist()
            assert np.hypot(*sweep["p0_mm"]) == pytest.approx(st["distance_mm"])
            # the board is perpendicular to the line of sight through u_m (x_m = tan
            # theta0), its centre at D from the pan axis, the camera c_z in front
            x_m = sim.truth["tan_theta0"]
            t = st["distance_mm"] - 8.0 / np.hypot(1, x_m)
            u = sweep["u_true_px"][0]
            centre = layout.size // 2
            for k in (1, 2):  # the edges k segments either side of the centre
                span = u[centre + k] - u[centre - k]
                expect = 4211.4 * (1 + x_m**2) * 2 * layout[centre + k] / t
                assert span == pytest.approx(expect, rel=1e-3)
            assert min(st["u_ref_px"]) < 0.05 * 1436 and max(st["u_ref_px"]) > 0.95 * 1436
    assert np.array_equal(layouts[0], layouts[1])  # one board for both distances


def test_dark_rows_need_a_flat(small_simulation):
    key = entry(small_simulation, flat_field={"dark_rows": 8})
    with pytest.raises(ValueError, match="dark_rows needs flat_rows"):
        simulate.session_spec(small_simulation, key, 1)


ALPHA_RAD = np.radians(0.0129)
PRESETS = {  # catalog key: (pixels, pitch um, focal length mm, beta / alpha), issue 15's sensors
    "2k-16mm": (2048, 7.0, 16, 1.94),
    "4k-25mm": (4096, 7.0, 25, 1.24),
    "8k-12mm": (8192, 3.5, 12, 1.30),
    "16k-35mm": (16384, 3.5, 35, 0.44),
}


@pytest.mark.parametrize("key", sorted(PRESETS))
def test_sensor_presets(workflow_config, key):
    """The stated sensor and beta; the board covers the field of the reference
    capture, and of every capture where the sweep's view stays within 80 deg of the
    board's normal (a flat board cannot cover a 100-deg lens at the sweep's ends)."""
    pixels, pitch_um, focal_mm, ratio = PRESETS[key]
    spec, seeds = simulate.session_spec(workflow_config["simulation"], key, 1)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    assert sim.meta["sensor"] == {"pixels": pixels, "pixel_pitch_um": pitch_um}
    beta = pitch_um * 1e-3 / focal_mm  # rad per pixel
    i = sim.truth["intrinsics"]
    assert 1 / i["fx_px"] == pytest.approx(beta, rel=1e-3)
    assert beta / ALPHA_RAD == pytest.approx(ratio, abs=0.01)
    x_lo, x_hi = lensmodel.sensor_field_x(pixels, i["fx_px"], i["u0_px"], i["k1"], i["k2"])
    half_fov_deg = np.degrees(max(abs(np.arctan(x_lo)), abs(np.arctan(x_hi))))
    rows = slice(None) if 2 * half_fov_deg < 80 else slice(0, 1)
    for sweep in sim.sweeps:
        ends = sweep["u_true_px"][rows][:, [0, -1]]  # the board's first and last edges
        assert not np.any((ends >= 0) & (ends <= pixels - 1))  # never on the sensor
        u_ref = sweep["u_true_px"][0]
        assert np.count_nonzero((u_ref >= 0) & (u_ref <= pixels - 1)) >= 10
    if pixels == 16384:  # issue 15's session: 3000 captures per stripe or more
        per_stripe = np.bincount(sim.turntable["stripe"])[1:]
        assert per_stripe.min() >= 3000
