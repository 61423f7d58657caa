"""Plan a capture: the 1-sigma the fit will reach with a planned setup, and what buys most.

    setup = Setup.from_catalog(simulation, "16mm", distances_mm=(1000,), stride_steps=2)
    p = predict(setup)              # Prediction: per session and (two distances) the mount
    p.sessions[0]["fx"], p.answer_fx_pct
    for c in rank_changes(setup, target_fx_pct=0.005): c.label, c.prediction.answer_fx_pct

A planned setup is the built-in simulator's rig (`linecal.simulate`: a catalog
lens, or one given by its nominal focal length, fx, u0, k1, k2, on the sensor,
turntable and board of the workflow's simulation block) with what the operator
plans: board distances, stride, stripes, turntable step and accuracy, whether
the board's layout is printed and stated, the edge noise expected (0.03 px:
the extractor's measured error on the default imaging). Its sweeps are
simulated at the observation level without noise (`linecal.tools.sweeps`) and
the bound of the fit linecal runs is evaluated at the truth:

- per session the Cramer-Rao bound (as `linefit.cramer_rao_bound`) with fx, u0,
  k1, k2 and the offset c_z, c_x free less what the fit's observability check
  holds at the truth (`linefit.fit.held_globals`: `held`), the per-capture pan
  errors of turntable.accuracy_deg marginalised: `bound`, the spread the fit's
  answers will have over repeat sessions;
- `spread`, the spread the fit's fx, u0 will show over repeat sessions of the planned
  rig: the bound, and where the rig's turntable has a smooth periodic error (the
  simulation block's turntable.periodic_amplitude_deg, its phase random from session
  to session) the fit's linear response to it, averaged over the phase (a sine and a
  cosine of the amplitude: (r_sin^2 + r_cos^2) / 2); on a turntable without one
  (the default rig) `spread` is the bound;
- plus, for fx and u0, the allowance for a smooth systematic turntable error of
  accuracy_deg that the fit adds to its stated sigma (`linefit.fit.systematic_pan_sigma`
  at the truth): `stated`, the sigma calibration.yaml will state (an allowance for
  an error no angle measurement sees: the bound on a rig whose error is unknown, not
  the spread over sessions of one rig);
- with two or more distances, the mount's joint bound (`linefit.cramer_rao_bound_mount`,
  the layout used where stated): `mount` (the systematic allowance is not in it).

The answer of the setup is the mount's bound where there is one, else the first
session's stated sigma. `rank_changes` applies each of CHANGES alone and ranks
them by the answer's fx sigma, each with its gain over the setup.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from linecal.tools import sweeps

QUANTITIES = ("fx", "u0", "k1", "k2")
FREE = ("fx", "u0", "k1", "k2", "c_z", "c_x")
PLAN_NOISE_PX = 0.03  # the edge extractor's error on the simulator's default imaging


@dataclass(frozen=True)
class Setup:
    """A planned capture: the simulator's rig of catalog lens `lens_key` as `simulation`
    (the workflow config's block, changed as planned) describes it, at `distances_mm`."""

    simulation: dict = field(repr=False)
    lens_key: str
    distances_mm: tuple[float, ...]
    edge_noise_px: float = PLAN_NOISE_PX
    seed_index: int = 1  # which simulated session stands for the plan

    @classmethod
    def from_catalog(
        cls,
        simulation: dict,
        lens_key: str,
        *,
        distances_mm=None,
        stride_steps: int | None = None,
        stripes: int | None = None,
        step_deg: float | None = None,
        accuracy_deg: float | None = None,
        layout_known: bool | None = None,
        lens: dict | None = None,
        sensor: dict | None = None,
        edge_noise_px: float = PLAN_NOISE_PX,
    ) -> Setup:
        """The catalog entry `lens_key` with the planned values that are given (None: as
        the catalog has it); `lens` may set nominal_focal_length_mm, fx_px, u0_px, k1, k2
        and `sensor` pixels, pixel_pitch_um."""
        sim = copy.deepcopy(simulation)
        entry = sim["catalog"][lens_key]
        entry.pop("mount", None)
        if lens:
            entry.update(lens)
        if sensor:
            entry["sensor"] = {**entry.get("sensor", {}), **sensor}
        if stride_steps is not None:
            entry["sweep_stride_steps"] = int(stride_steps)
        tt = entry.setdefault("turntable", {})
        if step_deg is not None:
            tt["step_deg"] = float(step_deg)
        if accuracy_deg is not None:
            tt["accuracy_deg"] = float(accuracy_deg)
        board = entry.setdefault("board", {})
        if stripes is not None:
            board["stripes"] = int(stripes)
        if layout_known is not None:
            board["same_layout"] = bool(layout_known)
        dist = tuple(float(d) for d in (distances_mm or (entry["distance_mm"],)))
        return cls(sim, lens_key, dist, float(edge_noise_px))

    @property
    def entry(self) -> dict:
        return self.simulation["catalog"][self.lens_key]

    def value(self, block: str, key: str):
        """A rig value as the simulator will use it (the entry's, else the block's)."""
        if block == "catalog":
            return self.entry.get(key)
        return {**self.simulation[block], **self.entry.get(block, {})}.get(key)

    def describe(self) -> str:
        return (
            f"{self.lens_key}: distances {', '.join(f'{d:g}' for d in self.distances_mm)} mm, "
            f"stride {self.entry.get('sweep_stride_steps', 4)} steps of "
            f"{self.value('turntable', 'step_deg')} deg, accuracy "
            f"{self.value('turntable', 'accuracy_deg')} deg, "
            f"{self.value('board', 'stripes')} stripes, layout "
            f"{'stated' if self.value('board', 'same_layout') else 'not stated'}, "
            f"edge noise {self.edge_noise_px:g} px"
        )


@dataclass(frozen=True)
class Prediction:
    """`predict`'s answer: per session {quantity: 1-sigma} under `bound` and `stated`, and
    the mount's bound (None with one distance); fx_px the true fx."""

    setup: Setup = field(repr=False)
    fx_px: float
    sessions: tuple[dict, ...]  # {distance_mm, bound, spread, systematic: {fx, u0}, stated}
    mount: dict | None  # {q: 1-sigma} of the joint fit

    @property
    def answer(self) -> dict:
        """The 1-sigma of the answer of record: the mount's where there is one, else the
        first session's stated."""
        return self.mount if self.mount is not None else self.sessions[0]["stated"]

    @property
    def spread(self) -> dict:
        """{fx, u0: px} the fit's answers will spread by over repeat sessions: the mount's
        bound where there is one (a periodic error not in it), else the first session's
        `spread`."""
        return self.mount if self.mount is not None else self.sessions[0]["spread"]

    @property
    def answer_fx_pct(self) -> float:
        return 100.0 * self.answer["fx"] / self.fx_px

    def to_dict(self) -> dict:
        return {
            "setup": self.setup.describe(),
            "fx_px": self.fx_px,
            "sessions": list(self.sessions),
            "mount": self.mount,
            "answer_fx_pct": self.answer_fx_pct,
        }


def planned_sweep(setup: Setup, distance_mm: float, index: int, noise_px: float = 0.0):
    """(obs, meta, sim) of the planned rig at one distance: mount (or single session)
    `index`; each session of a mount its own draws (board distance, yaw, alignment, pan
    errors: session (index - 1) * n + j + 1 of the simulator, the j-th of n distances,
    as its mounts number them), as separate captures on a real rig have."""
    from linecal import simulate

    n = len(setup.distances_mm)
    session_index = (index - 1) * n + setup.distances_mm.index(float(distance_mm)) + 1
    spec, seeds = simulate.session_spec(setup.simulation, setup.lens_key, session_index)
    spec["geometry"]["distance_mm"] = float(distance_mm)
    if len(setup.distances_mm) > 1:  # one mount: one board printed for every distance
        spec["mount"] = {
            "id": f"plan-{setup.lens_key}",
            "distances_mm": list(setup.distances_mm),
            "sessions_per_mount": len(setup.distances_mm),
        }
    sim = simulate.simulate_session(spec, seeds, make_image=False)
    rng = np.random.default_rng(np.random.SeedSequence([index, int(distance_mm), 24]))
    return sweeps.observations(sim, noise_px, rng), sweeps.session_meta(sim), sim


def periodic_response(problem, lay, state, amplitude_deg: float, period_deg: float) -> dict:
    """{fx, u0: (r_sin, r_cos) px}: the fit's linear response to the periodic turntable
    errors amplitude_deg * sin(2 pi reading / period_deg) and * cos(...) (the physical pan
    ahead of the reading; the fit's pan, reading-based, turns the other way); a phase phi
    (the simulator's sin(2 pi reading / period + phi)) moves fx by r_sin cos phi +
    r_cos sin phi."""
    from linecal.tools.handover import pan_error_responses

    if not amplitude_deg or not period_deg:
        return {"fx": (0.0, 0.0), "u0": (0.0, 0.0)}
    w = 2 * math.pi * problem.reading_deg / period_deg
    resp = pan_error_responses(
        problem, lay, state, [-amplitude_deg * np.sin(w), -amplitude_deg * np.cos(w)]
    )
    gi = problem.global_index
    return {q: (float(resp[0, gi[q]]), float(resp[1, gi[q]])) for q in ("fx", "u0")}


def periodic_spread(problem, lay, state, amplitude_deg: float, period_deg: float) -> dict:
    """{fx, u0: px} rms over a uniform phase of `periodic_response`: sqrt((r_sin^2 +
    r_cos^2) / 2)."""
    r = periodic_response(problem, lay, state, amplitude_deg, period_deg)
    return {q: math.sqrt(0.5 * (a * a + b * b)) for q, (a, b) in r.items()}


def truth_model(obs, meta, truth, noise_px: float, settings):
    """(problem, layout, state, held) of one session at the truth, as the fit would free
    it: fx, u0, k1, k2, c_z, c_x less what its observability check holds at the truth
    (`linefit.fit.held_globals`), psi as `observable_psi` says there."""
    from linecal.linefit import bound as bound_mod
    from linecal.linefit import layout, observable_psi
    from linecal.linefit.fit import held_globals
    from linecal.linefit.noise import active_observations
    from linecal.linefit.problem import Problem

    problem = Problem.from_session(obs, meta, settings)
    state = bound_mod.truth_state(problem, truth, noise_px)
    active, _ = active_observations(
        problem, np.zeros(problem.n_obs, dtype=bool), settings.min_edge_observations
    )
    held = held_globals(problem, state, active, settings, float(truth["fx"]))
    g_free = np.isin(problem.names, [n for n in FREE if n not in held])
    psi = observable_psi(problem, g_free, active, state, settings.psi_free_offset_sigmas)
    return problem, layout(problem, g_free, psi, problem.has_pan_errors, active), state, held


def session_bound(obs, meta, truth, noise_px: float, settings, periodic=(0.0, 0.0)) -> dict:
    """{bound, spread, systematic: {fx, u0}, stated} ({q: 1-sigma}) of one session at the
    truth; periodic: the rig's (amplitude_deg, period_deg) of a periodic pan error."""
    from linecal.linefit import normal_equations
    from linecal.linefit.fit import systematic_pan_sigma

    problem, lay, state, held = truth_model(obs, meta, truth, noise_px, settings)
    cov = normal_equations(problem, lay, state).covariance().aa[: lay.col_psi, : lay.col_psi]
    names = list(lay.free_names)
    bound = {q: float(math.sqrt(cov[names.index(q), names.index(q)])) for q in QUANTITIES}
    sysm = systematic_pan_sigma(problem, lay, state, settings.systematic_pan_shapes)
    stated, spread = dict(bound), dict(bound)
    for q, s in sysm.items():
        stated[q] = math.hypot(bound[q], s)
    for q, s in periodic_spread(problem, lay, state, *periodic).items():
        spread[q] = math.hypot(bound[q], s)
    return {
        "bound": bound,
        "spread": spread,
        "systematic": dict(sysm),
        "stated": stated,
        "held": sorted(held),
    }


def predict(setup: Setup, settings=None) -> Prediction:
    """The bound of the fit at the planned setup (module docstring)."""
    from linecal import linefit

    settings = settings or linefit.FitSettings()
    rows, items, fx = [], [], math.nan
    for d in setup.distances_mm:
        obs, meta, sim = planned_sweep(setup, d, setup.seed_index)
        truth = sweeps.truth_geometry(sim)
        fx = truth["fx"]
        periodic = (
            float(setup.value("turntable", "periodic_amplitude_deg") or 0.0),
            float(setup.value("turntable", "periodic_period_deg") or 0.0),
        )
        row = session_bound(obs, meta, truth, setup.edge_noise_px, settings, periodic)
        rows.append({"distance_mm": d} | row)
        items.append((obs, meta, truth))
    mount = None
    if len(items) > 1:
        b = linefit.cramer_rao_bound_mount(items, setup.edge_noise_px, FREE, settings)
        mount = {q: float(b[q]) for q in QUANTITIES}
    return Prediction(setup, fx, tuple(rows), mount)


def linear_error(setup: Setup, seed: int, settings=None) -> dict:
    """{fx, u0: px} error of the fit of simulated session (or mount) `seed` of the planned
    rig, with its edge noise, to first order: one Gauss-Newton step from the truth (the
    model of `predict`: what it holds, its psi_s, for a mount the joint model of
    `linefit.cramer_rao_bound_mount`). Cheap beside the fit (one step, no search) and, on
    the planned rigs, within a few % of the fit's own error seed by seed
    (benchmarks/plan_spread.py): its spread over many seeds tests `predict` apart from
    the draw of the seeds the fits use."""
    from linecal import linefit
    from linecal.linefit.fit import gauss_newton_globals
    from linecal.linefit.mount import linear_error_mount

    settings = settings or linefit.FitSettings()
    noise = setup.edge_noise_px
    items = []
    for d in setup.distances_mm:
        obs, meta, sim = planned_sweep(setup, d, seed, noise_px=noise)
        items.append((obs, meta, sweeps.truth_geometry(sim)))
    if len(items) > 1:
        err = linear_error_mount(items, noise, FREE, settings)
        return {q: err[q] for q in ("fx", "u0")}
    problem, lay, state, _ = truth_model(*items[0], noise, settings)
    g = gauss_newton_globals(problem, lay, state) - state.g
    return {q: float(g[problem.global_index[q]]) for q in ("fx", "u0")}


@dataclass(frozen=True)
class Change:
    """One planned change and its prediction."""

    label: str
    setup: Setup = field(repr=False)
    prediction: Prediction | None = None


def _with(setup: Setup, **kw) -> Setup:
    """`setup` with catalog-entry changes: stride_steps, stripes, accuracy_deg, layout_known,
    distances_mm, edge_noise_px."""
    sim = copy.deepcopy(setup.simulation)
    entry = sim["catalog"][setup.lens_key]
    if "stride_steps" in kw:
        entry["sweep_stride_steps"] = kw["stride_steps"]
    if "stripes" in kw:
        entry.setdefault("board", {})["stripes"] = kw["stripes"]
    if "layout_known" in kw:
        entry.setdefault("board", {})["same_layout"] = kw["layout_known"]
    if "accuracy_deg" in kw:
        entry.setdefault("turntable", {})["accuracy_deg"] = kw["accuracy_deg"]
    return replace(
        setup,
        simulation=sim,
        distances_mm=tuple(kw.get("distances_mm", setup.distances_mm)),
        edge_noise_px=kw.get("edge_noise_px", setup.edge_noise_px),
    )


def candidate_changes(setup: Setup) -> list[Change]:
    """The changes `rank_changes` weighs, each alone (CHANGES)."""
    return [Change(label, s) for label, s in (f(setup) for f in CHANGES) if s is not None]


def _halve_stride(s: Setup):
    stride = int(s.entry.get("sweep_stride_steps", 4))
    if stride <= 1:
        return None, None
    return f"stride {stride // 2} steps (half)", _with(s, stride_steps=stride // 2)


CHANGES: tuple[Callable[[Setup], tuple], ...] = (
    _halve_stride,
    lambda s: (
        f"{2 * int(s.value('board', 'stripes'))} stripes (twice)",
        _with(s, stripes=2 * int(s.value("board", "stripes"))),
    ),
    lambda s: (
        (
            f"a second board distance at {2 * s.distances_mm[0]:g} mm (a mount)",
            _with(s, distances_mm=(s.distances_mm[0], 2 * s.distances_mm[0]), layout_known=True),
        )
        if len(s.distances_mm) == 1
        else (None, None)
    ),
    lambda s: (
        ("the board's layout printed alike and stated", _with(s, layout_known=True))
        if len(s.distances_mm) > 1 and not s.value("board", "same_layout")
        else (None, None)
    ),
    lambda s: (
        f"turntable accuracy {float(s.value('turntable', 'accuracy_deg')) / 2:g} deg (twice "
        "as good)",
        _with(s, accuracy_deg=float(s.value("turntable", "accuracy_deg")) / 2),
    ),
    lambda s: (
        f"edge noise {s.edge_noise_px / 2:g} px (sharper focus, more light)",
        _with(s, edge_noise_px=s.edge_noise_px / 2),
    ),
)


def rank_changes(setup: Setup, settings=None) -> list[Change]:
    """Each candidate change predicted, best (smallest answer fx sigma) first."""
    out = [replace(c, prediction=predict(c.setup, settings)) for c in candidate_changes(setup)]
    return sorted(out, key=lambda c: c.prediction.answer["fx"])
