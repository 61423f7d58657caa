"""The two solvers: scipy's trf (stage A) and Levenberg-Marquardt on the exact normal
equations (stage B).

    solved = levenberg_marquardt(problem, lay, state, max_iterations)
    solved.state, solved.converged, solved.message

Both move only the unknowns the layout frees; the weights (sigma_u_px,
psi_prior) come with the state and stay as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .layout import Layout, pack, unpack
from .normal import normal_equations
from .problem import FitState, Problem
from .residuals import jacobian, residuals


@dataclass(frozen=True, eq=False)
class Solved:
    """A solver's result: the state it reached, whether it converged, and how."""

    state: FitState
    converged: bool
    message: str


def trf(problem: Problem, lay: Layout, state: FitState, max_nfev: int) -> Solved:
    """scipy's least_squares (trf, lsmr steps, x_scale jac) from `state`."""
    res = least_squares(
        lambda x: residuals(problem, lay, unpack(lay, x, state)),
        pack(lay, state),
        jac=lambda x: jacobian(problem, lay, unpack(lay, x, state)),
        method="trf",
        x_scale="jac",
        tr_solver="lsmr",
        ftol=1e-10,
        xtol=1e-10,
        gtol=1e-10,
        max_nfev=max_nfev,
    )
    return Solved(unpack(lay, res.x, state), res.status > 0, res.message)


def levenberg_marquardt(
    problem: Problem, lay: Layout, state: FitState, max_iterations: int, tol_cost: float = 1e-4
) -> Solved:
    """Gauss-Newton on the exact normal equations, damped (Levenberg-Marquardt) only
    after a step that does not lower the cost, with a line search along undamped steps.

    Undamped first: over a narrow field the weak directions (fx with c_z, u0 with
    c_x) have eigenvalues many orders below the diagonal, and any Marquardt
    damping lam diag(H) stalls the steps along them. Converged when a step lowers
    the cost (chi^2 / 2) by less than tol_cost: no combination of the parameters
    then moves by more than ~0.015 sigma."""
    x = pack(lay, state)

    def cost_at(xt):
        rt = residuals(problem, lay, unpack(lay, xt, state))
        return 0.5 * rt @ rt

    cost = cost_at(x)
    lam = 0.0
    for it in range(max_iterations):
        normal = normal_equations(problem, lay, unpack(lay, x, state))
        while True:
            dx, predicted = _step(normal, lam)
            cost_new = cost_at(x + dx) if dx is not None else math.inf
            if cost_new <= cost:
                break
            lam = max(10 * lam, 1e-6)
            if lam > 1e8 or (dx is not None and predicted < 1e-12):
                message = f"converged (no lower cost; {it} iterations)"
                return Solved(unpack(lay, x, state), True, message)
        alpha = 1.0
        if lam == 0.0 and cost - cost_new > tol_cost:
            alpha, cost_new = _extrapolate(cost_at, x, dx, cost, cost_new)
        x, decrease, cost = x + alpha * dx, cost - cost_new, cost_new
        lam = lam / 10 if lam > 1e-6 else 0.0
        if decrease < tol_cost and predicted < 10 * tol_cost:
            return Solved(unpack(lay, x, state), True, f"converged in {it + 1} iterations")
    return Solved(unpack(lay, x, state), False, f"not converged after {max_iterations} iterations")


def _step(normal, lam: float):
    """The damped step and its predicted decrease; (None, 0) where the normal matrix
    is singular at this damping."""
    try:
        return normal.step(lam)
    except np.linalg.LinAlgError:
        return None, 0.0


def _extrapolate(cost_at, x, dx, cost: float, cost_new: float):
    """(alpha, cost) along dx beyond the full step where the cost keeps falling: a
    parabola through alpha = 0, 1, 2 (a weak, curved direction makes plain
    Gauss-Newton converge linearly)."""
    c2 = cost_at(x + 2 * dx)
    if c2 >= cost_new:
        return 1.0, cost_new
    a = 0.5 * (c2 - 2 * cost_new + cost)
    b = cost_new - cost - a
    alpha_q = min(-b / (2 * a), 8.0) if a > 0 else 8.0
    cq = cost_at(x + alpha_q * dx)
    return (alpha_q, cq) if cq < c2 else (2.0, c2)
