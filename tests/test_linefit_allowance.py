"""The stated sigma's systematic-turntable allowance (`linefit.fit.systematic_pan_responses`)
against the truth: the same simulated session fitted with and without a drawn smooth pan
error (`simulate.systematic_pan`, the amplitudes in truth.yaml, every other draw the
same), so that the change of fx and u0 is the fit's actual response to that error.
"""

from __future__ import annotations

import numpy as np
import pytest

from linecal import simulate


def _paired_fits(workflow_config, lens: str, seed: int):
    """(plain fit, drawn fit, sim of the drawn) of `benchmarks/head.py --gear 0 --stride 64`'s
    session `seed`, without and with a systematic error of Legendre P1..P3
    (`--systematic 3`: each amplitude 1-sigma turntable.accuracy_deg at the sweep's ends)."""
    from benchmarks import head as bench
    from benchmarks import obsim
    from linecal.linefit import FitSettings, fit_session

    args = bench.parser().parse_args(["--stride", "64", "--gear", "0"])
    out = []
    for shapes in (0, 3):
        spec, seeds = simulate.session_spec(workflow_config["simulation"], lens, seed)
        spec["turntable"]["sweep_stride_steps"] = args.stride
        rng = np.random.default_rng([seed, 22])
        spec["head"] = bench.draw_head(rng, 5.0, args.angle_deg, args.row_offset_px)
        spec["turntable"] |= bench.draw_gear(rng, spec["turntable"]["accuracy_deg"], 0.0)
        spec["turntable"]["systematic_shapes"] = shapes
        sim = simulate.simulate_session(spec, seeds, make_image=False)
        _, obs = obsim.observe(sim, bench.EDGE_NOISE_PX, rng)
        out.append(
            (
                fit_session(
                    obs, sim.meta, FitSettings(cross_validation=False, systematic_psi_flip=True)
                ),
                sim,
            )
        )
    (plain, _), (drawn, sim) = out
    return plain, drawn, sim


@pytest.mark.parametrize(("lens", "seed"), [("06mm", 3), ("06mm", 4), ("35mm", 2)])
def test_the_allowance_covers_an_error_that_frees_psi(workflow_config, lens, seed):
    """Sessions where the drawn error makes stage B0 free psi_s, which the same session
    without it holds. The fit's change (the error's actual effect, plain to drawn) is
    then more than twice the linear allowance in fx or u0 (measured: u0 2.7x and 2.6x
    at 6 mm, fx 2.9x at 35 mm, 87 px: the jump to the psi-free solution, which no linear
    response has); the allowance with the psi decision's flip probability and jump
    (`fit._psi_flip_responses`) covers it: |change| within 2 of it in fx and u0
    (measured at most 1.7)."""
    from linecal.linefit.fit import pan_sigma_of, systematic_pan_responses

    plain, drawn, _ = _paired_fits(workflow_config, lens, seed)
    assert not any(plain.psi_free) and all(drawn.psi_free)  # the premise: the error frees psi
    linear = pan_sigma_of(
        drawn.problem, systematic_pan_responses(drawn.problem, drawn.layout, drawn.state, 3)
    )
    change = {q: abs(drawn.values[q] - plain.values[q]) for q in ("fx", "u0")}
    assert max(change[q] / linear[q] for q in change) > 2  # the linear allowance misses it
    for q in ("fx", "u0"):
        assert change[q] < 2 * drawn.systematic_pan_sigma_px[q], (q, change, linear)
        assert drawn.systematic_pan_sigma_px[q] >= linear[q]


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
