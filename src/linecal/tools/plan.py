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
- plus, for fx and u0, the allowance for a smooth systematic turntable error of
  accuracy_deg that the fit adds to its stated sigma (`linefit.fit.systematic_pan_sigma`
  at the truth): `stated`, the sigma calibration.yaml will state;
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
    sessions: tuple[dict, ...]  # {distance_mm, bound: {q: s}, systematic: {fx, u0}, stated}
    mount: dict | None  # {q: 1-sigma} of the joint fit

    @property
    def answer(self) -> dict:
        """The 1-sigma of the answer of record: the mount's where there is one, else the
        first session's stated."""
        return self.mount if self.mount is not None else self.sessions[0]["stated"]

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
    """(obs, meta, sim) of the planned rig at one distance (session `index`'s draws)."""
    from linecal import simulate

    spec, seeds = simulate.session_spec(setup.simulation, setup.lens_key, index)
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


def session_bound(obs, meta, truth, noise_px: float, settings) -> dict:
    """{bound: {q: s}, systematic: {fx, u0}, stated: {q: s}} of one session at the truth."""
    from linecal.linefit import bound as bound_mod
    from linecal.linefit import layout, normal_equations, observable_psi
    from linecal.linefit.fit import held_globals, systematic_pan_sigma
    from linecal.linefit.noise import active_observations
    from linecal.linefit.problem import Problem

    problem = Problem.from_session(obs, meta, settings)
    state = bound_mod.truth_state(problem, truth, noise_px)
    active, _ = active_observations(
        problem, np.zeros(problem.n_obs, dtype=bool), settings.min_edge_observations
    )
    # the globals the fit would hold (its observability check, at the truth)
    held = held_globals(problem, state, active, settings, float(truth["fx"]))
    g_free = np.isin(problem.names, [n for n in FREE if n not in held])
    psi = observable_psi(problem, g_free, active, state, settings.psi_free_offset_sigmas)
    lay = layout(problem, g_free, psi, problem.has_pan_errors, active)
    cov = normal_equations(problem, lay, state).covariance().aa[: lay.col_psi, : lay.col_psi]
    names = list(lay.free_names)
    bound = {q: float(math.sqrt(cov[names.index(q), names.index(q)])) for q in QUANTITIES}
    sysm = systematic_pan_sigma(problem, lay, state, settings.systematic_pan_shapes)
    stated = dict(bound)
    for q, s in sysm.items():
        stated[q] = math.hypot(bound[q], s)
    return {"bound": bound, "systematic": dict(sysm), "stated": stated, "held": sorted(held)}


def predict(setup: Setup, settings=None) -> Prediction:
    """The bound of the fit at the planned setup (module docstring)."""
    from linecal import linefit

    settings = settings or linefit.FitSettings()
    rows, items, fx = [], [], math.nan
    for d in setup.distances_mm:
        obs, meta, sim = planned_sweep(setup, d, setup.seed_index)
        truth = sweeps.truth_geometry(sim)
        fx = truth["fx"]
        rows.append(
            {"distance_mm": d} | session_bound(obs, meta, truth, setup.edge_noise_px, settings)
        )
        items.append((obs, meta, truth))
    mount = None
    if len(items) > 1:
        b = linefit.cramer_rao_bound_mount(items, setup.edge_noise_px, FREE, settings)
        mount = {q: float(b[q]) for q in QUANTITIES}
    return Prediction(setup, fx, tuple(rows), mount)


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
