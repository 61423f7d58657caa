"""Compiled loops of the fit (numba): the board points in the camera frame before
mrcal projects them, and the chain rule from mrcal's gradients to the Jacobian
columns after. One pass over the observations each, instead of a dozen numpy
temporaries of their length; the same operations in the same order, so the same
doubles (no fastmath: no contraction, no reassociation). `cache=True`: compiled once
per machine, loaded by later processes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Jacobian column kinds of `jacobian_columns` (one per free global)
FX, U0, DISTORTION, C_X, C_Z, TURNTABLE = range(6)


@njit(cache=True, nogil=True)
def camera_points(edge, capture, pan_rad, phi_extra, delta, beta, rho_edge, c_x, c_z, out):
    """p_cam (out (n, 3), mm) of each observation and its chain-rule pieces: rho, sin and
    cos of gamma = beta_e - phi, x_h = rho sin, z_h = rho cos (each (n,), returned).

    phi = pan_rad + delta[capture] (+ phi_extra: the turntable's periodic terms; empty:
    none); rho_edge (per edge) = D / cos(beta_e - psi_s); p = (x_h - c_x, 0, z_h - c_z).
    """
    n = edge.size
    rho = np.empty(n)
    sg = np.empty(n)
    cg = np.empty(n)
    xh = np.empty(n)
    zh = np.empty(n)
    extra = phi_extra.size > 0
    for i in range(n):
        phi = pan_rad[i] + delta[capture[i]]
        if extra:
            phi = phi + phi_extra[i]
        gam = beta[edge[i]] - phi
        r = rho_edge[edge[i]]
        s = math.sin(gam)
        c = math.cos(gam)
        x = r * s
        z = r * c
        rho[i], sg[i], cg[i], xh[i], zh[i] = r, s, c, x, z
        out[i, 0] = x - c_x
        out[i, 1] = 0.0
        out[i, 2] = z - c_z
    return rho, sg, cg, xh, zh


@njit(cache=True, nogil=True)
def jacobian_columns(
    u_fit, u_px, dudp, dudi, rho, tan_edge, edge, sg, cg, xh, zh, basis, kind, arg, w, V
):
    """The weighted residuals (returned) and the Jacobian columns V (n, n_free + 3): per
    free global j by kind[j] (FX: du/dfx + du/dfy, U0, DISTORTION: du/di[arg[j]], C_X,
    C_Z, TURNTABLE: du/dphi x basis[:, arg[j]]), then d/dpsi, d/dbeta, d/ddelta; each
    times w = 1 / sigma_u. The operations of linecal.linefit.residuals' numpy form."""
    n = u_fit.size
    ng = kind.size
    r = np.empty(n)
    for i in range(n):
        dudx = dudp[i, 0] * w
        dudz = dudp[i, 2] * w
        dudphi = dudz * xh[i] - dudx * zh[i]
        V[i, ng + 2] = dudphi
        for j in range(ng):
            k = kind[j]
            if k == FX:
                V[i, j] = (dudi[i, 0] + dudi[i, 1]) * w
            elif k == U0:
                V[i, j] = dudi[i, 2] * w
            elif k == DISTORTION:
                V[i, j] = dudi[i, arg[j]] * w
            elif k == C_X:
                V[i, j] = -dudx
            elif k == C_Z:
                V[i, j] = -dudz
            else:
                V[i, j] = dudphi * basis[i, arg[j]]
        # psi: -rt (dudx sg + dudz cg), rt = rho tan(beta - psi); beta: dudx (rt sg +
        # rho cg) + dudz (rt cg - rho sg) = rho (dudx cg - dudz sg) - d/dpsi
        rt = rho[i] * tan_edge[edge[i]]
        psi = (dudx * sg[i] + dudz * cg[i]) * -rt
        V[i, ng] = psi
        V[i, ng + 1] = rho[i] * (dudx * cg[i] - dudz * sg[i]) - psi
        r[i] = (u_fit[i] - u_px[i]) * w
    return r


@njit(cache=True, nogil=True)
def sum_per(Vg, index, w, n):
    """(n_columns, n): sum over i of Vg[i, j] w[i] into [j, index[i]]: np.bincount of
    each column (the same products, added in the same order), one pass over the rows."""
    out = np.zeros((Vg.shape[1], n))
    for i in range(Vg.shape[0]):
        k = index[i]
        wi = w[i]
        for j in range(Vg.shape[1]):
            out[j, k] += Vg[i, j] * wi
    return out
