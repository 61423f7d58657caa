"""linecal-check (linecal.check): a good session gets its summary, a broken one its message.

- a synthetic 2-stripe session passes: exit 0, one line per stripe with its
  captures and pan range, the reference edges and how many reach u_m (every
  stripe's counts as the edge stage finds them), and Section 3.3's estimate;
- the same session with the wrong sensor width in session.yaml: exit 1 and the
  session reader's message (file, problem, fix), no summary;
- the checker writes nothing into the session directory;
- Section 3.3 (linecal.applicability, shared with the certificate): before a run
  the nominal focal length's verdict, after it the fitted one, the two differing
  near the limit (hand-computed beta).
"""

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from linecal import paper, session, simulate
from linecal.applicability import assess
from linecal.check import check_session
from linecal.cli import check as check_cli

TOOL = Path(sys.executable).parent / "linecal-check"  # the console script `make venv` installs


@pytest.fixture(scope="module")
def good(tmp_path_factory, workflow_config):
    sim_cfg = copy.deepcopy(workflow_config["simulation"])
    sim_cfg["board"]["stripes"] = 2
    spec, seeds = simulate.session_spec(sim_cfg, "06mm", 1)
    sim = simulate.simulate_session(spec, seeds)
    directory = tmp_path_factory.mktemp("check") / "lab" / "s01"
    session.write_session(directory, sim.meta, sim.image, sim.turntable, sim.truth)
    return directory, sim


def test_good_session_prints_the_summary(good):
    """The README's command, through the installed console script."""
    directory, sim = good
    before = sorted(p.name for p in directory.iterdir())
    r = subprocess.run(
        [str(TOOL), str(directory), "--data-root", str(directory.parents[1])],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    out = r.stdout
    lines = out.splitlines()
    assert "lens 6mm, session s01 (synthetic)" in lines[0]
    assert "2 stripes" in out and "1436 px" in out
    stripe, pan = sim.turntable["stripe"], sim.turntable["pan_deg"]
    for s in (1, 2):
        rows = [ln.split() for ln in lines if ln.split()[:1] == [str(s)]]
        assert len(rows) == 1, f"no single summary line for stripe {s}"
        _, captures, pan_min, pan_max, _, ref_edges, reach = rows[0]
        assert int(captures) == int((stripe == s).sum())
        assert float(pan_min) == pytest.approx(pan[stripe == s].min(), abs=1e-3)
        assert float(pan_max) == pytest.approx(pan[stripe == s].max(), abs=1e-3)
        assert 0 < int(reach) <= int(ref_edges)
    assert "applicability (Section 3.3)" in out and "ok (beta > alpha)" in out
    assert "the paper asks for ten or more" in out  # only 2 stripes
    assert sorted(p.name for p in directory.iterdir()) == before


def test_summary_counts_are_the_edge_stages(good):
    directory, _ = good
    summary = check_session(directory)
    reach = sum(t.reach_u_m for t in summary.stripes)
    assert reach >= 8  # enough reference edges reach u_m for the solver
    beta = summary.applicability["beta_deg"]
    # nominal 6 mm on the 1436 x 3.2 um sensor: FOV = 2 atan(2.2976 / 6) = 42.0 deg
    assert beta == pytest.approx(np.degrees(2 * np.arctan(2.2976 / 6.0)) / 1436, rel=1e-3)


def test_wrong_width_prints_the_message_and_exits_1(good, tmp_path, capsys, linecal_log):
    directory, _ = good
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("captures.png", "turntable.vnl"):
        (bad / name).write_bytes((directory / name).read_bytes())
    meta = yaml.safe_load((directory / "session.yaml").read_text())
    meta["sensor"]["pixels"] = 2048
    (bad / "session.yaml").write_text(yaml.safe_dump(meta))
    assert check_cli.main([str(bad)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert (
        f"{bad / 'captures.png'}: width is 1436 px but session.yaml says sensor.pixels: 2048"
        in captured.err
    )
    assert "Fix: re-export the captures at full sensor width or correct sensor.pixels" in (
        captured.err
    )


def test_before_a_run_the_nominal_verdict_after_it_the_fitted_one():
    """Section 3.3 near its limit: 35 mm nominal on 1436 x 3.2 um, alpha 0.005 deg.
    fx = 35000 / 3.2 = 10937.5 px: beta = 2 atan(718 / 10937.5) / 1436 = 0.00523 deg
    > alpha; a fitted fx of 11500 px: 2 atan(718 / 11500) / 1436 = 0.00498 deg <= alpha."""
    before = assess(35.0, 3.2, 1436, 717.5, 0.005)
    nominal_beta = np.degrees(2 * np.arctan(718 / 10937.5)) / 1436
    assert before.of_record["beta_deg"] == pytest.approx(nominal_beta, rel=1e-9)
    assert before.of_record["ok"] and before.uses == "nominal focal length"
    assert not before.verdicts_differ
    fitted = {"alpha_deg": 0.005, "beta_deg": np.degrees(2 * np.arctan(718 / 11500)) / 1436}
    fitted |= {"ok": False, "fx_from": "paper"}
    after = assess(35.0, 3.2, 1436, 717.5, 0.005, fitted)
    assert after.of_record["ok"] is False and after.uses == "paper"
    assert after.nominal["ok"] and after.verdicts_differ
    # linecal-check's verdict is the nominal one (the run's is the fit's)
    assert paper.applicability(11500, 717.5, 1436, 0.005)["ok"] is False
