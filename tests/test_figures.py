"""The figures: written, deterministic, honest without the mrcal fit.

- on a real (small) synthetic session solved by the paper's method, the four
  session figures and the two per-lens figures are PNG files of real content,
  each with a provenance sidecar that verifies, and no temporary file is left;
- the same input gives byte-identical PNGs (rendered twice);
- a calibration.yaml without its `mrcal:` block, and no or an empty
  residuals.vnl, still gives every figure (the paper method alone);
- the paper residuals recomputed from edges.vnl and the paper block are the
  solver's own (their rms matches paper.yaml's rms_px); the distortion
  displacement matches the forward lens model;
- captures.png is read header first (as the session reader does): a header
  promising far more rows than turntable.vnl holds is refused before decoding;
- the session figures' fixed layout (no text measured before drawing) keeps every
  text they draw on the canvas and apart from the others, with and without the
  mrcal fit and with a 16k-pixel sensor's five-digit focal lengths.
"""

import copy
import math

import numpy as np
import pytest
import yaml

from linecal import LinecalError, lensmodel, provenance, session, simulate, vnlog
from linecal.calibration import SESSION_FILES, write_calibration
from linecal.plots import AGGREGATE_FIGURES, SESSION_FIGURES, figure_files, figures
from linecal.record import read_calibration
from linecal.workflow import steps

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 20_000  # a figure with axes, curves and text; an empty canvas is ~5 kB


@pytest.fixture(scope="module")
def solved(tmp_path_factory, workflow_config):
    """A 2-stripe 6 mm session, its edges, the paper's solution and calibration.yaml."""
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 2
    root = tmp_path_factory.mktemp("figures")
    data, res = root / "data" / "s01", root / "results" / "s01"
    spec, seeds = simulate.session_spec(sim_cfg, "06mm", 1)
    sim = simulate.simulate_session(spec, seeds)
    session.write_session(data, sim.meta, sim.image, sim.turntable, sim.truth)
    files = {n: data / f for n, f in SESSION_FILES.items()}
    steps.extract_edges(
        files["session_yaml"],
        files["captures"],
        files["turntable"],
        res / "edges.vnl",
        res / "observations.vnl.gz",
    )
    steps.solve_paper(files["session_yaml"], res / "edges.vnl", res / "paper.yaml")
    write_calibration(files, res / "paper.yaml", "lab/s01", res / "calibration.yaml")
    return {"data": data, "results": res, "files": files}


def with_mrcal(solved, tmp_path):
    """calibration.yaml plus an mrcal block and a residuals.vnl in the contract's form."""
    cal = yaml.safe_load((solved["results"] / "calibration.yaml").read_text())
    p = cal["paper"]
    u = np.linspace(0, 1435, 50)
    d = figures.distortion_displacement(u, p["fx_px"] + 0.3, p["u0_px"] - 0.2, p["k1"], p["k2"])
    cal["mrcal"] = {
        "lensmodel": "LENSMODEL_OPENCV4",
        "fx_px": p["fx_px"] + 0.3,
        "u0_px": p["u0_px"] - 0.2,
        "k1": p["k1"],
        "k2": p["k2"],
        "fx_sigma_px": 0.02,
        "u0_sigma_px": 0.03,
        "distortion_band": {
            "u_px": u.tolist(),
            "displacement_px": d.tolist(),
            "sigma_px": (0.001 + 0.002 * np.abs(u - 717.5) / 717.5).tolist(),
        },
    }
    cal_path = tmp_path / "calibration.yaml"
    cal_path.write_text(yaml.safe_dump(cal, sort_keys=False))
    obs = vnlog.read_numeric(solved["results"] / "observations.vnl.gz", ("row", "u_px"))
    rng = np.random.default_rng(1)
    n = obs["u_px"].size
    rejected = np.zeros(n, np.int64)
    rejected[::997] = 1
    residual = rng.normal(0, 0.03, n) + 0.5 * rejected
    table = {
        "row": obs["row"].astype(np.int64),
        "u_px": obs["u_px"],
        "residual_px": residual,
        "rejected": rejected,
    }
    res_path = tmp_path / "residuals.vnl"
    res_path.write_text(vnlog.format_table(table))
    return cal_path, res_path


def session_figures(solved, out_dir, calibration=None, residuals=None):
    r, f = solved["results"], solved["files"]
    outputs = {n: out_dir / f"{n}.png" for n in SESSION_FIGURES}
    figure_files.write_session_figures(
        calibration or r / "calibration.yaml",
        r / "edges.vnl",
        r / "observations.vnl.gz",
        f["captures"],
        f["turntable"],
        outputs,
        residuals=residuals,
    )
    return outputs


def check_written(outputs):
    for name, path in outputs.items():
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE, f"{name}: not a PNG"
        assert len(data) > MIN_BYTES, f"{name}: only {len(data)} bytes"
        found = provenance.inspect(path)
        assert found.kind == "sidecar" and found.ok, f"{name}: provenance sidecar not matching"
    folder = next(iter(outputs.values())).parent
    assert not list(folder.glob(".*.tmp")), "a temporary file was left behind"


def test_session_figures_with_mrcal_are_written_and_deterministic(solved, tmp_path):
    cal, res = with_mrcal(solved, tmp_path)
    first = session_figures(solved, tmp_path / "a", cal, res)
    second = session_figures(solved, tmp_path / "b", cal, res)
    check_written(first)
    for name in first:
        assert first[name].read_bytes() == second[name].read_bytes(), f"{name} differs run to run"


def test_session_figures_without_mrcal(solved, tmp_path):
    cal = yaml.safe_load((solved["results"] / "calibration.yaml").read_text())
    assert "mrcal" not in cal  # the paper method alone
    check_written(session_figures(solved, tmp_path / "none"))
    empty = tmp_path / "residuals.vnl"
    empty.write_text("# row stripe edge pan_deg u_px residual_px rejected\n")
    check_written(session_figures(solved, tmp_path / "empty", residuals=empty))


def calibrations(solved, tmp_path, mrcal: bool):
    """Six calibration.yaml of two lenses, fx and u0 spread; the mrcal block on some or none."""
    base = yaml.safe_load((solved["results"] / "calibration.yaml").read_text())
    if mrcal:
        cal_path, _ = with_mrcal(solved, tmp_path)
        base = yaml.safe_load(cal_path.read_text())
    paths = []
    for i in range(6):
        cal = copy.deepcopy(base)
        cal["lens"], cal["session"] = ("6mm", "16mm")[i % 2], f"s{i // 2 + 1:02d}"
        if i % 2:
            cal["nominal_focal_length_mm"] = 16
            cal["paper"]["fx_px"] = 4211.0 + 0.2 * i
            cal["applicability"] = {"alpha_deg": 0.0129, "beta_deg": 0.01342, "ok": True}
            if "mrcal" in cal:
                cal["mrcal"]["fx_px"] = 4211.3
        cal["paper"]["u0_px"] += 0.1 * i
        if i == 2:
            cal.pop("mrcal", None)  # one session without the fit
        path = tmp_path / f"cal{i}.yaml"
        path.write_text(yaml.safe_dump(cal, sort_keys=False))
        paths.append(path)
    return paths


@pytest.mark.parametrize("mrcal", [True, False])
def test_aggregate_figures(solved, tmp_path, mrcal):
    paths = calibrations(solved, tmp_path, mrcal)
    out = {}
    for run in ("a", "b"):
        out[run] = {n: tmp_path / run / f"{n}.png" for n in AGGREGATE_FIGURES}
        figure_files.write_aggregate_figures(paths, out[run])
    check_written(out["a"])
    for name in out["a"]:
        assert out["a"][name].read_bytes() == out["b"][name].read_bytes(), name


def test_paper_residuals_are_the_solvers(solved):
    cal = yaml.safe_load((solved["results"] / "calibration.yaml").read_text())
    edges = vnlog.read_numeric(solved["results"] / "edges.vnl", figures.EDGE_COLUMNS)
    res = figures.paper_residuals(edges, cal["paper"])
    assert res["u_px"].size == cal["paper"]["n_edges"]
    rms = math.sqrt(float(np.mean(res["residual_px"] ** 2)))
    assert rms == pytest.approx(cal["paper"]["rms_px"], rel=1e-6), "not the solver's residuals"


def test_distortion_displacement_matches_the_forward_model():
    fx, u0, k1, k2 = 1653.6, 801.0, -0.0983, 0.2418
    x = np.linspace(-0.45, 0.4, 41)
    u = lensmodel.project_x(x, fx, u0, k1, k2)
    expected = fx * (lensmodel.distort(x, k1, k2) - x)
    np.testing.assert_allclose(lensmodel.displacement_px(u, fx, u0, k1, k2), expected, atol=1e-9)
    np.testing.assert_allclose(
        figures.distortion_displacement(u, fx, u0, k1, k2), expected, atol=1e-9
    )
    assert figures.distortion_displacement(np.array([u0]), fx, u0, k1, k2)[0] == 0.0
    # k1 = -3 folds the field over inside the sensor: no curve to draw, an unbounded error
    with pytest.raises(ValueError, match="not monotonic"):
        lensmodel.displacement_px(u, fx, u0, -3.0, 0.0)
    assert np.isnan(figures.distortion_displacement(u, fx, u0, -3.0, 0.0)).all()
    assert lensmodel.displacement_error_px(1436, (fx, u0, -3.0, 0.0), (fx, u0, k1, k2)) == math.inf
    # the error over the sensor: 0 against itself, the largest difference of the curves else
    assert lensmodel.displacement_error_px(1436, (fx, u0, k1, k2), (fx, u0, k1, k2)) == 0.0
    xg = lensmodel.unproject_u(np.linspace(0, 1435, 201), fx, u0, k1, k2)
    slope = 1 + 3 * k1 * xg**2 + 5 * k2 * xg**4  # d x_d / d x
    worst = np.max(np.abs(fx * 0.01 * xg**3 / slope))  # first order in dk1 = 0.01
    err = lensmodel.displacement_error_px(1436, (fx, u0, k1 + 0.01, k2), (fx, u0, k1, k2))
    assert err == pytest.approx(worst, rel=0.01)


def test_applicability_curve_matches_the_paper():
    # Section 3.3 / 4.1: the 16 mm lens (fx ~ 4210 px) is at the limit alpha = 0.0129 deg
    f16 = 4210.5 * 3.2e-3
    assert figures.beta_deg(f16) == pytest.approx(0.0134, abs=2e-4)
    assert figures.beta_deg(figures.limit_focal_mm(0.0129)) == pytest.approx(0.0129, rel=1e-12)


def test_captures_promising_more_rows_than_turntable_are_refused_before_decoding(
    solved, tmp_path, monkeypatch
):
    """The figures read captures.png as the session reader does: a header promising
    40000 rows (57 MB decoded; under the bomb check's floor) against turntable.vnl's
    under 4000 is refused from the header, nothing decoded, no figure written."""
    import tracemalloc

    import cv2

    bomb = tmp_path / "captures.png"
    bomb.write_bytes(session.encode_png(np.zeros((40_000, 1436), np.uint8)))
    rows = len(vnlog.read_numeric(solved["files"]["turntable"], ("row",))["row"])
    assert rows < 4000

    def no_decoding(*args, **kwargs):
        raise AssertionError("captures.png was decoded")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    r = solved["results"]
    outputs = {n: tmp_path / "out" / f"{n}.png" for n in SESSION_FIGURES}
    tracemalloc.start()
    try:
        with pytest.raises(LinecalError, match="40000") as e:
            figure_files.write_session_figures(
                r / "calibration.yaml",
                r / "edges.vnl",
                r / "observations.vnl.gz",
                bomb,
                solved["files"]["turntable"],
                outputs,
            )
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20, f"{peak / 2**20:.0f} MB allocated"  # decoding: 57 MB
    assert e.value.fix and not (tmp_path / "out").exists()


def test_bad_calibration_is_one_clear_error(tmp_path):
    bad = tmp_path / "calibration.yaml"
    bad.write_text("format: 1\nlens: 6mm\nsession: s01\n")
    outputs = {n: tmp_path / "out" / f"{n}.png" for n in AGGREGATE_FIGURES}
    with pytest.raises(LinecalError, match="no sensor") as e:
        figure_files.write_aggregate_figures([bad], outputs)
    assert e.value.path == str(bad) and e.value.fix
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "text, problem",
    [
        ("format: 1\nlens: 6mm\nsession: s01\n", "no sensor"),
        ("format: 2\n", "format 1"),
        ("[1, 2]\n", "mapping"),
        ("a: [\n", "not valid YAML"),
    ],
)
def test_a_lens_job_names_a_bad_calibration_as_the_reader_does(tmp_path, text, problem):
    """write_lens_figures reads each calibration.yaml once (a failure result, else the
    figures'): a bad one is the LinecalError read_calibration gives, no figure written."""
    bad = tmp_path / "calibration.yaml"
    bad.write_text(text)
    outputs = {n: tmp_path / "out" / f"{n}.png" for n in SESSION_FIGURES}
    files = {k: tmp_path / f"{k}.missing" for k in ("edges", "observations", "residuals")}
    files |= {"captures": tmp_path / "captures.png", "turntable": tmp_path / "turntable.vnl"}
    with pytest.raises(LinecalError, match=problem) as e:
        figure_files.write_lens_figures([{"calibration": bad, "outputs": outputs, **files}])
    with pytest.raises(LinecalError) as direct:
        read_calibration(bad)
    assert (e.value.path, e.value.problem) == (direct.value.path, direct.value.problem)
    assert e.value.fix and not (tmp_path / "out").exists()


def test_convergence_figure_marks_the_stop_rule_round_only_where_it_was_met(tmp_path):
    """The dotted line is the round where the paper's 0.5 % rule was met (stop_rule),
    not the least-squares iteration count; a rule not met draws no line."""
    rows = [
        {"iteration": i, "fx_px": 1650.0 + i, "u0_px": 800.0, "k1": -0.1, "k2": 0.2}
        for i in range(6)
    ]
    paper = {
        "converged": True,
        "iterations": 4,
        "fx_px": 1653.6,
        "u0_px": 801.0,
        "tan_theta0": 0.001,
        "k1": -0.098,
        "k2": 0.24,
        "history": {"intrinsics": rows, "joint": rows},
        "stop_rule": {"met": True, "round": 3, "rounds_run": 6},
    }
    drawn = []

    def stop_lines(fig, path):
        """The x of every visible dotted line the saved figure draws."""
        drawn.append(
            [
                float(line.get_xdata()[0])
                for ax in fig.axes
                for line in ax.get_lines()
                if line.get_visible() and line.get_linestyle() == ":"
            ]
        )
        real_save(fig, path)

    real_save = figures._save
    figures._save = stop_lines
    try:
        figures.convergence_figure(tmp_path / "met.png", paper)
        figures.convergence_figure(
            tmp_path / "not.png", {**paper, "stop_rule": {"met": False, "rounds_run": 15}}
        )
        figures.convergence_figure(tmp_path / "again.png", paper)
    finally:
        figures._save = real_save
    # the four panels whose key the joint rows hold (not tan_theta0), at round 3
    assert drawn[0] == [3.0] * 4 and drawn[1] == [] and drawn[2] == drawn[0]
    assert (tmp_path / "met.png").stat().st_size > 1000


def test_convergence_figure_drawn_after_another_sessions_is_its_own(solved, tmp_path):
    """The convergence figure is made once per process and given each session's data:
    a session's PNG drawn after another's (different histories, limits, stop rule, and
    one without Table 3) is byte for byte the PNG drawn first, nothing left over."""
    paper = read_calibration(solved["results"] / "calibration.yaml").paper
    rows = [
        {"iteration": i, "fx_px": 900.0 - 3 * i, "u0_px": 500.0 + i, "k1": 0.01 * i}
        for i in range(4)
    ]
    other = {
        **paper,
        "converged": False,
        "history": {"intrinsics": rows, "joint": []},
        "stop_rule": {"met": True, "round": 2, "rounds_run": 4},
    }
    figures._CONVERGENCE.clear()
    figures.convergence_figure(tmp_path / "first.png", paper, "s01")
    figures.convergence_figure(tmp_path / "other.png", other, "s02")
    figures.convergence_figure(tmp_path / "again.png", paper, "s01")
    figures._CONVERGENCE.clear()
    figures.convergence_figure(tmp_path / "other_first.png", other, "s02")
    first, again = (tmp_path / "first.png").read_bytes(), (tmp_path / "again.png").read_bytes()
    assert first == again
    assert (tmp_path / "other.png").read_bytes() == (tmp_path / "other_first.png").read_bytes()
    assert first != (tmp_path / "other.png").read_bytes()


def test_residuals_figure_drawn_after_another_sessions_is_its_own(solved, tmp_path):
    """The residuals figure is made once per process and layout and given each session's
    data: a session's PNG drawn after others' (fewer observations: no bins; rejected ones
    off scale; no mrcal fit) is byte for byte the PNG drawn first."""
    cal, res = with_mrcal(solved, tmp_path)
    paper = figures.paper_residuals(
        vnlog.read_numeric(solved["results"] / "edges.vnl", figures.EDGE_COLUMNS),
        read_calibration(cal).paper,
    )
    mrcal = figure_files.read_residuals(res)
    few = {k: v[:150].copy() for k, v in mrcal.items()}
    few["rejected"][::20], few["residual_px"][::40] = 1, 5.0
    half = {k: v[: v.size // 2] for k, v in paper.items()}
    figures._RESIDUALS.clear()
    order = [("first", paper, mrcal), ("few", half, few), ("none", half, None)]
    order += [("again", paper, mrcal), ("none_again", half, None)]
    for name, p, m in order:
        figures.residuals_figure(tmp_path / f"{name}.png", p, m, 1436, "s01")
    figures._RESIDUALS.clear()
    figures.residuals_figure(tmp_path / "few_first.png", half, few, 1436, "s01")
    png = {p.stem: p.read_bytes() for p in tmp_path.glob("*.png")}
    assert png["first"] == png["again"] and png["none"] == png["none_again"]
    assert png["few"] == png["few_first"] and png["few"] != png["first"]


def test_distortion_figure_drawn_after_another_sessions_is_its_own(solved, tmp_path):
    """The distortion figure is made once per process and layout and given each session's
    data: a session's PNG drawn after others' (another band and model, no mrcal fit, a
    paper model not invertible) is byte for byte the PNG drawn first."""
    cal, _ = with_mrcal(solved, tmp_path)
    c = read_calibration(cal)
    band = c.mrcal["distortion_band"]
    other = {
        **c.mrcal,
        "distortion_band": {**band, "sigma_px": [5 * s for s in band["sigma_px"]]},
    }
    bent = {**c.paper, "k1": 5.0, "k2": -9.0}
    figures._DISTORTION.clear()
    order = [("first", c.paper, c.mrcal), ("other", bent, other), ("none", c.paper, None)]
    order += [("again", c.paper, c.mrcal), ("none_again", c.paper, None)]
    for name, p, m in order:
        figures.distortion_figure(tmp_path / f"{name}.png", c.pixels, p, m, "s01")
    figures._DISTORTION.clear()
    figures.distortion_figure(tmp_path / "other_first.png", c.pixels, bent, other, "s01")
    png = {p.stem: p.read_bytes() for p in tmp_path.glob("*.png")}
    assert png["first"] == png["again"] and png["none"] == png["none_again"]
    assert png["other"] == png["other_first"] and png["other"] != png["first"]


def test_sweep_figure_drawn_after_another_sessions_is_its_own(solved, tmp_path):
    """The sweep figure is made once per process and layout and given each session's
    data: a sweep drawn after others' (fewer rows, a 16-bit image, another stripe) is
    byte for byte the PNG drawn first."""
    f = solved["files"]
    image = session.read_captures(f["captures"], 1436)
    table = figure_files.read_sweep_columns(f["turntable"], image.shape[0])
    obs = vnlog.read_numeric(solved["results"] / "observations.vnl.gz", figure_files.OBS_COLUMNS)
    refs = figure_files._reference_rows(table)
    args = (table["stripe"], table["pan_deg"], refs, obs, 717.5)
    wide = image.astype(np.uint16) * 257
    figures._SWEEP.clear()
    order = [("first", image, {}), ("few", wide, {"max_rows": 80, "stripe": max(refs)})]
    order += [("again", image, {})]
    for name, img, kw in order:
        figures.sweep_figure(tmp_path / f"{name}.png", img, *args, title="s01", **kw)
    figures._SWEEP.clear()
    figures.sweep_figure(tmp_path / "few_first.png", wide, *args, title="s01", **order[1][2])
    png = {p.stem: p.read_bytes() for p in tmp_path.glob("*.png")}
    assert png["first"] == png["again"] and png["few"] == png["few_first"]
    assert png["few"] != png["first"]


def _clear_kept_figures():
    for kept in (figures._RESIDUALS, figures._DISTORTION, figures._CONVERGENCE, figures._SWEEP):
        kept.clear()


@pytest.mark.parametrize("mrcal", [True, False])
def test_placed_titles_are_where_matplotlib_places_them(solved, tmp_path, monkeypatch, mrcal):
    """The titles given a place (figures.TITLE_Y: the convergence panels', the sweep's,
    the repeatability panels') draw every figure byte for byte as matplotlib's own
    placement of them does (TITLE_Y None: each title measured against its y axis)."""
    cal, res = with_mrcal(solved, tmp_path) if mrcal else (None, None)
    paths = calibrations(solved, tmp_path, mrcal)
    png = {}
    for run, title_y in (("placed", figures.TITLE_Y), ("matplotlib", None)):
        monkeypatch.setattr(figures, "TITLE_Y", title_y)
        _clear_kept_figures()
        outputs = session_figures(solved, tmp_path / run, cal, res)
        aggregate = {n: tmp_path / run / f"{n}.png" for n in AGGREGATE_FIGURES}
        figure_files.write_aggregate_figures(paths, aggregate)
        png[run] = {n: p.read_bytes() for n, p in {**outputs, **aggregate}.items()}
    _clear_kept_figures()
    for name, data in png["placed"].items():
        assert data == png["matplotlib"][name], f"{name}: a title is not where matplotlib puts it"


def _in_view(axis):
    """The tick labels an axis draws: those of its ticks within the view limits."""
    lo, hi = sorted(axis.get_view_interval())
    pad = 1e-9 * max(abs(lo), abs(hi), 1.0)
    locs = axis.get_majorticklocs()
    ticks = axis.get_major_ticks(len(locs))
    return [
        label
        for x, tick in zip(locs, ticks, strict=True)
        if lo - pad <= x <= hi + pad
        for label in (tick.label1, tick.label2)
    ]


def _drawn_texts(fig):
    """(name, window extent) of every text a figure draws: its suptitle, each axes'
    titles, axis labels, tick labels in view, legend entries and free texts."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = [("suptitle", fig._suptitle)] if fig._suptitle is not None else []
    for i, ax in enumerate(fig.axes):
        if not ax.axison:  # the convergence figure's text panel: its legend and text
            texts += [(f"ax{i} text", t) for t in ax.texts]
        else:
            texts += [(f"ax{i} title", ax.title), (f"ax{i} xlabel", ax.xaxis.label)]
            texts += [(f"ax{i} ylabel", ax.yaxis.label), *[(f"ax{i} text", t) for t in ax.texts]]
            texts += [(f"ax{i} xtick", t) for t in _in_view(ax.xaxis)]
            texts += [(f"ax{i} ytick", t) for t in _in_view(ax.yaxis)]
        if ax.get_legend() is not None:
            texts += [(f"ax{i} legend", t) for t in ax.get_legend().get_texts()]
    return [
        (name, t.get_window_extent(renderer))
        for name, t in texts
        if t.get_visible() and t.get_text().strip()
    ]


def test_fixed_layout_keeps_every_text_on_the_canvas_and_apart(solved, tmp_path, monkeypatch):
    """The session figures are placed by fixed margins (figures.Margins), not measured:
    every title, label, tick label and legend entry they draw lies on the canvas and
    overlaps no other, with and without the mrcal fit, and for a 16k-pixel sensor's
    five-digit focal lengths in the convergence panels."""
    drawn = {}
    real_save = figures._save
    monkeypatch.setattr(
        figures, "_save", lambda fig, path: (drawn.__setitem__(path, fig), real_save(fig, path))
    )
    cal, res = with_mrcal(solved, tmp_path)
    session_figures(solved, tmp_path / "with", cal, res)
    session_figures(solved, tmp_path / "without")
    paper = yaml.safe_load(cal.read_text())["paper"]
    wide = [
        {**row, "fx_px": 21234.5 + 0.01 * row["iteration"], "u0_px": 8191.25}
        for row in paper["history"]["intrinsics"]
    ]
    big = {**paper, "fx_px": 21234.56, "history": {"intrinsics": wide, "joint": wide}}
    figures.convergence_figure(tmp_path / "wide.png", big, "synthetic/16k-35mm/s01 (35mm)")
    assert len(drawn) == 2 * len(SESSION_FIGURES) + 1
    for path, fig in drawn.items():
        canvas = fig.bbox
        texts = _drawn_texts(fig)
        assert len(texts) > 10, f"{path.name}: only {len(texts)} texts found"
        for name, box in texts:
            inside = (
                box.x0 >= canvas.x0 - 1
                and box.y0 >= canvas.y0 - 1
                and box.x1 <= canvas.x1 + 1
                and box.y1 <= canvas.y1 + 1
            )
            assert inside, f"{path}: {name} {box.bounds} off the {canvas.bounds} canvas"
        for k, (name, box) in enumerate(texts):
            for other, obox in texts[k + 1 :]:
                w = min(box.x1, obox.x1) - max(box.x0, obox.x0)
                h = min(box.y1, obox.y1) - max(box.y0, obox.y0)
                assert w <= 1 or h <= 1, f"{path}: {name} overlaps {other}"


def test_the_sweep_is_drawn_from_the_captures_it_shows(solved, tmp_path, monkeypatch):
    """The session figures decode captures.png only up to the last capture the sweep
    shows (pngfile.decode_rows): fewer rows than the session holds, and every figure the
    one drawn from the whole image, byte for byte."""
    from linecal import pngfile

    asked, decode_rows = [], pngfile.decode_rows

    def rows(path, header, stop, role=pngfile.CAPTURES_PNG):
        asked.append((stop, header.height))
        return decode_rows(path, header, stop, role)

    monkeypatch.setattr(pngfile, "decode_rows", rows)
    first = session_figures(solved, tmp_path / "rows")
    monkeypatch.setattr(pngfile, "decode_rows", lambda p, h, stop, role: pngfile.decode(p, h, role))
    whole = session_figures(solved, tmp_path / "whole")
    ((stop, height),) = asked
    assert stop < height
    for name in SESSION_FIGURES:
        assert first[name].read_bytes() == whole[name].read_bytes(), name
