"""Compiled kernels of `linecal.edges` (numba): detection, the sub-pixel fit, tracking.

Imported on first use by `linecal.edges` (numba's import and its cached machine
code cost every process that loads them time, which obsim-only users do not pay;
the speed benchmark's job_floor.csv measures it). Every kernel is
`cache=True`: compiled once per machine into __pycache__ (or NUMBA_CACHE_DIR),
loaded from there by every later process. The maths is that of `linecal.edges`
and `linecal.render.step_integral_parts`, one candidate or capture at a time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_INV_SQRT_2 = 1.0 / math.sqrt(2.0)
_WIDTH_FLOOR_PX = 0.01
_N_PAR = 5  # b0, h, e, s, c1
# LLVM may contract to FMA, reassociate, use reciprocals and fast exp; no "no-NaN" or
# "no-inf" (the fits test finiteness): deterministic for one machine's compiled code
_FAST = {"contract", "arcp", "afn", "reassoc", "nsz"}
_MAD_STRIDE = 8  # noise estimate of a row from every 8th gradient sample
_MIN_SIDE = 3  # kept window samples a fit needs on either side of its peak
_SELECT_ROUNDS = 40  # branch-free partition rounds of _select before Hoare's
_STEP_E_PX, _STEP_S_PX = 3e-3, 3e-2  # the last step, taken unevaluated
_FAR_Z = 5.0  # |t / s| beyond which Phi is 0 or 1 and phi 0 (to 1.5e-6 of the step)

# status codes: the FIT_* of linecal.edges
_OK, _NONFINITE, _MOVED, _WIDTH, _CONTRAST, _RESIDUAL, _CROWDED, _CLIPPED = range(8)


# --------------------------------------------------------------------------- detection


@njit(cache=True, nogil=True, fastmath=_FAST)
def _gradient_row(x, coef, out):
    """out = sum_k coef[k] x[j + k - r] (mode "nearest"): scipy's gaussian_filter1d of
    order 1, whose weights are odd (coef[r + k] = -coef[r - k]): r products per sample."""
    n = x.size
    r = (coef.size - 1) // 2
    if r == 4 and n > 2 * r:  # gradient_sigma_px 1: unrolled, so it vectorises
        c1, c2, c3, c4 = coef[5], coef[6], coef[7], coef[8]
        inner = out[4 : n - 4]  # a view from 0: LLVM then vectorises the loop (4x)
        for i in range(n - 8):
            inner[i] = (
                c1 * (x[i + 5] - x[i + 3])
                + c2 * (x[i + 6] - x[i + 2])
                + c3 * (x[i + 7] - x[i + 1])
                + c4 * (x[i + 8] - x[i])
            )
    elif n > 2 * r:
        for i in range(r, n - r):
            acc = 0.0
            for k in range(1, r + 1):
                acc += coef[r + k] * (x[i + k] - x[i - k])
            out[i] = acc
    for jj in range(2 * r):  # the ends, clamped
        j = jj if jj < r else n - 2 * r + jj
        if j < 0 or j >= n or (jj >= r and j < r):
            continue
        acc = 0.0
        for k in range(1, r + 1):
            acc += coef[r + k] * (x[min(j + k, n - 1)] - x[max(j - k, 0)])
        out[j] = acc


@njit(cache=True, nogil=True)
def _select(a, n, k):
    """The k-th smallest of a[:n] (0-based), reordering a[:n] so that a[:k] <= a[k]:
    a branch-free Lomuto quickselect (median-of-three pivot; the compare feeds an index,
    not a jump, which halves its time on noise), Hoare's for what is left after
    _SELECT_ROUNDS rounds (many equal values, where Lomuto's rounds shrink by one)."""
    lo, hi = 0, n - 1
    for _ in range(_SELECT_ROUNDS):
        if hi <= lo:
            return a[k]
        mid = (lo + hi) // 2
        x, y, z = a[lo], a[mid], a[hi]
        if (x <= y) == (y <= z):
            at = mid
        elif (y <= x) == (x <= z):
            at = lo
        else:
            at = hi
        pivot = a[at]
        a[at] = a[hi]
        a[hi] = pivot
        store = lo
        for i in range(lo, hi):
            v = a[i]
            less = v < pivot
            a[i] = a[store]
            a[store] = v
            store += less
        a[hi] = a[store]
        a[store] = pivot
        if k == store:
            return pivot
        if k < store:
            hi = store - 1
        else:
            lo = store + 1
    return _select_hoare(a, lo, hi, k)


@njit(cache=True, nogil=True)
def _select_hoare(a, lo, hi, k):
    """The k-th smallest of a (0-based, lo <= k <= hi), a[lo:hi + 1] reordered
    (Hoare's quickselect: robust to equal values)."""
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


@njit(cache=True, nogil=True)
def _median(a, n):
    """np.median of a[:n], in place (a[:n] is reordered)."""
    upper = _select(a, n, n // 2)
    if n % 2:
        return upper
    lower = a[0]
    for i in range(1, n // 2):  # after the select, a[:n // 2] holds the smaller half
        lower = max(lower, a[i])
    return 0.5 * (lower + upper)


@njit(cache=True, nogil=True, fastmath=_FAST)
def _row_threshold(g, scratch, noise_factor, strongest_fraction, floor):
    """max(noise_factor x MAD noise, strongest_fraction x max |g|, floor) of one row; the
    median absolute deviation from every _MAD_STRIDE-th sample (rows of 8 x 128 or more)."""
    n = g.size
    stride = _MAD_STRIDE if n >= _MAD_STRIDE * 128 else 1
    m = (n + stride - 1) // stride
    # max |g| in four running maxima: one would be a serial chain (max is not
    # reassociated without "no-NaN"); four run side by side
    t0 = t1 = t2 = t3 = 0.0
    n4 = n - n % 4
    for j in range(0, n4, 4):
        t0 = max(t0, abs(g[j]))
        t1 = max(t1, abs(g[j + 1]))
        t2 = max(t2, abs(g[j + 2]))
        t3 = max(t3, abs(g[j + 3]))
    for j in range(n4, n):
        t0 = max(t0, abs(g[j]))
    top = max(max(t0, t1), max(t2, t3))
    for i in range(m):
        scratch[i] = g[i * stride]
    med = _median(scratch, m)
    for i in range(m):
        scratch[i] = abs(g[i * stride] - med)
    noise = 1.4826 * _median(scratch, m)
    return max(noise_factor * noise, strongest_fraction * top, floor)


@njit(cache=True, nogil=True)
def _row_peaks(g, thr, w, cols, signs):
    """Local extrema of |g| above thr (5-sample maximum, ties: the leftmost), w from
    either end; returns how many were written to cols/signs (ascending)."""
    n = g.size
    m = 0
    for j in range(max(w, 2), n - max(w, 2)):
        a = g[j]
        s = 1.0 if a > 0 else -1.0
        v = s * a
        if v <= thr:
            continue
        if v > s * g[j - 1] and v >= s * g[j + 1] and v >= s * g[j - 2] and v >= s * g[j + 2]:
            cols[m] = j
            signs[m] = int(s)
            m += 1
    return m


# --------------------------------------------------------------------------- fit


@njit(cache=True, nogil=True, fastmath=_FAST)
def _peak_start(gm, g0, gp, var_fixed, width_guess):
    """Start (e0, s0) of a fit from the gradient at j - 1, j, j + 1: a Gaussian through
    the three (log-parabola: its centre, and its variance = gradient_sigma^2 + s^2 +
    1/12 of the pixel box), the parabolic peak and width_guess where that fails."""
    denom = gm - 2.0 * g0 + gp
    e0 = 0.5 * (gm - gp) / denom if denom != 0 else 0.0
    s0 = width_guess
    if gm * g0 > 0 and gp * g0 > 0:
        lm, l0, lp = math.log(abs(gm)), math.log(abs(g0)), math.log(abs(gp))
        curv = lm - 2.0 * l0 + lp
        if curv < 0:
            e0 = 0.5 * (lm - lp) / curv
            s2 = -1.0 / curv - var_fixed
            if s2 > 0.04:
                s0 = min(math.sqrt(s2), 3.0)
    return min(max(e0, -0.5), 0.5), s0


@njit(cache=True, nogil=True, fastmath=_FAST, inline="always")
def _cdf_from_exp(z, ex):
    """Phi(z) given ex = exp(-z^2 / 2): Abramowitz & Stegun 7.1.26 (|error| < 7.5e-8),
    a quarter of the cost of math.erfc."""
    t = 1.0 / (1.0 + 0.3275911 * _INV_SQRT_2 * abs(z))
    tail = (
        0.5
        * ex
        * t
        * (
            0.254829592
            + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
        )
    )
    return 1.0 - tail if z > 0 else tail


@njit(cache=True, nogil=True, fastmath=_FAST)
def _normal_equations(b0, h, e, s, c1, xr, j0, wt):
    """Cost, the normal matrix (its 15 lower entries a_ij) and the gradient g_i of
    I(o) = (1 + c1 o)(b0 + h S(o)) over the window xr[j0 + o], o = -w..w, weights wt:
    S(o) = F(o + 0.5 - e) - F(o - 0.5 - e), F(t) = t Phi(t/s) + s phi(t/s)
    (linecal.render.step_integral_parts). Scalars only (no array is made: this is the
    inner loop). The cost is inf if anything is not finite."""
    w = (wt.size - 1) // 2
    a00 = a10 = a11 = a20 = a21 = a22 = a30 = a31 = a32 = a33 = a40 = a41 = a42 = a43 = a44 = 0.0
    g0 = g1 = g2 = g3 = g4 = 0.0
    cost = 0.0
    # Phi and phi at the boundaries z_k = (k - w - 0.5 - e) / s: 0 or 1 and 0 beyond
    # _FAR_Z; inside, exp(-z^2 / 2) by the recurrence of unit steps in t (3 exps in all)
    inv_s = 1.0 / s
    t_first = -w - 0.5 - e
    ex = ratio = 0.0
    started = False
    q = math.exp(-inv_s * inv_s)
    cdf0 = pdf0 = f0 = 0.0
    for k in range(wt.size + 1):
        t = t_first + k
        z = t * inv_s
        if z < -_FAR_Z:
            cdf1, pdf1 = 0.0, 0.0
        elif z > _FAR_Z:
            cdf1, pdf1 = 1.0, 0.0
        else:
            if started:
                ex *= ratio
                ratio *= q
            else:
                ex = math.exp(-0.5 * z * z)
                ratio = math.exp(-z * inv_s - 0.5 * inv_s * inv_s)
                started = True
            cdf1, pdf1 = _cdf_from_exp(z, ex), _INV_SQRT_2PI * ex
        f1 = t * cdf1 + s * pdf1
        if k > 0 and wt[k - 1] != 0.0:
            wk = wt[k - 1]
            o = k - 1 - w
            step = f1 - f0
            gain = 1.0 + c1 * o
            base = b0 + h * step
            r = (xr[j0 + o] - gain * base) * wk
            cost += r * r
            gh = gain * h * wk
            j_0 = gain * wk
            j_1 = j_0 * step
            j_2 = gh * (cdf0 - cdf1)
            j_3 = gh * (pdf1 - pdf0)
            j_4 = o * base * wk
            g0 += j_0 * r
            g1 += j_1 * r
            g2 += j_2 * r
            g3 += j_3 * r
            g4 += j_4 * r
            a00 += j_0 * j_0
            a10 += j_1 * j_0
            a11 += j_1 * j_1
            a20 += j_2 * j_0
            a21 += j_2 * j_1
            a22 += j_2 * j_2
            a30 += j_3 * j_0
            a31 += j_3 * j_1
            a32 += j_3 * j_2
            a33 += j_3 * j_3
            a40 += j_4 * j_0
            a41 += j_4 * j_1
            a42 += j_4 * j_2
            a43 += j_4 * j_3
            a44 += j_4 * j_4
        cdf0, pdf0, f0 = cdf1, pdf1, f1
    if not math.isfinite(
        cost
        + a00
        + a10
        + a11
        + a20
        + a21
        + a22
        + a30
        + a31
        + a32
        + a33
        + a40
        + a41
        + a42
        + a43
        + a44
    ):
        cost = math.inf
    return (
        cost,
        a00,
        a10,
        a11,
        a20,
        a21,
        a22,
        a30,
        a31,
        a32,
        a33,
        a40,
        a41,
        a42,
        a43,
        a44,
        g0,
        g1,
        g2,
        g3,
        g4,
    )


@njit(cache=True, nogil=True, fastmath=_FAST)
def _solve_spd(
    a00, a10, a11, a20, a21, a22, a30, a31, a32, a33, a40, a41, a42, a43, a44, b0, b1, b2, b3, b4
):
    """x = m^-1 b for a symmetric positive definite 5 x 5 m (its lower entries m_ij =
    a_ij) by Cholesky, unrolled. Returns ([m^-1]_22, x0..x4): [m^-1]_22 is the variance
    of e per unit noise when m is the normal matrix; -1 if m is not positive definite."""
    d = a00
    if not d > 0.0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r0 = 1.0 / math.sqrt(d)
    l10 = (a10) * r0
    l20 = (a20) * r0
    l30 = (a30) * r0
    l40 = (a40) * r0
    d = a11 - l10 * l10
    if not d > 0.0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r1 = 1.0 / math.sqrt(d)
    l21 = (a21 - l20 * l10) * r1
    l31 = (a31 - l30 * l10) * r1
    l41 = (a41 - l40 * l10) * r1
    d = a22 - l20 * l20 - l21 * l21
    if not d > 0.0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r2 = 1.0 / math.sqrt(d)
    l32 = (a32 - l30 * l20 - l31 * l21) * r2
    l42 = (a42 - l40 * l20 - l41 * l21) * r2
    d = a33 - l30 * l30 - l31 * l31 - l32 * l32
    if not d > 0.0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r3 = 1.0 / math.sqrt(d)
    l43 = (a43 - l40 * l30 - l41 * l31 - l42 * l32) * r3
    d = a44 - l40 * l40 - l41 * l41 - l42 * l42 - l43 * l43
    if not d > 0.0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r4 = 1.0 / math.sqrt(d)
    w0 = (b0) * r0
    w1 = (b1 - l10 * w0) * r1
    w2 = (b2 - l20 * w0 - l21 * w1) * r2
    w3 = (b3 - l30 * w0 - l31 * w1 - l32 * w2) * r3
    w4 = (b4 - l40 * w0 - l41 * w1 - l42 * w2 - l43 * w3) * r4
    x4 = (w4) * r4
    x3 = (w3 - l43 * x4) * r3
    x2 = (w2 - l32 * x3 - l42 * x4) * r2
    x1 = (w1 - l21 * x2 - l31 * x3 - l41 * x4) * r1
    x0 = (w0 - l10 * x1 - l20 * x2 - l30 * x3 - l40 * x4) * r0
    v3 = -l32 * r2 * r3  # column 2 of L^-1, for [m^-1]_22
    v4 = -(l42 * r2 + l43 * v3) * r4
    return r2 * r2 + v3 * v3 + v4 * v4, x0, x1, x2, x3, x4


@njit(cache=True, nogil=True, fastmath=_FAST)
def _lm_step(ne, lam):
    """The Levenberg-Marquardt step (d0..d4) of normal equations ne (_normal_equations'
    tuple): the matrix scaled to unit diagonal, + lam I. Returns ([A^-1]_ee of the damped
    matrix, A's to a relative ~lam, or -1 if it is not positive definite; d0..d4)."""
    a00, a10, a11, a20, a21, a22, a30, a31, a32, a33, a40, a41, a42, a43, a44 = ne[1:16]
    g0, g1, g2, g3, g4 = ne[16:21]
    u0 = 1.0 / math.sqrt(a00) if a00 > 0 else 1.0
    u1 = 1.0 / math.sqrt(a11) if a11 > 0 else 1.0
    u2 = 1.0 / math.sqrt(a22) if a22 > 0 else 1.0
    u3 = 1.0 / math.sqrt(a33) if a33 > 0 else 1.0
    u4 = 1.0 / math.sqrt(a44) if a44 > 0 else 1.0
    var_e, x0, x1, x2, x3, x4 = _solve_spd(
        a00 * (u0 * u0) + lam,
        a10 * (u1 * u0),
        a11 * (u1 * u1) + lam,
        a20 * (u2 * u0),
        a21 * (u2 * u1),
        a22 * (u2 * u2) + lam,
        a30 * (u3 * u0),
        a31 * (u3 * u1),
        a32 * (u3 * u2),
        a33 * (u3 * u3) + lam,
        a40 * (u4 * u0),
        a41 * (u4 * u1),
        a42 * (u4 * u2),
        a43 * (u4 * u3),
        a44 * (u4 * u4) + lam,
        g0 * u0,
        g1 * u1,
        g2 * u2,
        g3 * u3,
        g4 * u4,
    )
    if var_e < 0:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return var_e * u2 * u2, x0 * u0, x1 * u1, x2 * u2, x3 * u3, x4 * u4


@njit(cache=True, nogil=True, fastmath=_FAST)
def _fit_window(xr, j0, wt, e0, s0, max_iterations):
    """Levenberg-Marquardt fit of (b0, h, e, s, c1) to the window xr[j0 - w .. j0 + w]
    (weights wt), from e0, s0 and the side means (linecal.edges' model and damping). It
    stops when the next step would move e by < _STEP_E_PX and s by < _STEP_S_PX, taking
    that step unevaluated (its cost change is of second order, and what it leaves of e
    is ~its square), or when the damping reaches 1e8. Returns (b0, h, e, s, c1, cost,
    sqrt([A^-1]_ee) or NaN, evaluations)."""
    w = (wt.size - 1) // 2
    nl = nr = sl = sr = 0.0
    for k in range(wt.size):
        o = k - w
        if o <= -2:
            nl += wt[k]
            sl += wt[k] * xr[j0 + o]
        elif o >= 2:
            nr += wt[k]
            sr += wt[k] * xr[j0 + o]
    b0 = sl / max(nl, 1.0)
    h = sr / max(nr, 1.0) - b0
    e, s, c1 = e0, s0, 0.0
    ne = _normal_equations(b0, h, e, s, c1, xr, j0, wt)
    cost = ne[0]
    n_eval = 1
    lam = 1e-3
    step = _lm_step(ne, lam) if math.isfinite(cost) else (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    converged = False
    if step[0] >= 0:
        for _ in range(max_iterations):
            tb0, th, te = b0 + step[1], h + step[2], e + step[3]
            ts, tc1 = max(s + step[4], _WIDTH_FLOOR_PX), c1 + step[5]
            trial = _normal_equations(tb0, th, te, ts, tc1, xr, j0, wt)
            n_eval += 1
            accepted = trial[0] < cost
            if accepted:
                b0, h, e, s, c1 = tb0, th, te, ts, tc1
                ne = trial
                cost = trial[0]
                lam = max(lam / 3.0, 1e-9)
            else:
                lam *= 4.0
            if lam >= 1e8:
                break
            step = _lm_step(ne, lam)
            if step[0] < 0:
                break
            if abs(step[3]) < _STEP_E_PX and abs(step[4]) < _STEP_S_PX:
                if accepted:
                    b0, h, e, c1 = b0 + step[1], h + step[2], e + step[3], c1 + step[5]
                    s = max(s + step[4], _WIDTH_FLOOR_PX)
                converged = lam < 1e-2  # step[0] is then A's own [A^-1]_ee to ~1 %
                break
    var_e = step[0] if converged else -1.0
    if not converged and math.isfinite(cost):  # sigma of e from A itself
        var_e = _solve_spd(*ne[1:16], 0.0, 0.0, 0.0, 0.0, 0.0)[0]
    sigma_e = math.sqrt(var_e) if math.isfinite(cost) and var_e > 0 else math.nan
    return b0, h, e, s, c1, cost, sigma_e, n_eval


@njit(cache=True, nogil=True)
def _fit_status(p, rms, pol, min_contrast, width_max, max_shift, rel_rms):
    """FIT_* status of one fit; later checks take precedence, as in linecal.edges (a
    window too crowded or clipped is judged before the fit: `_window_status`)."""
    h, e, s = p[1], p[2], p[3]
    status = _OK
    if rms / max(abs(h), 1e-300) > rel_rms:
        status = _RESIDUAL
    if abs(h) < min_contrast or (1 if h > 0 else (-1 if h < 0 else 0)) != pol:
        status = _CONTRAST
    if s > width_max:
        status = _WIDTH
    if abs(e) > max_shift:
        status = _MOVED
    finite = math.isfinite(rms)
    for i in range(_N_PAR):
        finite = finite and math.isfinite(p[i])
    if not finite:
        status = _NONFINITE
    return status


@njit(cache=True, nogil=True)
def _window_status(n_left, n_right, clipped):
    """FIT_CLIPPED or FIT_CROWDED (fewer than _MIN_SIDE samples on a side) of a window
    before its fit, whose status they override; FIT_OK otherwise."""
    if clipped:
        return _CLIPPED
    if n_left < _MIN_SIDE or n_right < _MIN_SIDE:
        return _CROWDED
    return _OK


def _load_row(image, r, lut, out):
    """out = row r of image in units of full scale (lut[sample] for PNG samples)."""
    raise NotImplementedError  # compiled only: see the overload below


@overload(_load_row, jit_options={"cache": True})
def _load_row_impl(image, r, lut, out):
    if isinstance(image.dtype, types.Integer):

        def load_samples(image, r, lut, out):
            for j in range(out.size):
                out[j] = lut[image[r, j]]

        return load_samples

    def load_float(image, r, lut, out):
        for j in range(out.size):
            out[j] = image[r, j]

    return load_float


@njit(cache=True, nogil=True)
def _window_weights(xr, j, gap_l, gap_r, margin, sat, wt):
    """wt (0/1) of the window xr[j - w .. j + w] (the raw row: saturation is of the
    samples, not of a flat-field correction): samples neighbour_margin from the next
    candidates' peaks (gap_l, gap_r px away). Returns (kept left of j, right of j, all
    kept, any kept sample at or above saturation)."""
    w = (wt.size - 1) // 2
    n_left = n_right = n_kept = 0
    clipped = False
    for k in range(wt.size):
        o = k - w
        keep = o > -(gap_l - margin) and o < gap_r - margin
        wt[k] = 1.0 if keep else 0.0
        if keep:
            n_kept += 1
            n_left += o < 0
            n_right += o > 0
            clipped = clipped or xr[j + o] >= sat
    return n_left, n_right, n_kept, clipped


@njit(cache=True, nogil=True, fastmath=_FAST)
def _flat_row(raw, gain, dark, out):
    """out = (raw - dark) * gain: linecal.flatfield.FlatField.correct of one row."""
    for j in range(out.size):
        out[j] = (raw[j] - dark[j]) * gain[j]


@njit(cache=True, nogil=True)
def detect_rows(image, rows, lut, coef, params, iparams, out_int, out_float, gain, dark):
    """Candidates and fits of rows `rows` of image (N, P): PNG samples (made linear by
    lut, one row at a time: no float copy of the image) or float full scale; with a
    flat field (gain, dark: (P,); empty: none) each row corrected as (x - dark) x gain
    after it is made linear, the saturation counts and clipping tests on the raw row.

    params: noise_factor, strongest_fraction, grad_floor, neighbour_margin,
    width_guess, saturation_level, min_contrast, width_max, max_shift, max_rel_rms,
    gradient_sigma; iparams: window_half, max_iterations. Fills out_int (N, 4: index
    into rows, j, polarity, status) and out_float (N, 6: u, h, s, rms, u_sigma,
    evaluations), growing them (returned) when full. Returns (out_int, out_float,
    count, samples at or above saturation_level).
    """
    noise_factor, strongest, floor, margin, width_guess, sat = params[:6]
    min_contrast, width_max, max_shift, rel_rms, grad_sigma = params[6:11]
    w, max_iterations = iparams[0], iparams[1]
    n_pix = image.shape[1]
    n_out = 0
    n_saturated = 0
    flat = gain.size > 0
    raw = np.empty(n_pix)
    xr = np.empty(n_pix) if flat else raw  # the row the fits see
    grad = np.empty(n_pix)
    scratch = np.empty(n_pix)
    cols = np.empty(n_pix, dtype=np.int64)
    signs = np.empty(n_pix, dtype=np.int64)
    wt = np.empty(2 * w + 1)
    p = np.empty(_N_PAR)
    var_fixed = grad_sigma * grad_sigma + 1.0 / 12.0
    for r in range(rows.size):
        _load_row(image, rows[r], lut, raw)
        for j in range(n_pix):
            n_saturated += raw[j] >= sat
        if flat:
            _flat_row(raw, gain, dark, xr)
        _gradient_row(xr, coef, grad)
        thr = _row_threshold(grad, scratch, noise_factor, strongest, floor)
        m = _row_peaks(grad, thr, w, cols, signs)
        if n_out + m > out_int.shape[0]:
            grow = max(2 * out_int.shape[0], n_out + m)
            oi = np.empty((grow, out_int.shape[1]), dtype=out_int.dtype)
            of = np.empty((grow, out_float.shape[1]))
            oi[:n_out] = out_int[:n_out]
            of[:n_out] = out_float[:n_out]
            out_int, out_float = oi, of
        for c in range(m):
            j = cols[c]
            e0, s0 = _peak_start(grad[j - 1], grad[j], grad[j + 1], var_fixed, width_guess)
            gap_l = j - cols[c - 1] if c > 0 else math.inf
            gap_r = cols[c + 1] - j if c + 1 < m else math.inf
            n_left, n_right, n_kept, clipped = _window_weights(
                raw, j, gap_l, gap_r, margin, sat, wt
            )
            i = n_out + c
            out_int[i, 0] = r
            out_int[i, 1] = j
            out_int[i, 2] = signs[c]
            window = _window_status(n_left, n_right, clipped)
            if window != _OK:  # no fit: it would not change the status (nor make u valid)
                out_int[i, 3] = window
                out_float[i, 0] = j
                out_float[i, 1:5] = math.nan
                out_float[i, 5] = 0.0
                continue
            b0, h, e, s_fit, c1, cost, sig_e, n_eval = _fit_window(
                xr, j, wt, e0, s0, max_iterations
            )
            p[0], p[1], p[2], p[3], p[4] = b0, h, e, s_fit, c1
            dof = max(n_kept - float(_N_PAR), 1.0)
            rms = math.sqrt(cost / dof)
            status = _fit_status(
                p,
                rms,
                signs[c],
                min_contrast,
                width_max,
                max_shift,
                rel_rms,
            )
            out_int[i, 3] = status
            out_float[i, 0] = j + p[2]
            out_float[i, 1] = p[1]
            out_float[i, 2] = p[3]
            out_float[i, 3] = rms
            out_float[i, 4] = sig_e * rms
            out_float[i, 5] = n_eval
        n_out += m
    return out_int, out_float, n_out, n_saturated


# --------------------------------------------------------------------------- tracking

_POLARITY_KEY = 1e9  # separates the polarities in one sorted search


@njit(cache=True, nogil=True)
def _match(pred, pol, n, du, dq, gate_fraction, gate_max, det_of, dist, work, iwork):
    """det_of[:n]: index into du of each track's nearest same-polarity detection within
    its gate (gate_fraction x the distance to the nearest other prediction, at most
    gate_max), or -1; one detection, one track: the nearest prediction wins (the first
    track on a tie). du is ascending. work (2, C), iwork (3, C): scratch, C >= n, du.size."""
    nd = du.size
    for i in range(n):
        det_of[i] = -1
    if nd == 0 or n == 0:
        return
    order = iwork[0]
    for a in range(n):  # insertion sort: the tracks are nearly in u order already
        i = a
        while i > 0 and pred[order[i - 1]] > pred[a]:
            order[i] = order[i - 1]
            i -= 1
        order[i] = a
    gate = work[0]
    for a in range(n):
        i = order[a]
        left = pred[i] - pred[order[a - 1]] if a > 0 else math.inf
        right = pred[order[a + 1]] - pred[i] if a + 1 < n else math.inf
        gate[i] = min(gate_fraction * min(left, right), gate_max)
    # detections by key: the positive polarity in u order, then the negative
    keys = work[1]
    by_key = iwork[1]
    m = 0
    for neg in (False, True):
        for d in range(nd):
            if (dq[d] < 0) == neg:
                keys[m] = du[d] + (_POLARITY_KEY if neg else 0.0)
                by_key[m] = d
                m += 1
    sorted_keys = keys[:nd]
    for i in range(n):
        key = pred[i] + (_POLARITY_KEY if pol[i] < 0 else 0.0)
        at = np.searchsorted(sorted_keys, key)
        lo = max(at - 1, 0)
        hi = min(at, nd - 1)
        dlo = abs(sorted_keys[lo] - key)
        dhi = abs(sorted_keys[hi] - key)
        best = hi if dhi < dlo else lo
        dist[i] = min(dlo, dhi)
        if dist[i] <= gate[i]:
            det_of[i] = by_key[best]
    claim = iwork[2]
    claim[:nd] = -1
    for i in range(n):
        d = det_of[i]
        if d >= 0 and (claim[d] < 0 or dist[i] < dist[claim[d]]):
            claim[d] = i
    for i in range(n):
        d = det_of[i]
        if d >= 0 and claim[d] != i:
            det_of[i] = -1


@njit(cache=True, nogil=True)
def _azimuth_term(u, u_m, fx_guess):
    """a = atan((u - u_m) / fx_guess): the nominal azimuth of a pixel, rad."""
    return math.atan((u - u_m) / fx_guess)


@njit(cache=True, nogil=True)
def _motion(c, a):
    """(h, dh/da) of the sweep's motion model h(a) = sum_j c_j a^(j+1) (Horner)."""
    h = 0.0
    dh = 0.0
    for j in range(c.size - 1, -1, -1):
        dh = dh * a + h
        h = h * a + c[j]
    return h * a, dh * a + h


@njit(cache=True, nogil=True)
def _predict_motion(u_last, pan_last, pan, c, u_m, fx_guess):
    """u at `pan` of an edge seen at u_last at pan_last: h(a(u)) + pan is one edge's
    constant (its azimuth on the board; a positive pan lowers u), solved by Newton.
    NaN where the model is not monotonic there."""
    a1 = _azimuth_term(u_last, u_m, fx_guess)
    h1, d1 = _motion(c, a1)
    if not d1 > 0.0:
        return math.nan
    target = h1 - (pan - pan_last) * (math.pi / 180.0)
    a = a1 + (target - h1) / d1
    for _ in range(4):
        h, d = _motion(c, a)
        if not d > 0.0:
            return math.nan
        a -= (h - target) / d
    if not -1.5 < a < 1.5:
        return math.nan
    return u_m + fx_guess * math.tan(a)


@njit(cache=True, nogil=True)
def _accumulate_move(normal, rhs, c, a1, a2, dpan_rad):
    """A move of one edge from azimuth term a1 to a2 over dpan_rad into the normal
    equations of h(a2) - h(a1) = -dpan (linear in c)."""
    n = c.size
    p1 = a1
    p2 = a2
    for j in range(n):
        c[j] = p2 - p1  # the row, kept in c's scratch
        p1 *= a1
        p2 *= a2
    for i in range(n):
        rhs[i] -= c[i] * dpan_rad
        for j in range(n):
            normal[i, j] += c[i] * c[j]


@njit(cache=True, nogil=True)
def _solve_motion(normal, rhs, prior_w, out):
    """c of the motion model: (normal + prior_w I) c = rhs + prior_w c_prior, c_prior
    the nominal pinhole (h = a); out unchanged where the system is singular."""
    n = out.size
    m = normal.copy()
    b = rhs.copy()
    for i in range(n):
        m[i, i] += prior_w
    b[0] += prior_w
    for col in range(n):  # Gaussian elimination with partial pivoting
        piv = col
        for r in range(col + 1, n):
            if abs(m[r, col]) > abs(m[piv, col]):
                piv = r
        if not abs(m[piv, col]) > 0.0:
            return
        if piv != col:
            for k in range(n):
                m[col, k], m[piv, k] = m[piv, k], m[col, k]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, n):
            f = m[r, col] / m[col, col]
            for k in range(col, n):
                m[r, k] -= f * m[col, k]
            b[r] -= f * b[col]
    x = np.empty(n)
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for k in range(r + 1, n):
            acc -= m[r, k] * x[k]
        x[r] = acc / m[r, r]
    if np.all(np.isfinite(x)):
        out[:] = x


@njit(cache=True, nogil=True)
def _first_move_ratio(last_u, last_pan, n, pan, du, det_of, pred, u_m, fx_guess, min_move, work):
    """The median over matched tracks of their move in a over the model's predicted
    move, from the first capture at least min_move (deg) from the tracks' last pans;
    -1 where no track moved so far."""
    m = 0
    for i in range(n):
        d = det_of[i]
        if d >= 0 and abs(pan - last_pan[i]) >= min_move:
            a1 = _azimuth_term(last_u[i], u_m, fx_guess)
            da_pred = _azimuth_term(pred[i], u_m, fx_guess) - a1
            if da_pred != 0.0:
                work[m] = (_azimuth_term(du[d], u_m, fx_guess) - a1) / da_pred
                m += 1
    return np.median(work[:m]) if m > 0 else -1.0


@njit(cache=True, nogil=True)
def _advance_tracks(
    det_of, n, d0, du, pan, max_missed, tid, pol, last_u, last_pan, missed, matched, track
):
    """Record this capture's matches (det_of) in the n live tracks, drop those that missed
    more than max_missed captures (the others keep their order); returns how many live."""
    alive = 0
    for i in range(n):
        d = det_of[i]
        if d >= 0:
            matched[d] = True
            track[d0 + d] = tid[i]
            last_u[i] = du[d]
            last_pan[i] = pan
            missed[i] = 0
        else:
            missed[i] += 1
        if missed[i] <= max_missed:
            tid[alive], pol[alive] = tid[i], pol[i]
            last_u[alive], last_pan[alive] = last_u[i], last_pan[i]
            missed[alive] = missed[i]
            alive += 1
    return alive


@njit(cache=True, nogil=True)
def track_sweep(du_all, dq_all, starts, pan_sorted, k_ref, u_m, fx_guess, params, iparams):
    """Tracks of one sweep (linecal.edges.track_stripe, one capture at a time).

    du_all, dq_all (D,): u and polarity of the detections, by capture in pan order
    (capture k: starts[k]..starts[k + 1]), ascending u within a capture. params:
    gate_fraction, gate_max, accept_fraction, prior_weight; iparams: motion_terms,
    max_missed. Every edge of a sweep moves alike: h(a(u)) + pan is constant along one
    edge, a(u) = atan((u - u_m) / fx_guess) and h a polynomial (`_motion`) learned from
    the sweep's own accepted moves (links within accept_fraction x the gate of their
    prediction), starting from the nominal pinhole h = a and kept across both
    directions. A track is predicted from its last position alone, so two captures at
    nearly one pan (a reference beside a sweep capture) cannot corrupt a velocity.
    Returns track (D,) (-1: none), the polarity of each track, the number of tracks
    and the model's coefficients; tracks 0.. are the reference capture's detections.
    """
    gate_fraction, gate_max, accept_fraction, prior_w = params[0], params[1], params[2], params[3]
    n_terms, max_missed = iparams[0], iparams[1]
    n_det = du_all.size
    n_cap = pan_sorted.size
    track = np.full(n_det, -1, dtype=np.int64)
    track_pol = np.empty(max(n_det, 1), dtype=np.int64)
    r0, r1 = starts[k_ref], starts[k_ref + 1]
    n_ref = r1 - r0
    for d in range(n_ref):
        track[r0 + d] = d
        track_pol[d] = dq_all[r0 + d]
    n_tracks = n_ref
    # a live track was matched or started in one of the last max_missed + 1 captures,
    # each time on its own detection: so many tracks are alive at most (with the new ones)
    per_capture = 1
    for k in range(n_cap):
        per_capture = max(per_capture, starts[k + 1] - starts[k])
    cap = (max_missed + 2) * per_capture
    ints = np.empty((4, cap), dtype=np.int64)  # per live track (matched: per detection)
    tid, pol, missed, det_of = ints[0], ints[1], ints[2], ints[3]
    floats = np.empty((4, cap))
    pred, dist, last_u, last_pan = floats[0], floats[1], floats[2], floats[3]
    matched = np.empty(cap, dtype=np.bool_)
    work, iwork = np.empty((2, cap)), np.empty((3, cap), dtype=np.int64)  # for _match
    coef = np.zeros(n_terms)
    coef[0] = 1.0  # the nominal pinhole: h = a
    row = np.empty(n_terms)
    normal = np.zeros((n_terms, n_terms))
    rhs = np.zeros(n_terms)
    prior = prior_w  # the nominal pinhole's weight (`linecal.edges.track_stripe`)
    steps = np.diff(pan_sorted)
    steps = steps[steps > 0]
    min_move = 0.5 * np.median(steps) if steps.size else 0.0  # a real move, not a repeat
    scratch = np.empty(cap)
    learned = False
    for step in (1, -1):
        n = n_ref
        for i in range(n):
            tid[i] = i
            pol[i] = dq_all[r0 + i]
            last_u[i] = du_all[r0 + i]
            last_pan[i] = pan_sorted[k_ref]
            missed[i] = 0
        k = k_ref + step
        while 0 <= k < n_cap:
            pan = pan_sorted[k]
            d0, d1 = starts[k], starts[k + 1]
            du, dq = du_all[d0:d1], dq_all[d0:d1]
            matched[: d1 - d0] = False
            if n > 0:
                for i in range(n):
                    p = _predict_motion(last_u[i], last_pan[i], pan, coef, u_m, fx_guess)
                    pred[i] = p if p == p else math.inf  # no prediction: matches nothing
                _match(pred, pol, n, du, dq, gate_fraction, gate_max, det_of, dist, work, iwork)
                if not learned:  # the first real move: scale the nominal model, match again
                    ratio = _first_move_ratio(
                        last_u, last_pan, n, pan, du, det_of, pred, u_m, fx_guess, min_move, scratch
                    )
                    if ratio > 0.0:
                        coef /= ratio
                        learned = True
                        for i in range(n):
                            p = _predict_motion(last_u[i], last_pan[i], pan, coef, u_m, fx_guess)
                            pred[i] = p if p == p else math.inf
                        _match(
                            pred, pol, n, du, dq, gate_fraction, gate_max, det_of, dist, work, iwork
                        )
                gate = work[0]
                n_acc = 0
                for i in range(n):
                    d = det_of[i]
                    if d >= 0 and dist[i] <= accept_fraction * gate[i]:
                        a1 = _azimuth_term(last_u[i], u_m, fx_guess)
                        a2 = _azimuth_term(du[d], u_m, fx_guess)
                        dpan = (pan - last_pan[i]) * (math.pi / 180.0)
                        _accumulate_move(normal, rhs, row, a1, a2, dpan)
                        n_acc += 1
                if n_acc > 0:
                    _solve_motion(normal, rhs, prior, coef)
                n = _advance_tracks(
                    det_of,
                    n,
                    d0,
                    du,
                    pan,
                    max_missed,
                    tid,
                    pol,
                    last_u,
                    last_pan,
                    missed,
                    matched,
                    track,
                )
            if n + (d1 - d0) > cap:  # cannot happen (see cap); no write past the arrays
                raise RuntimeError("track_sweep: more live tracks than its bound")
            for d in range(d1 - d0):
                if not matched[d]:
                    track[d0 + d] = n_tracks
                    track_pol[n_tracks] = dq[d]
                    tid[n], pol[n] = n_tracks, dq[d]
                    last_u[n] = du[d]
                    last_pan[n] = pan
                    missed[n] = 0
                    n += 1
                    n_tracks += 1
            k += step
    return track, track_pol[:n_tracks].copy(), n_tracks, coef
