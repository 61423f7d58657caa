"""The randomised realism suite's own pieces (benchmarks/realism.py; not installed).

Proves: every seed draws the same rig every time, within the ranges the suite
names; the rig effects keep every stripe's reference capture first and only
drop sweep captures, in the drawn direction; the swap check finds a track that
was made to change true edge and none in exact tracks. (Its --doc region:
tests/test_docpages.py.)
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from benchmarks import realism
from linecal import simulate


def test_each_seed_draws_one_rig_within_the_ranges():
    a, b = realism.draw_conditions(3, True), realism.draw_conditions(3, True)
    assert a == b and a != realism.draw_conditions(4, True)
    for seed in range(50):
        c = realism.draw_conditions(seed, seed % 2 == 0)
        assert c["lens"] in realism.LENSES
        assert 0.5 <= c["blur_sigma_px"] <= 2.5 and c["adc_bits"] in (8, 10, 12, 16)
        assert c["black_ratio"] <= 0.25 / 0.55 + 1e-12 and c["direction"] in (
            "up",
            "down",
            "alternate",
        )
        assert 1 <= c["stride_steps"] <= 16 and 0 <= c["drop_fraction"] <= 0.05


@pytest.fixture(scope="module")
def small_sim(workflow_config):
    cfg = copy.deepcopy(workflow_config["simulation"])
    cfg["board"]["stripes"] = 3
    cond = realism.draw_conditions(7, False) | {"lens": "16mm", "stride_steps": 8}
    spec, seeds = realism.session_spec(cfg, cond)
    return simulate.simulate_session(spec, seeds, make_image=False), cond


@pytest.mark.parametrize("direction", ["up", "down", "alternate"])
def test_rig_effects_keep_the_references_and_the_direction(small_sim, direction):
    sim, cond = small_sim
    cond = cond | {"direction": direction, "drop_fraction": 0.05, "gap_steps": 60}
    out, kept = realism.rig_effects(sim, cond, np.random.default_rng(1))
    tt = out.turntable
    assert np.array_equal(tt["row"], np.arange(tt["row"].size))
    for k, order in enumerate(kept):
        rows = np.flatnonzero(tt["stripe"] == k + 1)
        assert tt["reference"][rows[0]] == 1 and tt["reference"][rows[1:]].sum() == 0
        assert order[0] == 0 and rows.size == order.size < sim.sweeps[k]["reading_deg"].size
        pans = tt["pan_deg"][rows[1:]]
        down = direction == "down" or (direction == "alternate" and k % 2)
        assert np.all(np.diff(pans) < 0) if down else np.all(np.diff(pans) > 0)
        # the kept sweep index of each row holds that row's pan
        np.testing.assert_array_equal(out.sweeps[k]["reading_deg"][order], tt["pan_deg"][rows])


def test_the_swap_check_sees_a_track_change_edge(small_sim, tmp_path):
    from linecal import vnlog

    sim, cond = small_sim
    out, kept = realism.rig_effects(
        sim, cond | {"drop_fraction": 0.0, "gap_steps": 0}, np.random.default_rng(2)
    )
    rows, edge, u, stripe = [], [], [], []
    r0 = 0
    for k, order in enumerate(kept):
        u_true = out.sweeps[k]["u_true_px"][order]
        for e in (3, 5):
            ok = np.flatnonzero(np.isfinite(u_true[:, e]))
            rows.append(r0 + ok)
            edge.append(np.full(ok.size, e))
            u.append(u_true[ok, e])
            stripe.append(np.full(ok.size, k + 1))
        r0 += order.size
    obs = {
        "row": np.concatenate(rows),
        "stripe": np.concatenate(stripe),
        "edge": np.concatenate(edge),
        "u_px": np.concatenate(u),
    }
    fmts = {"u_px": "%.4f"}

    def write(o):
        text = vnlog.format_table(o, fmts, ["test"])
        (tmp_path / "observations.vnl.gz").write_bytes(
            vnlog.encode(text, tmp_path / "observations.vnl.gz")
        )
        return realism.swapped_tracks(out, kept, tmp_path)

    assert write(obs) == (0, 6)
    swapped = dict(obs, edge=obs["edge"].copy())
    first = np.flatnonzero((obs["stripe"] == 1) & (obs["edge"] == 5))[:5]
    swapped["edge"][first] = 3  # five observations of edge 5 put on edge 3's track
    assert write(swapped)[0] == 1
