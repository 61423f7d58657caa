"""The simulate rules through Snakemake: a flat-field catalog entry gets flat.png and dark.png.

- a small flat-field entry (08mm-flat, 2 stripes, 16 flat and 16 dark rows) run
  as a workflow target: the rule `simulate_flat_dark` writes flat.png and
  dark.png beside the captures, with the rows asked for, the simulated white
  level (0.7 of full scale at the centre, cos^4 vignetting, 2 % PRNU) and dark
  offset (100 e- of a 10000 e- full well), and the session loads with its flat
  field; a plain lens in the same run gets no flat (rule `simulate`);
- the job's memory grows with the sensor (a 16k session reserves more than the
  1 GB floor) and the capture count it is sized from is within 15 % of the
  count the simulator makes.
"""

import copy

import numpy as np
import pytest
import yaml
from test_workflow import snakemake  # the workflow on a work folder with small.yaml

from linecal import session, simulate

FLAT_ROWS, DARK_ROWS = 16, 12
SMALL = {
    "simulation": {
        "sessions_per_lens": 1,
        "lenses": ["06mm", "08mm-flat"],
        "board": {"stripes": 2},
        "catalog": {"08mm-flat": {"flat_field": {"flat_rows": FLAT_ROWS, "dark_rows": DARK_ROWS}}},
    }
}


def test_flat_field_entry_gets_flat_and_dark(tmp_path, workflow_config):
    (tmp_path / "small.yaml").write_text(yaml.safe_dump(SMALL))  # merged into config.yaml
    flat_dir = tmp_path / "data" / "synthetic" / "08mm-flat" / "s01"
    plain_dir = tmp_path / "data" / "synthetic" / "06mm" / "s01"
    targets = [
        str(p.relative_to(tmp_path)) for p in (flat_dir / "dark.png", plain_dir / "session.yaml")
    ]
    r = snakemake(tmp_path, *targets)
    assert "simulate_flat_dark" in r.stdout + r.stderr
    assert not (plain_dir / "flat.png").exists() and not (plain_dir / "dark.png").exists()

    s = session.load_session(tmp_path / "data", "synthetic/08mm-flat/s01")
    flat = session.read_png_samples(flat_dir / "flat.png", s.pixels, session.FLAT_PNG)
    dark = session.read_png_samples(flat_dir / "dark.png", s.pixels, session.DARK_PNG)
    assert flat.shape == (FLAT_ROWS, s.pixels) and dark.shape == (DARK_ROWS, s.pixels)
    assert s.flat_field is not None and [p.name for p in s.input_files()][-2:] == [
        "flat.png",
        "dark.png",
    ]
    # the simulated levels, in units of full scale (8-bit samples)
    im = workflow_config["simulation"]["imaging"]
    dark_level = 100.0 / float(im["full_well_e"])
    assert dark.mean() / 255 == pytest.approx(dark_level, abs=1.5 / 255)
    centre = flat[:, s.pixels // 2 - 20 : s.pixels // 2 + 20].mean() / 255
    assert centre == pytest.approx(0.7 + dark_level, abs=0.02)
    edge = flat[:, :20].mean() / 255 - dark_level  # cos^4 of the field angle at u = 0
    x0 = (0 - 838.6) / 2107.8
    assert edge == pytest.approx(0.7 * np.cos(np.arctan(x0)) ** 4, rel=0.05)
    # each pixel's gain (its PRNU) is in the flat: 2 % rms around the shading
    ratio = (flat.mean(0) / 255 - dark_level) / np.convolve(
        flat.mean(0) / 255 - dark_level, np.ones(31) / 31, mode="same"
    )
    assert np.std(ratio[40:-40]) == pytest.approx(0.02, rel=0.25)


def test_memory_follows_the_sensor(workflow_config):
    sim = copy.deepcopy(workflow_config["simulation"])
    assert simulate.memory_mb(sim, "06mm") == simulate.SIMULATE_MIN_MB
    assert simulate.memory_mb(sim, "16k-35mm") > 1500  # 1.18 GB measured for one session
    sim["board"]["stripes"] = 2
    for key in ("06mm", "2k-16mm"):
        spec, seeds = simulate.session_spec(sim, key, 1)
        made = simulate.simulate_session(spec, seeds, make_image=False).turntable["row"].size
        assert simulate.expected_captures(sim, key) == pytest.approx(made, rel=0.15), key


def test_more_than_99_sessions_per_lens_are_planned(tmp_path):
    """Session ids are s01 .. s99, then s100 ..: the simulate rule makes every one."""
    (tmp_path / "small.yaml").write_text(
        yaml.safe_dump({"simulation": {"sessions_per_lens": 101, "lenses": ["06mm"]}})
    )
    r = snakemake(tmp_path, "-n", "data/synthetic/06mm/s101/captures.png")
    assert "simulate" in r.stdout + r.stderr
