"""The accuracy benchmark's parts (linecal.studies.obsim, linefit.cramer_rao_bound,
linecal.studies.accuracy and its rules), on small, fast scenarios.

What the tests prove:
- the observation-level model is the simulator's geometry: noise-free, the
  fit's model evaluated at the mapped truth reproduces every observation to
  1e-9 px on the axis (and within 0.01 px with a 10 mm offset, where the
  fit's single board distance meets the simulator's tilted stripes); pixel-level
  edges are the sub-pixel ones rounded;
- the Cramer-Rao bound is the spread of an efficient estimator: over 16 noisy
  repeats the fit's fx and u0 spread lies within the 95 % interval of the
  bound, and the fit's own sigma at the solution equals the bound within 15 %;
- with the centre held on the axis the bound is tighter (it knows more);
- a benchmark scenario runs all three methods on the same data, and the
  summary, the targets and the figure come out with finite, sane figures (the
  paper as published is worse than on sub-pixel edges; sub-pixel edges with
  no noise recover fx within 0.05 px);
- the design has 7 scenarios per lens (star) or 27 (full), names unique;
- a fit that earlier stopped on "the observations do not determine the
  intrinsics" (35 mm, every 4 steps: u0, c_x and k2 share the weak direction)
  now holds c_x and fits.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.stats import chi2

from linecal import linefit, simulate, tables
from linecal.studies import accuracy as ba
from linecal.studies import obsim
from linecal.studies.design import Scenario, scenarios


@pytest.fixture(scope="module")
def cfg(workflow_config):
    return workflow_config


def small_session(cfg, lens="16mm", stride=16, offset_mm=0.0, stripes=4, seed=1):
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = stripes
    bench = cfg["benchmarks"]["accuracy"]
    spec, seeds = ba.session_for(
        simulation, bench, Scenario(lens, "paper", offset_mm, stride), seed
    )
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    return sim, ba._meta(sim)


@pytest.mark.parametrize(("offset_mm", "tol_px"), [(0.0, 1e-9), (10.0, 1e-2)])
def test_truth_mapping_reproduces_noise_free_observations(cfg, offset_mm, tol_px):
    sim, meta = small_session(cfg, offset_mm=offset_mm)
    edges, obs = obsim.observe(sim, 0.0, np.random.default_rng(0))
    crb = linefit.cramer_rao_bound(obs, meta, obsim.truth_geometry(sim), 0.03)
    assert crb["model_rms_px"] < tol_px
    assert np.array_equal(obs["u_pixel_px"], np.round(obs["u_px"]))
    assert set(np.unique(edges["in_reference"])) <= {0, 1}


def test_noise_free_subpixel_paper_is_nearly_exact(cfg):
    sim, _ = small_session(cfg, lens="06mm", stride=4, stripes=10)
    edges, _ = obsim.observe(sim, 0.0, np.random.default_rng(0))
    truth = obsim.truth_geometry(sim)
    row = ba.run_paper(edges, "paper_subpixel", 717.5, truth, 1436, ba.paper.PaperSettings())
    assert row["converged"]
    assert abs(row["fx_err_px"]) < 0.05
    assert abs(row["u0_err_px"]) < 0.1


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


def test_design_star_and_full(cfg):
    bench = cfg["benchmarks"]["accuracy"]
    star = scenarios(bench)
    assert len(star) == 7 * len(bench["lenses"])
    assert len({sc.name for sc in star}) == len(star)
    assert ba.is_baseline(star[0], bench)
    full = scenarios({**bench, "design": "full"})
    assert len(full) == 27 * len(bench["lenses"])
    assert {sc.name for sc in star} <= {sc.name for sc in full}


def test_scenario_summary_targets_and_figure(cfg, tmp_path):
    simulation = copy.deepcopy(cfg["simulation"])
    simulation["board"]["stripes"] = 4
    bench = {**cfg["benchmarks"]["accuracy"], "seeds": 3, "rendered_seeds": 0}
    rows = []
    for sc in (Scenario("16mm", "paper", 0.0, 1), Scenario("16mm", "paper", 0.0, 16)):
        rows += ba.run_scenario(simulation, bench, sc)
    assert len(rows) == 2 * 3 * len(ba.METHODS)
    assert {r["method"] for r in rows} == set(ba.METHODS)
    # the same data for every method of a seed
    by_seed = {}
    for r in rows:
        by_seed.setdefault((r["scenario"], r["seed"]), set()).add((r["n_obs"], r["crb_fx_px"]))
    assert all(len(v) == 1 for v in by_seed.values())

    path = tmp_path / "rows.csv"
    tables.write_csv(path, ba.ROW_COLUMNS, rows)
    back = ba.read_rows(path)
    assert [r["method"] for r in back] == [r["method"] for r in rows]
    assert [r["converged"] for r in back] == [r["converged"] for r in rows]

    summary = ba.summarise(back, 3.2)
    assert len(summary) == 2 * len(ba.METHODS)
    every_step = {r["method"]: r for r in summary if r["stride"] == 1}
    fit, sub, pub = every_step["mrcal"], every_step["paper_subpixel"], every_step["paper_published"]
    assert fit["converged"] == 3 and sub["converged"] == 3
    for key in ("fx_err_sd_px", "crb_fx_px", "crb_axis_fx_px", "fx_sd_over_crb"):
        assert math.isfinite(fit[key]) and fit[key] > 0
    assert fit["crb_axis_fx_px"] < fit["crb_fx_px"]
    assert fit["fx_sd_over_crb_lo95"] < fit["fx_sd_over_crb"] < fit["fx_sd_over_crb_hi95"]
    assert fit["distortion_err_max_px"] < 0.1
    if pub["converged"]:
        assert pub["fx_err_rms_px"] > sub["fx_err_rms_px"]

    t = ba.targets(summary, bench)
    assert [x["met"] in (True, False) for x in t] == [True] * 3
    assert "16mm" not in t[2]["measured"] and "not run" in t[2]["measured"]
    png = tmp_path / "accuracy.png"
    ba.accuracy_figure(png, summary, {**bench, "baseline": {**bench["baseline"], "stride": 1}})
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_narrow_field_fit_holds_c_x_instead_of_failing(cfg):
    sim, meta = small_session(cfg, lens="35mm", stride=4, stripes=10)
    _, obs = obsim.observe(sim, 0.03, np.random.default_rng(5))
    fit = linefit.fit_session(obs, meta)
    assert "c_x" in fit.held
    assert abs(fit.fx_px - sim.truth["intrinsics"]["fx_px"]) < 5 * fit.sigmas["fx"]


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
    assert len(ba.read_rows(out / "scenarios" / "16mm-paper-z0mm-x16.csv")) == 2 * len(ba.METHODS)
    for name in ("summary.csv", "summary.md", "targets.md", "accuracy.png"):
        assert (out / name).is_file() and (out / f"{name}.provenance.yaml").is_file()
    assert not (tmp_path / "results" / "tables").exists()  # the default target was not run
    html = (tmp_path / "report.html").read_text()
    assert "filename=summary.csv;base64," in html and "filename=accuracy.png;base64," in html
