"""The accuracy benchmark's parts (benchmarks.{design, sessions, obsim, methods, mount,
summary, targets, accuracy}, linefit.cramer_rao_bound and the rules), on small, fast
scenarios.

What the tests prove:
- the observation-level model is the simulator's geometry: noise-free, the
  fit's model evaluated at the mapped truth reproduces every observation to
  1e-9 px on the axis (and within 0.01 px with a 10 mm offset, where the
  fit's single board distance meets the simulator's tilted stripes); pixel-level
  edges are the sub-pixel ones rounded;
- the Cramer-Rao bound is the spread of an efficient estimator: over 16 noisy
  repeats the fit's fx and u0 spread lies within the 95 % interval of the
  bound, and the fit's own sigma at the solution equals the bound within 15 %;
  with the centre held on the axis the bound is tighter (it knows more);
- the paper block (least squares) on noise-free sub-pixel edges recovers fx
  and u0, and its bound and common-offset sensitivity are finite;
- the design: 8 session scenarios per lens (star) or 36 (full) with the
  default levels, every lens x stride rendered at the baseline noise and
  offset, fixed-pattern and mount scenarios named by their factor;
- mount sessions are one mount (one id, the true offset, one session per
  distance, the same intrinsics), and the joint method is skipped with its
  reason until linefit has a joint fit, and reports against the truth once it
  has one;
- a fixed-pattern session is extracted raw and flat-field corrected; with a 2 %
  PRNU the corrected edges are closer to the true positions;
- the summary counts wrong minima (> 5 stated sigmas) and the flagged ones,
  and the fixed-pattern table finds a bias beyond the noise where there is one;
- a scenario runs every method on the same data; the summary, the tables, the
  targets and the figure come out; `snakemake benchmark_accuracy` and its
  report run on a tiny design.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.stats import chi2

from benchmarks import accuracy as ba
from benchmarks import mount, obsim, sessions
from benchmarks import summary as summ
from benchmarks.design import Scenario, scenarios, seed_plan, session_scenarios
from benchmarks.methods import BenchSettings, run_least_squares
from linecal import linefit, simulate, tableformat


@pytest.fixture(scope="module")
def cfg(workflow_config):
    return workflow_config


def small_simulation(cfg, stripes: int) -> dict:
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = stripes
    return simulation


def small_session(cfg, lens="16mm", stride=16, offset_mm=0.0, stripes=4, seed=1):
    bench = cfg["benchmarks"]["accuracy"]
    sc = Scenario(lens, "paper", offset_mm, stride)
    spec, seeds = sessions.session_spec(small_simulation(cfg, stripes), bench, sc, seed)
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    return sim, sessions.session_meta(sim)


@pytest.mark.parametrize(("offset_mm", "tol_px"), [(0.0, 1e-9), (10.0, 1e-2)])
def test_truth_mapping_reproduces_noise_free_observations(cfg, offset_mm, tol_px):
    sim, meta = small_session(cfg, offset_mm=offset_mm)
    edges, obs = obsim.observe(sim, 0.0, np.random.default_rng(0))
    crb = linefit.cramer_rao_bound(obs, meta, obsim.truth_geometry(sim), 0.03)
    assert crb["model_rms_px"] < tol_px
    assert np.array_equal(obs["u_pixel_px"], np.round(obs["u_px"]))
    assert set(np.unique(edges["in_reference"])) <= {0, 1}


def test_noise_free_paper_block_is_nearly_exact(cfg):
    sim, _ = small_session(cfg, lens="06mm", stride=4, stripes=10)
    data = sessions.observed(sim, 0.0, np.random.default_rng(0), None)
    row = run_least_squares(data, BenchSettings())
    assert row["converged"], row["failure"]
    assert abs(row["fx_err_px"]) < 0.05 and abs(row["u0_err_px"]) < 0.1
    # noisy: the bound of the paper's model covers the error; u0's response to a
    # common crossing offset is that of least squares at 6 mm (measured -11 px/px)
    noisy = sessions.observed(sim, 0.03, np.random.default_rng(1), None)
    row = run_least_squares(noisy, BenchSettings())
    assert abs(row["u0_err_px"]) < 5 * row["crb_ls_u0_px"] < 5
    assert 5 < abs(row["u0_per_px"]) < 20


def test_bound_matches_the_fit_spread_and_sigma(cfg):
    sim, meta = small_session(cfg, lens="16mm", stride=8, stripes=4)
    truth = obsim.truth_geometry(sim)
    noise = 0.03
    errs, ratios, bound = [], [], None
    for k in range(16):
        _, obs = obsim.observe(sim, noise, np.random.default_rng(100 + k))
        fit = linefit.fit_session(obs, meta, initial={"fx_px": truth["fx"], "u0_px": truth["u0"]})
        if bound is None:
            bound = linefit.cramer_rao_bound(
                obs, meta, truth, noise, fit.free_names, psi_free=fit.psi_free
            )
        errs.append((fit.fx_px - truth["fx"], fit.u0_px - truth["u0"]))
        ratios.append(fit.sigmas["fx"] / bound["fx"])
    errs = np.array(errs)
    n = len(errs)
    lo, hi = (
        math.sqrt(chi2.ppf(0.025, n - 1) / (n - 1)),
        math.sqrt(chi2.ppf(0.975, n - 1) / (n - 1)),
    )
    for j, name in enumerate(("fx", "u0")):
        ratio = np.std(errs[:, j], ddof=1) / bound[name]
        assert lo * 0.9 < ratio < hi * 1.1, (name, ratio)
    assert 0.85 < np.median(ratios) < 1.15
    axis = linefit.cramer_rao_bound(
        obs, meta, truth, noise, [n for n in fit.free_names if not n.startswith("c_")]
    )
    assert axis["fx"] < bound["fx"]


def test_narrow_field_fit_holds_c_x_instead_of_failing(cfg):
    """35 mm, every 4 steps: u0, c_x and k2 share the weak direction; the fit holds c_x."""
    sim, meta = small_session(cfg, lens="35mm", stride=4, stripes=10)
    _, obs = obsim.observe(sim, 0.03, np.random.default_rng(5))
    fit = linefit.fit_session(obs, meta)
    assert "c_x" in fit.held
    assert abs(fit.fx_px - sim.truth["intrinsics"]["fx_px"]) < 5 * fit.sigmas["fx"]


def test_design(cfg):
    bench = cfg["benchmarks"]["accuracy"]
    star = session_scenarios(bench)
    assert len(star) == 8 * len(bench["lenses"])
    full = session_scenarios({**bench, "design": "full"})
    assert len(full) == 36 * len(bench["lenses"])
    assert {sc.name for sc in star} <= {sc.name for sc in full}
    every = scenarios(bench)
    assert len({sc.name for sc in every}) == len(every)
    # rendered seeds for every lens x stride at the baseline noise and offset, no others
    rendered = {(sc.lens, sc.stride) for sc in star if any(r for _, r in seed_plan(sc, bench))}
    assert rendered == {(lens, s) for lens in bench["lenses"] for s in bench["strides"]}
    fp = [sc for sc in every if sc.kind == "fixed_pattern"]
    assert [sc.name for sc in fp][-1] == "16mm-paper-z0mm-x4-prnu2pct"
    assert all(r for sc in fp for _, r in seed_plan(sc, bench))  # rendered only
    mounts = [sc for sc in every if sc.kind == "mount"]
    assert "35mm-paper-z10mm-x4-mount1000+2000" in {sc.name for sc in mounts}
    assert len(mounts) == 3 * 3 * 2


def test_the_head_factor_is_what_the_config_says(cfg):
    """One head scenario per lens and tilt span of benchmarks.accuracy.head, at the
    baseline (star: one factor at a time), each with its observation-level and rendered
    seeds; one head mount per lens and distance set; each seed's head a pan_over_tilt
    one with the tilt zero, pitch and roll within +-angle_deg, shared by the spans."""
    from benchmarks.design import head_scenarios, head_spec

    bench = cfg["benchmarks"]["accuracy"]
    h, base = bench["head"], bench["baseline"]
    heads = [sc for sc in scenarios(bench) if sc.kind == "head"]
    assert [(sc.lens, sc.tilt_span_deg) for sc in heads] == [
        (lens, float(span)) for lens in h["lenses"] for span in h["tilt_spans_deg"]
    ]
    assert {(sc.noise, sc.offset_mm, sc.stride) for sc in heads} == {
        (base["noise"], float(base["offset_mm"]), int(base["stride"]))
    }
    assert "08mm-paper-z0mm-x4-pot5deg" in {sc.name for sc in heads}
    for sc in heads:
        plan = seed_plan(sc, bench)
        assert sum(not r for _, r in plan) == h["seeds"]
        assert sum(r for _, r in plan) == h["rendered_seeds"]
    mounts = [sc for sc in head_scenarios(bench) if sc.kind == "head_mount"]
    m = h["mount"]
    assert [(sc.lens, sc.distances_mm) for sc in mounts] == [
        (lens, tuple(map(float, ds))) for lens in m["lenses"] for ds in m["distances_mm"]
    ]
    assert all(sc.is_mount and sc.tilt_span_deg == m["tilt_span_deg"] for sc in mounts)
    assert mounts[0].name == "16mm-paper-z10mm-x4-mount1000+2000-pot5deg"
    specs = [head_spec(sc, bench, 3) for sc in heads if sc.lens == heads[0].lens]
    assert [s["tilt_span_deg"] for s in specs] == [float(v) for v in h["tilt_spans_deg"]]
    for key in ("tilt_offset_deg", "pitch_deg", "roll_deg"):
        assert len({s[key] for s in specs}) == 1 and abs(specs[0][key]) <= h["angle_deg"]
    assert specs[0]["kind"] == "pan_over_tilt" and head_spec(heads[0], bench, 4) != specs[0]
    assert head_spec(Scenario("08mm", "paper", 0.0, 4), bench, 3) is None


def test_a_head_scenario_fits_with_and_without_the_head(cfg):
    """A pan-over-tilt session (+-5 deg) observed and rendered: the fit with the head
    (the cone model; the bound is the extended model's) is within a few of its sigmas,
    the fit without it on the same data far off (the cone's fx cos(tilt)); the head
    table reports the bias removed between them."""
    simulation = small_simulation(cfg, 4)
    bench = copy.deepcopy(cfg["benchmarks"]["accuracy"])
    bench["head"].update(seeds=2, rendered_seeds=1)
    sc = Scenario("08mm", "paper", 0.0, 16, "head", tilt_span_deg=5.0)
    rows = ba.run_scenario(simulation, bench, sc)
    assert {r["data"] for r in rows} == {"observations", "rendered"}
    by = {(r["data"], r["seed"], r["method"]): r for r in rows}
    fx_true = simulation["catalog"]["08mm"]["fx_px"]
    for (data, seed, method), r in by.items():
        if method == "mrcal":
            assert r["converged"] and abs(r["fx_err_px"]) < 5 * r["fx_sigma_px"]
            assert math.isfinite(r["crb_fx_px"])
            far = by[(data, seed, "mrcal_no_head")]
            # the cone: fx reads fx cos(tau) on average over the stripes (> 0.1 % at 5 deg)
            assert far["fx_err_px"] < r["fx_err_px"] - 1e-3 * fx_true
    spans = {sc.name: 5.0}
    table = summ.head_table(rows, spans, {"08mm": fx_true})
    no_head = [t for t in table if t["method"] == "mrcal_no_head"]
    assert {t["data"] for t in no_head} == {"observations", "rendered"}
    for t in no_head:
        assert t["fx_bias_removed_px"] < -1e-3 * fx_true and t["tilt_span_deg"] == 5.0
        assert t["fx_bias_removed_pct"] == pytest.approx(100 * t["fx_bias_removed_px"] / fx_true)


def mount_scenario(lens="16mm", offset_mm=10.0, distances=(1000.0, 2000.0)):
    return Scenario(lens, "paper", offset_mm, 16, "mount", None, distances)


def test_mount_sessions_and_the_joint_hook(cfg):
    bench = cfg["benchmarks"]["accuracy"]
    sc = mount_scenario()
    data = sessions.seed_sessions(small_simulation(cfg, 3), bench, sc, 2, False)
    assert [d.board_distance_mm for d in data] == [1000.0, 2000.0]
    assert len({d.meta["mount"]["id"] for d in data}) == 1
    # 10 mm along the head frame's z (u_m's line of sight): the fit's frame turns it by
    # the angle of u_m's ray (linecal.headframe)
    for d in data:
        assert d.sim.truth["geometry"]["axis_offset_mm"] == [0.0, 10.0]
        a = np.arctan(d.sim.truth["tan_theta0"])
        assert d.truth["c_z"] == pytest.approx(10.0 * np.cos(a))
        assert d.truth["c_x"] == pytest.approx(10.0 * np.sin(a))
        assert d.truth["fx"] == data[0].truth["fx"]
    st = BenchSettings()
    assert mount.joint_available() == ""  # linefit has the joint fit and its bound
    row = mount.joint_row(data, st)
    assert row["converged"] is True, row.get("failure")
    assert row["board_mm"] == "1000+2000"
    own = [linefit.fit_session(d.obs, d.meta, st.fit) for d in data]
    print(
        f"joint fx error {row['fx_err_px']:+.3f} px, bound {row['crb_fx_px']:.3f} px; "
        f"single-distance fx sigmas {[round(f.sigmas['fx'], 3) for f in own]}"
    )
    assert abs(row["fx_err_px"]) < 4 * row["crb_fx_px"]
    assert row["crb_fx_px"] < min(f.sigmas["fx"] for f in own)  # two distances help


def _matched_errors(sim, data) -> np.ndarray:
    """Every observation's position minus the nearest true edge of its capture (< 1 px)."""
    out, first_row = [], 0
    for stripe, sw in enumerate(sim.sweeps, start=1):
        mine = data.obs["stripe"] == stripe
        u_true = sw["u_true_px"][data.obs["row"][mine] - first_row]
        d = data.obs["u_px"][mine][:, None] - u_true
        d = np.where(np.isfinite(d), d, np.inf)
        best = d[np.arange(d.shape[0]), np.argmin(np.abs(d), axis=1)]
        out.append(best[np.abs(best) < 1])
        first_row += sw["u_true_px"].shape[0]
    return np.concatenate(out)


def test_fixed_pattern_raw_and_corrected(cfg):
    """2 % PRNU: the flat-field corrected edges are closer to the truth (measured RMS
    0.06 px raw, 0.03 px corrected on this session)."""
    bench = cfg["benchmarks"]["accuracy"]
    sc = Scenario("08mm", "paper", 0.0, 16, "fixed_pattern", 2.0)
    spec, seeds = sessions.session_spec(small_simulation(cfg, 2), bench, sc, 1)
    sim = simulate.simulate_session(spec, seeds, make_image=True)
    raw, corrected = sessions.rendered(sim, None)
    assert (raw.flat_field, corrected.flat_field) == ("raw", "corrected")
    rms = [float(np.sqrt(np.mean(_matched_errors(sim, d) ** 2))) for d in (raw, corrected)]
    assert rms[1] < 0.75 * rms[0], rms


def test_crossing_bias_is_the_position_error_at_the_crossings(cfg):
    """Every position within 30 px of u_m (but in the reference capture) moved by +0.05
    px: the crossings' common error comes out as 0.05 px (noise 0.03 px per edge)."""
    import dataclasses

    sim, _ = small_session(cfg, lens="16mm", stride=4, stripes=4)
    base = sessions.observed(sim, 0.03, np.random.default_rng(1), None)
    moved = []
    for sw in sim.sweeps:
        u = sw["u_true_px"].copy()
        near = np.abs(u - base.u_m_px) < 30
        near[0] = False  # the reference capture: u_i of the paper's model unchanged
        moved.append({**sw, "u_true_px": np.where(near, u + 0.05, u)})
    edges, obs = obsim.observe(
        dataclasses.replace(sim, sweeps=moved), 0.03, np.random.default_rng(1)
    )
    b0 = sessions.crossing_bias_px(base, None)
    b1 = sessions.crossing_bias_px(dataclasses.replace(base, edges=edges, obs=obs), None)
    assert abs(b0) < 0.01 and b1 - b0 == pytest.approx(0.05, abs=0.005)


def fake_rows(values, **kw):
    base = {
        "scenario": "s", "kind": "session", "data": "observations", "flat_field": "",
        "lens": "16mm", "focal_mm": 16.0, "noise": "paper", "offset_mm": 0.0, "stride": 4,
        "prnu_pct": math.nan, "board_mm": "1000", "method": "mrcal", "converged": True,
    }  # fmt: skip
    return [summ.output_row({**base, **kw, **v, "seed": i + 1}) for i, v in enumerate(values)]


def test_wrong_minima_and_bias_statistics():
    rng = np.random.default_rng(3)
    good = [{"fx_err_px": e, "u0_err_px": e, "fx_sigma_px": 1.0, "u0_sigma_px": 1.0,
             "err_over_sigma": abs(e), "cv_ok": "yes"} for e in rng.normal(0, 1, 18)]  # fmt: skip
    wrong = [
        {"fx_err_px": 9.0, "u0_err_px": 0.0, "fx_sigma_px": 1.0, "u0_sigma_px": 1.0,
         "err_over_sigma": 9.0, "cv_ok": ok} for ok in ("no", "yes")
    ]  # fmt: skip
    (s,) = summ.summarise(fake_rows(good + wrong), 3.2)
    assert (s["used"], s["wrong"], s["wrong_flagged"], s["cv_flagged"]) == (20, 2, 1, 1)

    # u0 biased by +1 px raw, unbiased corrected (sd 0.5 px, 12 seeds)
    noise = rng.normal(0, 0.5, 12)
    rows = []
    for view, bias in (("raw", 1.0), ("corrected", 0.0)):
        rows += fake_rows(
            [{"u0_err_px": bias + e, "fx_err_px": 0.0} for e in noise],
            kind="fixed_pattern", method="paper_subpixel", flat_field=view, prnu_pct=2.0,
        )  # fmt: skip
    (t,) = summ.fixed_pattern_table(rows)
    assert (t["raw_biased"], t["corrected_biased"]) == ("yes", "no")
    assert t["raw_minus_corrected_u0_mean_px"] == pytest.approx(1.0)
    assert t["raw_minus_corrected_u0_se_px"] < 1e-12  # the same noise: paired


def test_scenarios_summary_targets_and_figure(cfg, tmp_path):
    simulation = small_simulation(cfg, 4)
    bench = copy.deepcopy(cfg["benchmarks"]["accuracy"])
    bench.update(seeds=2, rendered_seeds=0, baseline={**bench["baseline"], "stride": 8})
    bench["mount"].update(seeds=2, rendered_seeds=0)
    rows = []
    for sc in (
        Scenario("08mm", "paper", 0.0, 8),
        Scenario("16mm", "paper", 0.0, 16),
        mount_scenario(distances=(1000.0, 1000.0)),
    ):
        rows += ba.run_scenario(simulation, bench, sc)
    assert len(rows) == 2 * 2 * 3 + 2 * (2 * 3 + 1)
    assert {r["method"] for r in rows} == set(ba.METHODS)
    # the same data for every method of a session
    by_session = {}
    for r in rows:
        if r["method"] != "mrcal_mount":
            key = (r["scenario"], r["seed"], r["session"])
            by_session.setdefault(key, set()).add((r["n_obs"], r["crb_fx_px"]))
    assert all(len(v) == 1 for v in by_session.values())

    path = tmp_path / "rows.csv"
    tableformat.write_csv(path, summ.ROW_COLUMNS, rows)
    back = summ.read_rows(path)
    assert [(r["method"], r["converged"]) for r in back] == [
        (r["method"], r["converged"]) for r in rows
    ]
    summary = summ.summarise(back, 3.2)
    baseline = {r["method"]: r for r in summary if r["lens"] == "08mm"}
    fit, ls = baseline["mrcal"], baseline["paper_subpixel"]
    assert fit["converged"] == 2 and ls["converged"] == 2
    for key in ("fx_err_sd_px", "crb_fx_px", "crb_axis_fx_px", "fx_sd_over_crb"):
        assert math.isfinite(fit[key]) and fit[key] > 0
    assert fit["crb_axis_fx_px"] < fit["crb_fx_px"]
    assert fit["fx_sd_over_crb_lo95"] < fit["fx_sd_over_crb"] < fit["fx_sd_over_crb_hi95"]
    assert math.isfinite(ls["u0_sd_over_crb_ls"]) and math.isfinite(ls["u0_per_px"])
    # a one-distance mount: both sessions at 1 m in one single-distance group
    single = [r for r in summary if r["kind"] == "mount" and r["method"] == "mrcal"]
    assert [(r["board_mm"], r["runs"]) for r in single] == [("1000", 4)]

    texts, made = ba.summary_texts({**cfg, "benchmarks": {"accuracy": bench}}, back)
    assert "| observations | 16mm | 16 | 2 | 2 |" in texts["sessions.md"]
    assert "| observations | 16mm | 16 | 2 | " in texts["lens_stride.md"]
    met = {t["target"]: t["met"] for t in made["targets"]}
    assert all(v in ("yes", "no", "not measured") for v in met.values())
    joint = [t for t in made["targets"] if "joint fit" in t["target"]]
    if mount.joint_available():
        assert joint[0]["met"] == "not measured" and "fit_mount" in joint[0]["measured"]
    png = tmp_path / "accuracy.png"
    ba.accuracy_figure(png, made["summary"], made["fixed_pattern"], bench)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_lens_stride_table_counts_and_coverage():
    """Per lens x stride: each method's calibrated sessions, the fit's error over its
    sigma, sigma and spread over the bound; other noise levels and kinds left out."""
    bench = {"baseline": {"noise": "paper", "offset_mm": 0.0, "stride": 4}}
    cell = {"kind": "session", "noise": "paper", "offset_mm": 0.0, "lens": "08mm", "stride": 4}
    nan = math.nan
    rows = []
    for seed, (fx_err, u0_err) in enumerate([(1.0, 0.5), (-3.0, -0.5), (2.0, 1.5)], start=1):
        common = {**cell, "data": "rendered", "seed": seed}
        rows += [
            {**common, "method": "paper_published", "converged": False, "fx_err_px": 5.0},
            {**common, "method": "paper_subpixel", "converged": seed != 2, "fx_err_px": 1.0},
            {
                **common,
                "method": "mrcal",
                "converged": True,
                "fx_err_px": fx_err,
                "u0_err_px": u0_err,
                "fx_sigma_px": 1.0,
                "u0_sigma_px": 0.5,
                "crb_fx_px": 0.5,
                "crb_u0_px": 0.5,
            },
        ]
    rows.append({**rows[-1], "noise": "high"})  # another scenario: not in the table
    rows.append({**rows[-2], "kind": "fixed_pattern"})
    rows.append({**cell, "data": "rendered", "seed": 4, "method": "mrcal", "converged": False,
                 "fx_err_px": nan, "u0_err_px": nan, "fx_sigma_px": nan, "u0_sigma_px": nan,
                 "crb_fx_px": 0.5, "crb_u0_px": 0.5})  # fmt: skip
    (row,) = summ.lens_stride_table(rows, bench)
    assert (row["data"], row["lens"], row["stride"], row["sessions"]) == ("rendered", "08mm", 4, 4)
    assert (row["paper_published"], row["paper_subpixel"]) == ("3/3", "2/3")
    assert (row["mrcal"], row["mrcal_converged"]) == ("3/4", "3/4")
    assert row["fx_z_rms"] == pytest.approx(math.sqrt((1 + 9 + 4) / 3))
    assert (row["fx_within_2sigma"], row["u0_within_2sigma"]) == ("2/3", "2/3")
    assert row["fx_sigma_over_crb"] == pytest.approx(2.0)
    assert row["u0_sigma_over_crb"] == pytest.approx(1.0)
    assert row["fx_sd_over_crb"] == pytest.approx(np.std([1.0, -3.0, 2.0], ddof=1) / 0.5)


def test_snakemake_target_and_report(tmp_path):
    """`snakemake benchmark_accuracy` on a tiny design, then its report."""
    import subprocess
    import sys
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    tiny = {
        "simulation": {"board": {"stripes": 3}},
        "benchmarks": {
            "accuracy": {
                "seeds": 2,
                "rendered_seeds": 0,
                "lenses": ["16mm"],
                "offsets_mm": [0.0],
                "strides": [16],
                "baseline": {"noise": "paper", "offset_mm": 0.0, "stride": 16},
                "fixed_pattern": {"lenses": []},
                "mount": {"lenses": []},
                "head": {"lenses": [], "mount": {"lenses": []}},
            }
        },
    }
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(tiny))
    base = [
        str(Path(sys.executable).parent / "snakemake"),
        "--snakefile", str(root / "Snakefile"),
        "--directory", str(tmp_path),
        "--configfile", str(root / "config" / "config.yaml"), str(tmp_path / "tiny.yaml"),
        "--cores", "2",
        "benchmark_accuracy",
    ]  # fmt: skip
    for extra in ([], ["--report", str(tmp_path / "report.html")]):
        r = subprocess.run(base + extra, capture_output=True, text=True, check=False)
        assert r.returncode == 0, r.stderr[-3000:]
    out = tmp_path / "results" / "benchmarks" / "accuracy"
    assert sorted(p.name for p in (out / "scenarios").glob("*.csv")) == [
        "16mm-high-z0mm-x16.csv",
        "16mm-low-z0mm-x16.csv",
        "16mm-paper-z0mm-x16.csv",
    ]
    assert len(summ.read_rows(out / "scenarios" / "16mm-paper-z0mm-x16.csv")) == 2 * 3
    names = (
        "summary.csv",
        "summary.md",
        "sessions.md",
        "lens_stride.md",
        "fixed_pattern.md",
        "mount.md",
    )
    for name in (*names, "targets.md", "accuracy.png"):
        assert (out / name).is_file() and (out / f"{name}.provenance.yaml").is_file()
    assert not (tmp_path / "results" / "tables").exists()  # the default target was not run
    html = (tmp_path / "report.html").read_text()
    assert "filename=summary.csv;base64," in html and "filename=accuracy.png;base64," in html
