"""The two solvers: Levenberg-Marquardt on the exact normal equations (every stage), and
scipy's trf (kept for comparison: its inexact lsmr steps need tens of evaluations).

    solved = levenberg_marquardt(problem, lay, state, max_iterations)
    solved.state, solved.converged, solved.message, solved.normal

Both move only the unknowns the layout frees; the weights (sigma_u_px,
psi_prior) come with the state and stay as they are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .layout import Layout, pack, unpack
from .normal import NormalEquations, normal_equations
from .problem import FitState, Problem
from .residuals import jacobian, residuals


@dataclass(frozen=True, eq=False)
class Solved:
    """A solver's result: the state it reached, whether it converged, and how; `normal`,
    the normal equations at the last linearisation point (within the convergence
    tolerance of `state`; None from trf)."""

    state: FitState
    converged: bool
    message: str
    normal: NormalEquations | None = None


def trf(problem: Problem, lay: Layout, state: FitState, max_nfev: int) -> Solved:
    """scipy's least_squares (trf, lsmr steps, x_scale jac) from `state`."""
    from scipy.optimize import least_squares  # slow to import: only where trf runs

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


CREEP_TOLERANCE = 0.125  # chi^2 / 2: a step of Mahalanobis length 0.5 (`levenberg_marquardt`)


def levenberg_marquardt(
    problem: Problem, lay: Layout, state: FitState, max_iterations: int, tol_cost: float = 1e-4
) -> Solved:
    """Gauss-Newton on the exact normal equations, with a line search along its step
    (backtracking, or beyond the full step where the cost keeps falling), damped
    (Levenberg-Marquardt) only where no step length lowers the cost; after a step
    that had to be shortened, with geodesic acceleration (Transtrum & Sethna 2012:
    the step bent along the valley by the residuals' second derivative along it), or
    the plain step where no length of the bent one lowers the cost (`_bent_step`).

    Undamped first: over a narrow field the weak directions (fx with c_z, u0 with
    c_x) have eigenvalues many orders below the diagonal, and any Marquardt
    damping lam diag(H) stalls the steps along them. Converged when a step lowers
    the cost (chi^2 / 2) by less than tol_cost, or the next would: no combination of
    the parameters then moves by more than ~0.015 sigma. The line search beyond the
    full step is skipped where the linear model predicted the decrease to 10 %."""
    x = pack(lay, state)

    def cost_at(xt):
        rt = residuals(problem, lay, unpack(lay, xt, state))
        return 0.5 * rt @ rt

    cost = cost_at(x)
    lam, bent, normal = 0.0, False, None
    for it in range(max_iterations):
        normal = normal_equations(problem, lay, unpack(lay, x, state))
        while True:
            dx, predicted = _step(normal, lam)
            if lam == 0.0 and dx is not None and 0 <= predicted < tol_cost:
                message = f"converged in {it} iterations"  # the step would change nothing
                return Solved(unpack(lay, x, state), True, message, normal)
            if dx is not None and bent and lam == 0.0:
                dx, alpha, cost_new = _bent_step(problem, lay, state, normal, x, dx, cost_at, cost)
            else:
                alpha, cost_new = _search(cost_at, x, dx, cost, lam == 0.0)
            if cost_new <= cost:
                break
            lam = max(10 * lam, 1e-6)
            if lam > 1e8 or (dx is not None and predicted < 1e-12):
                message = f"converged (no lower cost; {it} iterations)"
                return Solved(unpack(lay, x, state), True, message, normal)
        bent = alpha < 1.0 or lam > 0.0
        accurate = abs((cost - cost_new) / max(predicted, 1e-300) - 1) < 0.1
        if lam == 0.0 and alpha == 1.0 and cost - cost_new > tol_cost and not accurate:
            alpha, cost_new = _extrapolate(cost_at, x, dx, cost, cost_new)
        predicted *= alpha
        x, decrease, cost = x + alpha * dx, cost - cost_new, cost_new
        lam = lam / 10 if lam > 1e-6 else 0.0
        if decrease < tol_cost and predicted < 10 * tol_cost:
            message = f"converged in {it + 1} iterations"
            return Solved(unpack(lay, x, state), True, message, normal)
    # out of iterations, creeping along a flat, curved valley (fx with the offset over a
    # narrow field): where the full Gauss-Newton step from here would lower chi^2 / 2 by
    # less than CREEP_TOLERANCE, the minimum of the local quadratic is within 0.5 sigma
    # (its Mahalanobis distance d has d^2 / 2 = the decrease): statistically reached
    normal = normal_equations(problem, lay, unpack(lay, x, state))
    dx, predicted = _step(normal, 0.0)
    if dx is not None and 0 <= predicted < CREEP_TOLERANCE:
        message = (
            f"converged to within 0.5 sigma after {max_iterations} iterations (the last "
            f"Gauss-Newton step would lower chi^2 / 2 by {predicted:.3g})"
        )
        return Solved(unpack(lay, x, state), True, message, normal)
    message = f"not converged after {max_iterations} iterations"
    return Solved(unpack(lay, x, state), False, message, normal)


def _bent_step(problem, lay, state, normal, x, dx, cost_at, cost: float):
    """(step, alpha, cost) after a shortened step: the accelerated step (`_accelerated`)
    searched; where no length of it lowers the cost, the plain Gauss-Newton step searched
    instead. Without that fallback a bend that keeps failing (the second derivative
    along the step a poor guide, e.g. a systematic pan error of a few accuracy_deg)
    makes every iteration damp, lam 1e-6 diag(H), which stalls along the weak
    directions: "not converged after 30 iterations" at 0.003 of a step each."""
    bent = _accelerated(problem, lay, state, normal, x, dx)
    alpha, cost_new = _search(cost_at, x, bent, cost, True)
    if cost_new <= cost or bent is dx:
        return bent, alpha, cost_new
    alpha, cost_new = _search(cost_at, x, dx, cost, True)
    return dx, alpha, cost_new


def _accelerated(problem, lay, state, normal, x, v, h: float = 0.1, ratio: float = 0.75):
    """v + a / 2, a = -(J^T J)^-1 J^T r_vv with r_vv the second derivative of the data
    residuals along v (central differences at h v); v where |a| > 2 ratio |v| (in the
    metric of the diagonal of J^T J): the second-order term is not small there."""
    n = lay.active.size
    r_plus = residuals(problem, lay, unpack(lay, x + h * v, state))[:n]
    r_minus = residuals(problem, lay, unpack(lay, x - h * v, state))[:n]
    r_vv = (r_plus - 2 * normal.r + r_minus) / h**2
    parts = normal.jt(r_vv)
    a = -normal.factor(0.0).solve(*parts, *([] if normal.has_pan_errors else [None]))
    diag = normal.diagonal()
    if math.sqrt(diag @ (a * a)) > 2 * ratio * math.sqrt(diag @ (v * v)):
        return v
    return v + 0.5 * a


def _step(normal, lam: float):
    """The damped step and its predicted decrease; (None, 0) where the normal matrix
    is singular at this damping."""
    try:
        return normal.step(lam)
    except np.linalg.LinAlgError:
        return None, 0.0


BACKTRACK = (0.5, 0.25, 0.125, 1 / 16, 1 / 32, 1 / 64)  # step lengths `_search` tries


def _search(cost_at, x, dx, cost: float, backtrack: bool):
    """(alpha, cost) of the full step, or, for an undamped step that raises the cost,
    of the first of alpha = 1/2, 1/4, .. 1/64 (BACKTRACK) that lowers it: over a curved
    valley the Gauss-Newton direction is right and its length is not (damping would
    turn it toward the gradient and crawl: lam 1e-6 diag(H) gave steps a tenth of the
    Gauss-Newton one where only 1/16 of it lowered the cost, and the fit ran out of
    iterations)."""
    if dx is None:
        return 1.0, math.inf
    cost_new = cost_at(x + dx)
    if cost_new <= cost or not backtrack:
        return 1.0, cost_new
    for alpha in BACKTRACK:
        cost_a = cost_at(x + alpha * dx)
        if cost_a <= cost:
            return alpha, cost_a
    return 1.0, cost_new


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
