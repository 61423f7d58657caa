"""linefit.bound: the Bayesian Cramer-Rao bound where the fit holds a global the data
cannot fix (issue 22), against the fit's errors on simulated sessions of known truth."""

from __future__ import annotations

import numpy as np
import pytest

from linecal import simulate

HEAD = {"kind": "pan_over_tilt", "tilt_span_deg": 5.0, "tilt_offset_deg": 0.3, "pitch_deg": 0.2}
CX_MM = 2.5  # range_offset_x_mm / HELD_RANGE_SIGMAS: the held c_x's 1-sigma


def _session(workflow_config, lens: str, dx_mm: float):
    """A pan-over-tilt session of `lens`, its projection centre dx_mm sideways of the
    catalog's (head frame x), the same edge noise whatever dx_mm."""
    from benchmarks import obsim

    spec, seeds = simulate.session_spec(workflow_config["simulation"], lens, 1)
    spec["turntable"]["sweep_stride_steps"] = 64  # fewer captures: a fast fit
    x, z = spec["geometry"]["axis_offset_mm"]
    spec["geometry"]["axis_offset_mm"] = [float(x) + dx_mm, float(z)]
    spec["head"] = dict(HEAD)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    _, obs = obsim.observe(sim, 0.03, np.random.default_rng(1))
    ideal = obsim.observe(sim, 0.0, np.random.default_rng(0))[1]
    return sim, obs, ideal, obsim.truth_geometry(sim)


def test_the_held_cx_prior_makes_the_bound_cover_the_error_it_causes(workflow_config):
    """35 mm: the data cannot fix c_x and the fit holds it. A c_x of +-1 prior sigma
    (2.5 mm) moves the fit's u0 by far more than the bound over the free globals alone
    (c_x known to it); the Bayesian bound (c_x free with its prior) covers it: the half
    difference of the two fits' u0 errors (the c_x's part; the same noise) is within
    0.7-1.3 of it, and over 3x the old bound."""
    from linecal.linefit import FitSettings, cramer_rao_bound, fit_session

    settings = FitSettings(cross_validation=False)
    err, old, new = [], [], []
    for dx in (-CX_MM, CX_MM):
        sim, obs, ideal, truth = _session(workflow_config, "35mm", dx)
        fit = fit_session(obs, sim.meta, settings)
        assert fit.converged and "c_x" in fit.held
        err.append(fit.values["u0"] - sim.truth["intrinsics"]["u0_px"])
        kw = {"free_names": tuple(fit.free_names), "settings": settings}
        kw["psi_free"] = fit.psi_free
        old.append(cramer_rao_bound(ideal, sim.meta, truth, 0.03, **kw)["u0"])
        b = cramer_rao_bound(ideal, sim.meta, truth, 0.03, held=tuple(fit.held), **kw)
        assert b["prior_sigmas"]["c_x"] == pytest.approx(CX_MM)
        new.append(b["u0"])
    share = abs(err[1] - err[0]) / 2
    assert share > 3 * max(old)
    assert 0.7 < share / np.mean(new) < 1.3


def test_a_global_held_by_the_settings_gets_no_prior(workflow_config):
    """fit_axis_offset_x: hold keeps c_x known to the bound (the user's setting), while
    the same c_x held for want of information is free in it with its prior."""
    from linecal.linefit import FitSettings, cramer_rao_bound

    sim, _, ideal, truth = _session(workflow_config, "35mm", 0.0)
    names = ("fx", "u0", "k1", "c_z")
    held = FitSettings(cross_validation=False, fit_axis_offset_x="hold")
    b = cramer_rao_bound(ideal, sim.meta, truth, 0.03, names, held, held=("c_x",))
    assert b["prior_sigmas"] == {} and "c_x" not in b["free_names"]
    auto = FitSettings(cross_validation=False)
    a = cramer_rao_bound(ideal, sim.meta, truth, 0.03, names, auto, held=("c_x",))
    assert "c_x" in a["free_names"] and a["u0"] > b["u0"]
