"""The built-in simulator states the head it renders (issue 22), and the default
mrcal_fit unstated_head (widen) covers a pan-over-tilt session that states none.

Ground truth, not the code's own output:
- the simulator logs a tilt per stripe (the paper's geometry: each stripe at
  distance / cos(tilt)), so without a head stated `head.tilt_warning` would fire;
  with `turntable.head: tilt_over_pan` written it does not, and linecal's checker
  accepts the written session;
- a pan-over-tilt session fitted without its head reads fx cos(tilt) (a bias of many
  sigmas against the simulator's true fx); with the config's default the answer of
  record (`linecal.recommend`) covers the truth within 3 of its own sigmas.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import replace

import numpy as np
import pytest
from conftest import recommend_fit_alone

from linecal import config, head, session, simulate


def test_the_simulator_states_its_head_and_the_checker_accepts_it(written, caplog):
    from linecal.check import check_session

    directory, sim = written
    meta = session.read_session_meta(directory / "session.yaml")
    assert meta["turntable"]["head"] == simulate.DEFAULT_HEAD == "tilt_over_pan"
    tilts = sim.turntable["tilt_deg"].astype(float)
    assert np.ptp(tilts) > head.TILT_SAME_DEG  # the tilts differ: a warning without the head
    unstated = copy.deepcopy(meta)
    unstated["turntable"].pop("head")
    assert head.tilt_warning(unstated, sim.turntable) is not None
    with caplog.at_level(logging.WARNING):
        checked = check_session(directory)
    assert checked is not None
    assert "turntable.head" not in caplog.text  # the default session: no tilt warning


def test_a_head_block_states_its_kind_unless_told_not_to(small_simulation):
    spec, seeds = simulate.session_spec(small_simulation, "06mm", 1)
    for kind in head.HEADS:
        spec["head"] = {"kind": kind, "tilt_span_deg": 2.0}
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        assert sim.meta["turntable"]["head"] == kind
        assert head.tilt_warning(sim.meta, sim.turntable) is None
    spec["head"] = {"kind": "pan_over_tilt", "tilt_span_deg": 2.0, "state_head": False}
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    assert "head" not in sim.meta["turntable"]
    assert "turntable.head" in head.tilt_warning(sim.meta, sim.turntable)


@pytest.mark.parametrize("seed", [1, 2])
def test_widening_by_default_covers_a_pan_over_tilt_session_without_its_head(workflow_config, seed):
    """The config's default (the schema's, the key left out) is widen: the fit of a
    pan-over-tilt session (+-5 deg of tilt, 0.5 deg of tilt zero, pitch and roll)
    without its head misses fx by many of its own sigmas, the answer of record not."""
    from benchmarks import obsim
    from linecal import linefit

    cfg = copy.deepcopy(workflow_config)
    cfg["mrcal_fit"].pop("unstated_head", None)
    fs = config.settings(linefit.FitSettings, _with_schema_defaults(cfg)["mrcal_fit"], "mrcal_fit")
    assert fs.unstated_head == "widen"
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 6
    spec, seeds = simulate.session_spec(sim_cfg, "08mm", seed)
    spec["turntable"]["sweep_stride_steps"] = 16  # fewer captures: a fast fit
    rng = np.random.default_rng([seed, 22])
    zero, pitch, roll = rng.uniform(-0.5, 0.5, 3)
    spec["head"] = {
        "kind": "pan_over_tilt",
        "tilt_span_deg": 5.0,
        "tilt_offset_deg": float(zero),
        "pitch_deg": float(pitch),
        "roll_deg": float(roll),
        "state_head": False,
    }
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    assert head.tilt_warning(sim.meta, sim.turntable) is not None
    _, obs = obsim.observe(sim, 0.03, rng)  # with tilt_deg, as head.with_tilt gives it
    fit = linefit.fit_session(obs, sim.meta, replace(fs, cross_validation=False))
    block = fit.to_dict()
    intr = sim.truth["intrinsics"]
    assert abs(block["fx_px"] - intr["fx_px"]) > 3 * block["fx_sigma_px"]  # the cone bias
    rec = recommend_fit_alone(block, sim.meta)
    assert "turntable.head" in rec["reason"]
    for q in ("fx", "u0"):
        assert abs(rec[f"{q}_px"] - intr[f"{q}_px"]) <= 3 * rec[f"{q}_sigma_px"]


def _with_schema_defaults(cfg: dict) -> dict:
    """cfg with the schema's defaults filled in (as Snakemake's validate does)."""
    from snakemake.utils import validate

    cfg = copy.deepcopy(cfg)
    validate(cfg, str(config.CONFIG_SCHEMA))
    return cfg
