"""The stated sigma's systematic-turntable allowance (`linefit.fit.systematic_pan_responses`)
against the truth: the same simulated session fitted with and without a drawn smooth pan
error (`simulate.systematic_pan`, the amplitudes in truth.yaml, every other draw the
same), so that the change of fx and u0 is the fit's actual response to that error.
The sessions state a pan_over_tilt head, where the default estimates the smooth error's
amplitudes instead (mrcal_fit systematic_pan_estimate: auto): these fits set it false.
"""

from __future__ import annotations

import numpy as np
import pytest


def _paired_fits(workflow_config, lens: str, seed: int, psi_flip: bool = True):
    """(plain fit, drawn fit, sim of the drawn) of `benchmarks/head.py --gear 0 --stride 64`'s
    session `seed`, without and with a systematic error of Legendre P1..P3
    (`--systematic 3`: each amplitude 1-sigma turntable.accuracy_deg at the sweep's ends;
    the sessions of `benchmarks.psi_decision.paired`); psi_flip: mrcal_fit's
    systematic_psi_flip."""
    from benchmarks import psi_decision
    from linecal.linefit import FitSettings, fit_session

    args = psi_decision.parser().parse_args([])
    settings = FitSettings(
        cross_validation=False, systematic_pan_estimate=False, systematic_psi_flip=psi_flip
    )
    pairs = psi_decision.paired(workflow_config["simulation"], lens, seed, args)
    (plain, _), (drawn, sim) = [(fit_session(obs, s.meta, settings), s) for s, obs in pairs]
    return plain, drawn, sim


@pytest.mark.parametrize(("lens", "seed"), [("06mm", 3), ("06mm", 4), ("35mm", 2)])
def test_an_error_the_allowance_carries_does_not_free_psi(workflow_config, lens, seed):
    """Sessions where the drawn error made stage B0 free psi_s, which the same session
    without it held, while its decision took c' C^-1 c at the first psi-held solve
    (weighed with stage A's sigma_u): that d2 is still above 9 here and below it without
    the error (`benchmarks.psi_decision.decision`). The fit then jumped to the psi-free
    solution, fx and u0 moved by up to twice their linear response to the error
    (docs/benchmarks/accuracy.md "The psi_s decision and the allowance"). With the
    decision at the settled sigma_u and C + C_sys (`observability.offset_significance`)
    psi_s stays held, and the change of fx and u0 (plain to drawn) is minus the fit's
    linear response to the drawn error itself (truth.yaml's amplitudes, at every reading)
    within 10 % + 0.01 px (measured at most 6 %, 35 mm fx): what the linear allowance
    is the sigma of."""
    from benchmarks import psi_decision
    from linecal.linefit import FitSettings

    plain, drawn, sim = _paired_fits(workflow_config, lens, seed, psi_flip=False)
    args = psi_decision.parser().parse_args([])
    pairs = psi_decision.paired(workflow_config["simulation"], lens, seed, args)
    settings = FitSettings(cross_validation=False, systematic_pan_estimate=False)
    d2 = [psi_decision.decision(obs, s.meta, settings)["d2_first"] for s, obs in pairs]
    assert d2[0] < 9 < d2[1]  # the premise: the rule before would have freed psi_s
    assert not any(plain.psi_free) and not any(drawn.psi_free)
    e_deg = psi_decision.drawn_error_deg(sim, drawn.problem)
    predicted = psi_decision.predicted(drawn, e_deg)
    for q in ("fx", "u0"):
        change = drawn.values[q] - plain.values[q]
        assert abs(change - predicted[q]) < 0.1 * abs(predicted[q]) + 0.01, (q, change, predicted)


def test_the_psi_flip_adds_the_jump_where_psi_is_freed(workflow_config):
    """6 mm seed 5, where the drawn error (amplitudes -1.7, -1.8, -2.5 accuracy_deg) still
    frees psi_s (c' (C + C_sys)^-1 c = 14, `benchmarks/psi_decision.py`) and the same
    session without it holds psi_s: the opt-in allowance with the decision's flip
    (`fit._psi_flip_responses`) is at least the one without it (the psi-free layout's
    refit responses, `fit.refit_responses`) in fx and u0 and adds the jump back to the
    psi-held solution in u0 (measured 0.30 against 0.12 px, the linear responses), which
    then covers u0's change (0.34 px) within 2 of it."""
    from linecal.linefit import FitSettings
    from linecal.linefit.fit import pan_sigma_of, systematic_pan_responses

    plain, drawn, _ = _paired_fits(workflow_config, "06mm", 5)
    assert not any(plain.psi_free) and all(drawn.psi_free)  # the premise: the error frees psi
    no_flip = FitSettings(cross_validation=False, systematic_pan_estimate=False)
    linear = pan_sigma_of(
        drawn.problem,
        systematic_pan_responses(drawn.problem, drawn.layout, drawn.state, 3, no_flip),
    )
    flip = drawn.systematic_pan_sigma_px
    assert all(flip[q] >= linear[q] for q in ("fx", "u0"))
    assert flip["u0"] > 2 * linear["u0"]
    assert abs(drawn.values["u0"] - plain.values["u0"]) < 2 * flip["u0"]


def test_the_allowance_is_linear_where_psi_stays_held(workflow_config):
    """35 mm seed 1 (psi_s held in both fits, and a flip of the decision improbable
    under every shape: below fit.FLIP_MIN_PROBABILITY): the allowance is the linear
    response, bit for bit, and the change of fx from the drawn error (measured
    12.9 px) within 2.5 of it (18.4 px)."""
    from linecal.linefit.fit import pan_sigma_of, systematic_pan_responses

    plain, drawn, _ = _paired_fits(workflow_config, "35mm", 1)
    assert not any(plain.psi_free) and not any(drawn.psi_free)
    linear = systematic_pan_responses(drawn.problem, drawn.layout, drawn.state, 3)
    np.testing.assert_array_equal(linear, drawn.systematic_pan_responses)
    allowance = pan_sigma_of(drawn.problem, linear)
    change = abs(drawn.fx_px - plain.fx_px)
    assert 0.5 * allowance["fx"] < change < 2.5 * allowance["fx"]


def test_the_allowance_is_the_refit_where_psi_is_free(workflow_config):
    """6 mm seed 1 of `benchmarks/psi_free.py` (head-cx's session without the smooth
    error: the projection centre 3.7 mm off the pan axis sideways, which frees psi_s):
    each of the allowance's Legendre shapes added to the session's readings at +1 and -1
    sigma and the session fitted again from scratch (`fit_session`) moves fx by the
    allowance's row for that shape (the rms of the two changes) within 15 % + 0.02 px.
    One Gauss-Newton step from the solution (the allowance where psi_s is held)
    overshoots P3's by more than 1.5x there: the psi-free cost is curved along the
    offset and psi_s."""
    from benchmarks import psi_free
    from linecal.linefit import FitSettings, fit_session
    from linecal.linefit.fit import systematic_pan_responses

    args = psi_free.parser().parse_args(["--gear", "0"])
    sim, obs = psi_free.session(workflow_config["simulation"], "06mm", 1, args)
    settings = FitSettings(cross_validation=False, systematic_pan_estimate=False)
    fit = fit_session(obs, sim.meta, settings)
    assert all(fit.psi_free)  # the premise: the offset frees psi_s
    fx = fit.problem.global_index["fx"]
    rows = fit.systematic_pan_responses
    linear = systematic_pan_responses(fit.problem, fit.layout, fit.state, 3)
    for n in range(3):
        change = []
        for sign in (1.0, -1.0):
            shape = sign * psi_free.reading_shape(obs, fit.problem, n + 1)
            shifted = dict(obs, pan_deg=obs["pan_deg"] + shape)
            change.append(fit_session(shifted, sim.meta, settings).fx_px - fit.fx_px)
        actual = float(np.sqrt(np.mean(np.square(change))))
        assert abs(abs(rows[n][fx]) - actual) < 0.15 * actual + 0.02, (n + 1, rows[n][fx], change)
    actual_p3 = abs(rows[2][fx])
    assert abs(linear[2][fx]) > 1.5 * actual_p3  # the linear step's overshoot, P3


def test_the_yaw_branch_share_covers_a_fit_moved_along_the_yaw(workflow_config):
    """6 mm seed 5 of `benchmarks/head.py --gear 0 --stride 64 --systematic 3
    --axis-offset-x-sd-mm 2.5` (region head-cx-refit-contract): the projection centre off
    the pan axis sideways frees psi_s, and the drawn smooth error (each Legendre amplitude
    about 2 accuracy_deg) moves the fit along the board yaw's c_z (psi - psi_0) valley far
    from the true yaw (the stripes' yaws within a degree of 0), where the yaw is well
    fixed and the covariance and the allowance are small: without the yaw branch's share
    (`fit.yaw_branch_share`) fx is outside 3 of its stated sigmas. The share (the yaw
    profile's move from yaw 0, the same sign as the error) brings it within 3."""
    import math

    from benchmarks import head
    from linecal.linefit import FitSettings, fit_session

    argv = ["--gear", "0", "--stride", "64", "--systematic", "3", "--axis-offset-x-sd-mm", "2.5"]
    args = head.parser().parse_args(argv)
    _, sim, _, obs = head.simulated(workflow_config["simulation"], "06mm", 5, args, 5.0)
    fit = fit_session(
        obs, sim.meta, FitSettings(cross_validation=False, systematic_pan_estimate=False)
    )
    true_yaw = [s["yaw_deg"] for s in sim.truth["geometry"]["stripes"]]
    assert all(fit.psi_free) and max(abs(y) for y in true_yaw) < 1.0
    assert abs(fit.yaw_deg) > 10.0  # the premise: the error moved the yaw beyond 10 deg
    err = fit.fx_px - sim.truth["intrinsics"]["fx_px"]
    share = fit.yaw_branch_px.get("fx", 0.0)
    stated = fit.stated_sigmas()["fx"]
    without = math.sqrt(stated**2 - share**2)
    assert abs(err) > 3 * without  # the premise: outside 3 sigma without the share
    assert abs(err) < 3 * stated
    assert share > 0.4 * abs(err)


def test_the_yaw_minima_share_covers_a_fit_on_the_other_branch(workflow_config):
    """6 mm seed 7 of region head-cx-contract-shapes-yaw (`benchmarks/head.py
    --board-yaw-sd-deg 10 --estimate-shapes`): the board's common yaw drawn at 14 deg,
    the yaw profile has two minima within 1 in chi^2 (the hyperbola's two branches,
    `linefit.search`), the fit takes the one whose fx is 1.4 px off while the other's
    is within 0.3 px of the truth. Without the minima's share (`fit.yaw_minima_share`)
    fx is outside 3 of its stated sigmas; with it within 2."""
    import math

    from benchmarks import head
    from linecal.linefit import FitSettings, fit_session
    from linecal.linefit.fit import yaw_branch_share, yaw_minima_share

    argv = ["--gear", "0", "--stride", "64", "--systematic", "3", "--axis-offset-x-sd-mm", "2.5"]
    args = head.parser().parse_args([*argv, "--board-yaw-sd-deg", "10", "--estimate-shapes"])
    _, sim, _, obs = head.simulated(workflow_config["simulation"], "06mm", 7, args, 5.0)
    settings = FitSettings(cross_validation=False, systematic_pan_estimate=True)
    fit = fit_session(obs, sim.meta, settings)
    true_fx = sim.truth["intrinsics"]["fx_px"]
    chosen, other = fit.search.polished[:2]
    err = fit.fx_px - true_fx
    # the premise: two near-equal minima, the truth on the one not taken
    assert chosen.fx_px == pytest.approx(fit.fx_px) and other.delta_chi2 < 1.0 and abs(err) > 1.0
    assert abs(other.fx_px - true_fx) < 0.3 * abs(err)
    stated = fit.stated_sigmas()["fx"]
    minima = yaw_minima_share(fit.search)["fx"]
    move = yaw_branch_share(fit.search)["fx"]
    assert fit.yaw_branch_px["fx"] == pytest.approx(math.hypot(move, minima))
    without = math.sqrt(stated**2 - minima**2)
    assert abs(err) > 3 * without  # the premise: outside 3 sigma without the share
    assert abs(err) < 2 * stated


def test_the_yaw_minima_share_is_a_mixture_s_mean_square():
    """Two minima of equal chi^2 fx 2 px apart: half the posterior mass on each, so the
    mean square about the chosen one is 2 px^2 (share sqrt(2)); a third end whose chi^2
    is below the chosen's did not stop (`search.polished`) and is left out; one of
    delta_chi2 2 ln 3 has a quarter of the mass: 1 px^2 at 2 px."""
    from linecal.linefit.fit import yaw_minima_share
    from linecal.linefit.search import Minimum, YawSearch

    def search(*minima):
        empty = np.zeros(1)
        return YawSearch(empty, empty, empty, empty, empty, empty, (0,), 1, 1.0, minima)

    chosen = Minimum(0.0, 0.0, 1000.0, 700.0, 0.0, 0.0)
    other = Minimum(10.0, 0.0, 1002.0, 700.0, 0.0, 0.0)
    running = Minimum(-10.0, -5.0, 1010.0, 700.0, 0.0, 0.0)
    assert yaw_minima_share(search(chosen, other, running))["fx"] == pytest.approx(2**0.5)
    assert yaw_minima_share(search(chosen, other, running))["u0"] == 0.0
    third = Minimum(10.0, 2 * np.log(3.0), 1002.0, 700.0, 0.0, 0.0)
    assert yaw_minima_share(search(chosen, third))["fx"] == pytest.approx(1.0)
    assert yaw_minima_share(search(chosen)) == {"fx": 0.0, "u0": 0.0}
    assert yaw_minima_share(None) == {}
