"""The generalised line-projection fit: every observation, through mrcal's projection.

    fit = fit_session(obs, meta, FitSettings())     # from the tracked edges alone
    fit.fx_px, fit.sigmas["fx"], fit.to_dict()      # plain types for YAML
    fit.cross_validation.ok                         # odd against even stripes (crossval)
    model = cameramodel(fit, pixels)                # mrcal.cameramodel, imagersize (pixels, 1)
    crb = cramer_rao_bound(obs, meta, truth, edge_noise_px)   # the bound at the truth
    mount = fit_mount([(obs1, meta1), (obs2, meta2)])        # one mount, two distances

`obs` holds the columns of observations.vnl (row stripe edge pan_deg u_px ...):
one row per tracked edge per capture; `(stripe, edge)` is one physical edge.

Model (the pan plane; signs as `linecal.simulate`). Stripe s is the board line
{p: n_s . p = D}, n_s = (sin psi_s, cos psi_s), D = board.distance_mm (fixed:
it sets the scale). Its edge e is parametrised by its bearing beta_e (angle
from +z toward +x): p = rho_e (sin beta_e, cos beta_e), rho_e = D / cos(beta_e
- psi_s), so X_se = D tan(beta_e - psi_s). Bearings rather than X decouple psi
from the edges: with the projection centre on the pan axis psi has no effect
at all. At physical pan phi the head sees (x_h, z_h) = rho (sin(beta - phi),
cos(beta - phi)); the projection centre sits at c = (c_x, c_z) in the head
frame, p_cam = (x_h - c_x, 0, z_h - c_z), u = mrcal.project(p_cam, lensmodel,
intrinsics)[0]. Angles are per stripe, from its median pan reading r_s (a
constant pan offset per stripe is exactly a rotation of its board: psi_s):

    phi = (reading - r_s) + sum_j [a_j sin(2 pi reading / P_j) + b_j cos(...)] + delta_k

delta_k, the random pan error of capture k, is estimated with the prior
sigma turntable.accuracy_deg: the same as marginalising that error, which is
common to every edge of a capture (correlated noise, not iid).

Lens models: LENSMODEL_OPENCV4 (free fx = fy, cx = u0, k1, k2; cy = 0,
p1 = p2 = 0) or LENSMODEL_OPENCV8 (free k1..k6, tangential 0).

Procedure (fit.py; nothing from the paper's solve or the crossings is needed):
1. the start (start.py): fx and u0 from the rate at which the tracked edges
   cross the line (|du/dpan| = fx (1 + x^2) x_d'(x), smallest at u0), or a
   given `initial`; bearings by back-projection (closed form);
2. stage A: fx, u0, k1, k2 and the bearings with c = 0 and iid noise, by
   Gauss-Newton on every n-th capture; every bearing then by robust
   back-projection; gross outliers (4 k sigma) out;
3. observability: the normal matrix of the candidate globals (each at 0),
   marginal over the bearings and pan errors and scaled by plausible ranges;
   a direction the data fix worse than its range is held at 0, the most
   dispensable parameter first (k6, k5, k4, c_x, turntable terms, k3, c_z,
   k2), and reported with the sensitivity of fx and u0 to it;
4. stage B0: the full model with psi held; psi_s is freed where the offset
   differs from 0 by more than 3 sigma (psi acts only through c: near c = 0
   the cost is a saddle in (c, psi) and a free psi soaks up noise);
5. the global search (search.py) where psi is free and the common board yaw
   is fixed worse than 0.5 deg: a profile of chi^2 over the yaw, the offset
   fitted at each point (given the yaw the model is nearly linear in c);
   stage B polishes its minima and the lowest is kept;
6. stage B: the full model by Gauss-Newton / Levenberg-Marquardt on the exact
   normal equations (normal.py: an arrow by stripe, the per-capture pan
   errors and then the bearings eliminated by Schur complements), with a
   line search and geodesic acceleration in curved valleys. Outliers (k
   sigma, MAD, against each edge's median residual) are re-decided from all
   observations each round;
7. the split-half cross-validation (crossval.py): the odd and the even
   stripes fitted apart, their projections across the line compared
   against the combined sigma; flagged beyond 3 sigma anywhere.
Covariance: the inverse normal matrix at the solution, with sigma_u from the
residuals (chi^2 over the degrees of freedom the data use, the priors' share
taken out).

Unobservable by construction: a turntable scale error (degenerate with fx: fx
is in units of the turntable's angle scale); without board.distance_mm the
offset c (only c / D enters: c is held at 0 and its sensitivity reported).

The fit as values (each immutable; every function takes them explicitly):

    problem = Problem.from_session(obs, meta, settings)   # observations, indices, priors
    state = initial_state(problem, meta, initial)         # FitState: g, psi, beta, delta,
                                                          #   sigma_u_px, psi_prior
    lay = layout(problem, g_free, psi_free, pan_errors, active_mask)   # Layout: what is free
    r, J = residuals(problem, lay, state), jacobian(problem, lay, state)
    normal = normal_equations(problem, lay, state)        # normal.step(lam), .covariance()
    state = levenberg_marquardt(problem, lay, state, max_iterations).state

Modules: settings (FitSettings, the pan-noise and smooth-error decisions), problem (Problem,
FitState, the projection), layout (Layout, pack/unpack), residuals (residuals
and Jacobian), normal (normal equations, arrow solvers, covariance), solvers
(Levenberg-Marquardt, trf), noise (used observations, outliers, sigma_u),
observability (held globals, free psi_s, information, sensitivities), start
(FitStart from the tracks), search (YawSearch), fit (the stages,
fit_observations), crossval (CrossValidation, fit_session), bound (cramer_rao_bound),
result (LineFit, reports, cameramodel), mount (fit_mount, cramer_rao_bound_mount,
MountFit: the joint fit of a mount's sessions), board (board.layout_mm: matching
and its rows).

A joint fit of several sessions of one mount (`mount`: fit_mount,
cramer_rao_bound_mount) fits the same way: one set of shared globals (the
intrinsics and the offset c), and per session its own stripes (psi_s,
bearings, pan errors) and turntable terms: one more level of the same arrow.
Where a session states board.layout_mm (`board`), the printed segment lengths
tie each stripe's bearings to one shift and fix the session's distance (a
distance-scale column per session); the session fit does not use them.
"""

from .bound import cramer_rao_bound, truth_state
from .crossval import CrossValidation, fit_session, projection_diff, split_half_cross_validation
from .fit import (
    fit_observations,
    initial_bearings,
    initial_globals,
    initial_state,
)
from .layout import Layout, layout, pack, unpack
from .mount import MountFit, cramer_rao_bound_mount, fit_mount
from .normal import NormalEquations, normal_equations
from .observability import observable_psi
from .problem import FitState, Problem, intrinsics, project
from .residuals import jacobian, jacobian_columns, residuals
from .result import LineFit, cameramodel
from .search import YawSearch, yaw_search
from .settings import LENSMODELS, FitSettings, estimates_shapes, for_session, pan_error_sigma_rad
from .solvers import Solved, levenberg_marquardt, trf
from .start import FitStart, fit_start, track_start

__all__ = [
    "LENSMODELS",
    "CrossValidation",
    "FitSettings",
    "FitStart",
    "FitState",
    "Layout",
    "LineFit",
    "MountFit",
    "NormalEquations",
    "Problem",
    "Solved",
    "YawSearch",
    "cameramodel",
    "cramer_rao_bound",
    "cramer_rao_bound_mount",
    "estimates_shapes",
    "fit_mount",
    "fit_observations",
    "fit_session",
    "fit_start",
    "for_session",
    "initial_bearings",
    "initial_globals",
    "initial_state",
    "intrinsics",
    "jacobian",
    "jacobian_columns",
    "layout",
    "levenberg_marquardt",
    "normal_equations",
    "observable_psi",
    "pack",
    "pan_error_sigma_rad",
    "project",
    "projection_diff",
    "residuals",
    "split_half_cross_validation",
    "track_start",
    "trf",
    "truth_state",
    "unpack",
    "yaw_search",
]
