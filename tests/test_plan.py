"""linecal-plan's prediction (linecal.tools.plan) on small 6 mm rigs of the simulator:

- the predicted bound and stated sigma of fx and u0 are what the fit itself states on
  a noisy session of the planned rig (its covariance at its own solution, within 25 %:
  the bound is evaluated at the truth);
- with no pan errors (accuracy 0) the bound is proportional to the edge noise (the
  Fisher information scales as 1 / noise^2): half the noise, half the bound;
- two distances give a mount's bound; the changes come ranked, best first, each
  with its own prediction.
"""

import copy
import math

import numpy as np
import pytest

from linecal import linefit
from linecal.linefit.fit import systematic_pan_sigma
from linecal.tools import plan


@pytest.fixture(scope="module")
def simulation(workflow_config):
    sim = copy.deepcopy(workflow_config["simulation"])
    sim["board"]["stripes"] = 3
    return sim


def test_the_prediction_is_what_the_fit_states(simulation):
    setup = plan.Setup.from_catalog(simulation, "06mm")
    pred = plan.predict(setup)
    obs, meta, _ = plan.planned_sweep(setup, setup.distances_mm[0], 1, noise_px=0.03)
    fit = linefit.fit_session(obs, meta, linefit.FitSettings(cross_validation=False))
    row = pred.sessions[0]
    stated = fit.stated_sigmas()
    # the plan takes the systematic allowance's linear response at the truth; the fit adds
    # the jump of its psi_s decision where its own offset estimate may flip it (data-
    # dependent: `linefit.fit.systematic_pan_responses`), so compare without that jump
    linear = systematic_pan_sigma(fit.problem, fit.layout, fit.state, 3)
    for q in ("fx", "u0"):
        np.testing.assert_allclose(row["bound"][q], fit.sigmas[q], rtol=0.25, err_msg=q)
        without_jump = math.sqrt(
            stated[q] ** 2 - fit.systematic_pan_sigma_px[q] ** 2 + linear[q] ** 2
        )
        np.testing.assert_allclose(row["stated"][q], without_jump, rtol=0.25, err_msg=q)
        assert stated[q] >= without_jump
    assert pred.mount is None and pred.answer_fx_pct == pytest.approx(
        100 * row["stated"]["fx"] / pred.fx_px
    )


def test_the_bound_scales_with_the_edge_noise(simulation):
    base = plan.Setup.from_catalog(simulation, "06mm", accuracy_deg=0.0, edge_noise_px=0.04)
    half = plan.Setup.from_catalog(simulation, "06mm", accuracy_deg=0.0, edge_noise_px=0.02)
    a, b = plan.predict(base).sessions[0]["bound"], plan.predict(half).sessions[0]["bound"]
    for q in plan.QUANTITIES:
        assert b[q] == pytest.approx(a[q] / 2, rel=1e-6), q


def test_a_mount_and_the_ranked_changes(simulation):
    setup = plan.Setup.from_catalog(simulation, "06mm", distances_mm=(600, 1200), stride_steps=8)
    pred = plan.predict(setup)
    assert pred.mount is not None and len(pred.sessions) == 2
    assert pred.answer["fx"] == pred.mount["fx"]
    changes = plan.rank_changes(plan.Setup.from_catalog(simulation, "06mm", stride_steps=8))
    fx = [c.prediction.answer["fx"] for c in changes]
    assert fx == sorted(fx) and len(changes) == 5
    assert any("stride 4" in c.label for c in changes)


def test_a_periodic_turntable_error_is_in_the_spread_as_the_fit_moves(simulation):
    """Ground truth: one seed of the rig fitted with and without a periodic pan error
    (0.0001 deg, 60 deg period; the simulator draws the same board, pan noise and edge
    noise either way, the phase phi from the session's draws) moves fx and u0 by what
    `periodic_response` predicts at that phase; `spread` adds its rms over the phase to the
    bound, and on the default rig (no periodic error) it is the bound."""
    amplitude, period = 0.0001, 60.0
    base = plan.Setup.from_catalog(simulation, "06mm")
    wavy = copy.deepcopy(simulation)
    wavy["turntable"].update(periodic_amplitude_deg=amplitude, periodic_period_deg=period)
    setup = plan.Setup.from_catalog(wavy, "06mm")
    d = base.distances_mm[0]
    fs = linefit.FitSettings(cross_validation=False)
    obs0, meta0, sim0 = plan.planned_sweep(base, d, 1, noise_px=0.03)
    obs1, meta1, sim1 = plan.planned_sweep(setup, d, 1, noise_px=0.03)
    f0, f1 = linefit.fit_session(obs0, meta0, fs), linefit.fit_session(obs1, meta1, fs)
    phi = sim1.truth["turntable"]["periodic_phase_rad"]
    model = plan.truth_model(obs0, meta0, plan.sweeps.truth_geometry(sim0), 0.03, fs)
    response = plan.periodic_response(*model[:3], amplitude, period)
    for q in ("fx", "u0"):
        r_sin, r_cos = response[q]
        moved = f1.values[q] - f0.values[q]
        assert abs(moved) > 0.5 * f0.sigmas[q], q  # a move the check can see
        assert moved == pytest.approx(r_sin * np.cos(phi) + r_cos * np.sin(phi), rel=0.15), q
    row, plain = plan.predict(setup).sessions[0], plan.predict(base).sessions[0]
    for q in ("fx", "u0"):
        rms = np.hypot(*response[q]) / np.sqrt(2)
        assert row["spread"][q] == pytest.approx(np.hypot(row["bound"][q], rms), rel=0.05), q
        assert plain["spread"][q] == plain["bound"][q], q


def test_each_session_of_a_planned_mount_has_its_own_draws(simulation):
    """Separate captures at two distances do not share their pan errors nor their board
    distance error (sharing them cancels the pan errors in the mount's comparison of the
    distances and halves the fx spread the bound predicts); one distance keeps session
    `index`'s draws."""
    setup = plan.Setup.from_catalog(simulation, "06mm", distances_mm=(600, 1200))
    a, b = (plan.planned_sweep(setup, d, 1)[2] for d in setup.distances_mm)
    err = [s.truth["geometry"]["distance_mm"] - d for s, d in ((a, 600), (b, 1200))]
    assert err[0] != pytest.approx(err[1], abs=1e-9)
    pan_a, pan_b = (plan.sweeps.truth_geometry(s)["stripes"][1]["pan_error_deg"] for s in (a, b))
    n = min(pan_a.size, pan_b.size)
    assert np.corrcoef(pan_a[1:n], pan_b[1:n])[0, 1] < 0.5
    one = plan.Setup.from_catalog(simulation, "06mm")
    s1 = plan.planned_sweep(one, 600, 2)[2]
    from linecal import simulate

    spec, seeds = simulate.session_spec(simulation, "06mm", 2)
    spec["geometry"]["distance_mm"] = 600.0
    s2 = simulate.simulate_session(spec, seeds, make_image=False)
    assert s1.truth["geometry"]["distance_mm"] == s2.truth["geometry"]["distance_mm"]


def test_the_first_order_error_is_the_fits_own_on_a_planned_mount(simulation):
    """plan.linear_error (one Gauss-Newton step from the truth) against the joint fit's
    error from the truth on two seeds of a small 6 mm mount: within a tenth of the plan's
    spread, and not near zero (the step sees the edge noise and the pan errors)."""
    setup = plan.Setup.from_catalog(simulation, "06mm", distances_mm=(600, 1200), stride_steps=8)
    spread = plan.predict(setup).spread
    fs = linefit.FitSettings(cross_validation=False)
    sizes = []
    for seed in (1, 2):
        made = [plan.planned_sweep(setup, d, seed, noise_px=0.03) for d in setup.distances_mm]
        fit = linefit.fit_mount([m[:2] for m in made], fs)
        truth = plan.sweeps.truth_geometry(made[0][2])
        lin = plan.linear_error(setup, seed)
        for q in ("fx", "u0"):
            err = fit.values[q] - truth[q]
            assert abs(err - lin[q]) < 0.1 * spread[q], (seed, q, err, lin[q])
            sizes.append(abs(lin[q]) / spread[q])
    assert max(sizes) > 0.3, sizes
