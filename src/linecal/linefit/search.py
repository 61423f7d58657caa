"""The global search where the field is narrow: a grid over the board yaw, the offset
fitted at each point.

    if needs_search(problem, state, g_free, psi_free, active, settings):
        search, state = yaw_search(problem, state, g_free, active, settings)
    search.to_dict()   # the profile, its distinct minima and their chi^2 differences

Why over the yaw alone. The board's edges enter through their parallax, about
c / rho_e with rho_e = D / cos(beta_e - psi_s): with the board yaw psi held the
model is nearly linear in the offset c = (c_z, c_x) (c / D is ~0.3 %), so the
offset has one minimum per yaw and a grid over c would find it again and
again; the products c psi are what make the cost non-convex (two branches of
the hyperbola c_z (psi - psi_0) = const, one of them with fx off by ~2 c_z fx /
D). So every grid point holds every psi_s at its prior centre plus a common
yaw offset (the board is one object: `FitState.yaw`) and fits everything else
with pan errors as modelled, on every n-th capture (search_max_observations); the lowest chi^2
starts stage B, which frees psi_s again. The profile's local minima are the
distinct minima the search found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .layout import layout
from .normal import normal_equations
from .problem import FitState, Problem
from .residuals import residuals
from .settings import FitSettings
from .solvers import levenberg_marquardt


@dataclass(frozen=True)
class Minimum:
    """A minimum polished by stage B on all observations: its grid start (deg), chi^2
    above the chosen one (a common layout and sigma_u; `polished`) and where it ended."""

    psi0_deg: float
    delta_chi2: float
    fx_px: float
    u0_px: float
    c_z_mm: float
    c_x_mm: float

    def to_dict(self) -> dict:
        return {k: float(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True, eq=False)
class YawSearch:
    """The profile over the common board yaw: per grid point the yaw offset from the
    start (deg), chi^2 on the search's observations (with the yaw prior) and the
    fitted fx, u0 (px), c_z, c_x (mm); the grid indices of its local minima, lowest
    first; the yaw's sigma that made the search run; the minima stage B polished
    (`polished`, lowest first: the answer is the first)."""

    psi0_deg: np.ndarray
    chi2: np.ndarray
    fx_px: np.ndarray
    u0_px: np.ndarray
    c_z_mm: np.ndarray
    c_x_mm: np.ndarray
    minima: tuple[int, ...]
    n_observations: int
    yaw_sigma_deg: float
    polished: tuple[Minimum, ...] = ()

    @property
    def best(self) -> int:
        return self.minima[0]

    def to_dict(self) -> dict:
        best = self.chi2[self.best]
        return {
            "yaw_sigma_deg": float(self.yaw_sigma_deg),
            "n_observations": int(self.n_observations),
            "psi0_deg": [float(v) for v in self.psi0_deg],
            "chi2": [float(v) for v in self.chi2],
            "n_minima": len(self.minima),
            "chosen_psi0_deg": float(self.psi0_deg[self.best]),
            "minima": [
                {
                    "psi0_deg": float(self.psi0_deg[i]),
                    "delta_chi2": float(self.chi2[i] - best),
                    "fx_px": float(self.fx_px[i]),
                    "u0_px": float(self.u0_px[i]),
                    "c_z_mm": float(self.c_z_mm[i]),
                    "c_x_mm": float(self.c_x_mm[i]),
                }
                for i in self.minima
            ],
            "polished": [m.to_dict() for m in self.polished],
        }


def yaw_sigma_deg(problem: Problem, state: FitState, g_free, active) -> float:
    """1-sigma (deg) of the board's common yaw, every psi_s free."""
    lay = layout(problem, g_free, True, problem.has_pan_errors, active)
    var = normal_equations(problem, lay, state).covariance().aa[lay.col_psi, lay.col_psi]
    return math.degrees(math.sqrt(max(float(var), 0.0)))


def needs_search(problem: Problem, state, g_free, psi_free, active, settings: FitSettings):
    """Run the search? always / never as the settings say; auto: where psi_s is free
    and the data fix the common yaw worse than search_yaw_sigma_deg."""
    if settings.global_search == "never" or not np.any(psi_free):
        return False
    if settings.global_search == "always":
        return True
    return yaw_sigma_deg(problem, state, g_free, active) > settings.search_yaw_sigma_deg


def subsample(problem: Problem, active: np.ndarray, max_observations: int) -> np.ndarray:
    """The used observations of every n-th capture, n the smallest keeping at most
    max_observations (a capture's edges stay together: their pan error is common)."""
    n = max(1, math.ceil(int(active.sum()) / max_observations))
    return active & (problem.obs_capture % n == 0)


def local_minima(chi2: np.ndarray) -> tuple[int, ...]:
    """Indices of the local minima of a profile (ends included), lowest first."""
    idx = [
        i
        for i in range(chi2.size)
        if (i == 0 or chi2[i] < chi2[i - 1]) and (i == chi2.size - 1 or chi2[i] <= chi2[i + 1])
    ]
    return tuple(sorted(idx, key=lambda i: chi2[i]))


def yaw_search(problem: Problem, state: FitState, g_free, active, settings: FitSettings):
    """The profile of chi^2 over the common yaw (psi_s held at psi_prior + offset, the
    free globals fitted); returns (YawSearch, starts): the states of its local minima
    within search_polish_chi2 of the lowest (at most search_polish_max, lowest first),
    for stage B to polish on every observation."""
    sigma = yaw_sigma_deg(problem, state, g_free, active)
    used = subsample(problem, active, settings.search_max_observations)
    lay = layout(problem, g_free, False, problem.has_pan_errors, used)
    half = settings.search_yaw_range_deg
    grid = np.linspace(-half, half, settings.search_yaw_points)
    gi = problem.global_index
    rows, states = [], []
    for offset in grid:
        yaw = math.radians(offset)
        start = replace(state, psi=state.psi_prior + yaw, yaw=yaw)
        end = levenberg_marquardt(problem, lay, start, settings.max_iterations).state
        r = residuals(problem, lay, end)
        prior = (yaw / problem.sigma_yaw_rad) ** 2
        rows.append([r @ r + prior, *(end.g[gi[n]] for n in ("fx", "u0", "c_z", "c_x"))])
        states.append(end)
    chi2, fx, u0, c_z, c_x = np.array(rows).T
    minima = local_minima(chi2)
    search = YawSearch(grid, chi2, fx, u0, c_z, c_x, minima, int(used.sum()), sigma)
    near = [i for i in minima if chi2[i] - chi2[minima[0]] <= settings.search_polish_chi2]
    # the bearings and pan errors of captures the search left out stay at the start's
    starts = [
        replace(state, g=states[i].g, psi=states[i].psi, beta=states[i].beta, yaw=states[i].yaw)
        for i in near[: settings.search_polish_max]
    ]
    return search, starts


def polished(problem: Problem, search: YawSearch, ends, starts_deg) -> tuple[int, YawSearch]:
    """The lowest of stage B's ends that converged, the lowest of all where none did
    (chi^2 on the first end's layout and sigma_u: the same residuals for all), and the
    search with the polished minima recorded, the chosen first. An end that did not
    converge is no minimum: on a flat valley of the common yaw a start at the grid's
    edge can run on along it, its chi^2 below a converged end's only because it has not
    stopped (its delta_chi2 then negative)."""
    lay, sigma_u = ends[0].layout, ends[0].state.sigma_u_px
    chi2 = []
    for end in ends:
        r = residuals(problem, lay, replace(end.state, sigma_u_px=sigma_u))
        chi2.append(float(r @ r))
    # converged ends first, each group by chi^2: where all or none converged, by chi^2
    order = np.lexsort((chi2, [not end.converged for end in ends]))
    gi = problem.global_index
    minima = tuple(
        Minimum(
            starts_deg[i],
            chi2[i] - chi2[order[0]],
            *(float(ends[i].state.g[gi[n]]) for n in ("fx", "u0", "c_z", "c_x")),
        )
        for i in order
    )
    return int(order[0]), replace(search, polished=minima)
