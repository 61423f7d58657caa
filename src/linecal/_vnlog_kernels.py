"""Compiled kernels of `linecal.vnlog` (numba): fixed-point records written and read.

Large observation and residual tables (10^5-10^6 records) cost more to format and
parse in Python than the fit that made them. These kernels give the bytes and values
Python gives, or say they cannot:

- `format_block`: `%d` and `%.Nf` fields, exactly as Python's printf (round half to
  even of the exact binary value): q = rint(v 10^N) is taken only where v 10^N, one
  rounding away from the exact product, is farther than two of its ulps from a tie;
  `%.Ng` fields of whole numbers below 10^N (pixel indices as floats: their digits);
  a record holding any other field is flagged for Python to write.
- `parse_records`: plain decimal fields ('-': NaN) as correctly rounded doubles by
  Clinger's fast path (at most 15 significant digits, |power of ten| <= 22: one
  IEEE multiply or divide of two exact doubles); any other field, a record of
  another width or a byte outside the grammar fails the whole parse (`ok` False) and
  the caller takes numpy's reader.

No fastmath: every operation must round as IEEE 754 says. Every kernel is
`cache=True` (compiled once per machine, loaded by later processes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_POW10 = np.array([10.0**k for k in range(23)])  # exact doubles: 10^0 .. 10^22
_FAST_LIMIT = 2.0**50  # |v 10^N| below it: its ulp is 1/4 or less
_MAX_DIGITS = 15  # significant digits of an exactly representable mantissa

# bytes
_NL, _SP, _TAB, _HASH = 10, 32, 9, 35
_MINUS, _PLUS, _DOT, _ZERO = 45, 43, 46, 48


@njit(cache=True, nogil=True)
def _write_uint(buf, at, q, min_digits):
    """Decimal digits of q >= 0 (at least min_digits, zero-padded) at buf[at:];
    returns the end."""
    n = 0
    t = q
    while True:
        n += 1
        t //= 10
        if t == 0:
            break
    n = max(n, min_digits)
    end = at + n
    for i in range(n):
        buf[end - 1 - i] = _ZERO + q % 10
        q //= 10
    return end


@njit(cache=True, nogil=True)
def _fixed_digits(v, decimals):
    """rint(v 10^decimals) as int64 when it is Python's `%.Nf` rounding of v (no tie
    within two ulps, below _FAST_LIMIT); -1 when Python must format v."""
    p = abs(v) * _POW10[decimals]
    if not p < _FAST_LIMIT:
        return -1
    fl = math.floor(p)
    frac = p - fl
    ulp = math.ldexp(1.0, math.frexp(p)[1] - 53) if p > 0 else 0.0  # p in [2^(e-1), 2^e)
    if abs(frac - 0.5) <= 2.0 * ulp:
        return -1
    return np.int64(fl) + (1 if frac > 0.5 else 0)  # frac is exact (Sterbenz)


@njit(cache=True, nogil=True)
def format_block(fvals, ivals, kind, index, decimals, buf, row_end, slow):
    """Records of one block into buf (ASCII, '\\n' after each): column c is
    ivals[:, index[c]] as %d (kind 0) or fvals[:, index[c]] as %.{decimals[c]}f (kind
    1) or %.{decimals[c]}g (kind 2: whole numbers below 10^decimals only, which %g
    writes as their digits); NaN and infinities '-'. row_end[r]: the end of record r in
    buf; slow[r]: Python must write record r (its bytes in buf are then not to be used).
    buf must hold every record (`record_width`). Returns the bytes written."""
    n_rows = row_end.size
    n_cols = kind.size
    at = 0
    for r in range(n_rows):
        slow[r] = False
        for c in range(n_cols):
            if c > 0:
                buf[at] = _SP
                at += 1
            if kind[c] == 0:
                q = ivals[r, index[c]]
                if q < 0:
                    buf[at] = _MINUS
                    at += 1
                    if q == np.iinfo(np.int64).min:
                        slow[r] = True
                        continue
                    q = -q
                at = _write_uint(buf, at, q, 1)
                continue
            v = fvals[r, index[c]]
            if not math.isfinite(v):
                buf[at] = _MINUS
                at += 1
                continue
            d = decimals[c]
            if kind[c] == 2:  # %.{d}g of a whole number below 10^d: its digits
                if not (v == math.floor(v) and abs(v) < _POW10[d]):
                    slow[r] = True
                    continue
                if v < 0 or (v == 0 and math.copysign(1.0, v) < 0):
                    buf[at] = _MINUS
                    at += 1
                at = _write_uint(buf, at, np.int64(abs(v)), 1)
                continue
            q = _fixed_digits(v, d)
            if q < 0:
                slow[r] = True
                continue
            if v < 0 or (v == 0 and math.copysign(1.0, v) < 0):  # Python writes -0.0 as "-0.00"
                buf[at] = _MINUS
                at += 1
            if d == 0:
                at = _write_uint(buf, at, q, 1)
                continue
            scale = np.int64(10) ** d
            at = _write_uint(buf, at, q // scale, 1)
            buf[at] = _DOT
            at += 1
            at = _write_uint(buf, at, q % scale, d)
        buf[at] = _NL
        at += 1
        row_end[r] = at
    return at


def record_width(kind, decimals) -> int:
    """Bytes a record of these columns can take in `format_block` at most: 20 per %d,
    sign + 16 digits + point + N per %.Nf (|v 10^N| < 2^50), sign + N digits per %.Ng
    (N <= 15), separators, newline."""
    width = 0
    for k, d in zip(kind, decimals, strict=True):
        width += 20 if k == 0 else 18 + int(d)
    return width + len(kind)


@njit(cache=True, nogil=True)
def _line_break_in_comment(buf, i, n):
    """Whether the comment line at buf[i:] holds a character Python's splitlines breaks
    at besides '\\n' (\\r \\v \\f \\x1c-\\x1e, U+0085, U+2028/9); returns (found, end)."""
    while i < n and buf[i] != _NL:
        b = buf[i]
        if b == 13 or b == 11 or b == 12 or 28 <= b <= 30:
            return True, i
        if b == 0xC2 and i + 1 < n and buf[i + 1] == 0x85:
            return True, i
        if b == 0xE2 and i + 2 < n and buf[i + 1] == 0x80 and (buf[i + 2] | 1) == 0xA9:
            return True, i
        i += 1
    return False, i


@njit(cache=True, nogil=True)
def parse_records(buf, n_cols, out):
    """Every record of vnlog text buf (bytes as uint8) into out (R, n_cols), growing it
    (returned) when full: lines starting '#' are skipped, blank lines (spaces and tabs)
    too. Returns (out, rows, ok); ok False: a field or line outside the fast path (see
    the module), nothing usable in out."""
    n = buf.size
    i = 0
    rows = 0
    while i < n:
        if buf[i] == _HASH:
            bad, i = _line_break_in_comment(buf, i, n)
            if bad:
                return out, 0, False
            i += 1
            continue
        # a record or a blank line
        col = 0
        while True:
            while i < n and (buf[i] == _SP or buf[i] == _TAB):
                i += 1
            if i >= n or buf[i] == _NL:
                i += 1
                break
            if col == n_cols:
                return out, 0, False
            if col == 0 and rows == out.shape[0]:
                grown = np.empty((max(2 * out.shape[0], 1024), n_cols))
                grown[:rows] = out[:rows]
                out = grown
            # one field
            neg = False
            start = i
            if buf[i] == _MINUS or buf[i] == _PLUS:
                neg = buf[i] == _MINUS
                i += 1
            mant = np.int64(0)
            sig = 0
            digits = 0
            frac_digits = 0
            seen_dot = False
            while i < n:
                b = buf[i]
                if _ZERO <= b <= _ZERO + 9:
                    digits += 1
                    if sig > 0 or b != _ZERO:
                        sig += 1
                        if sig > _MAX_DIGITS:
                            return out, 0, False
                        mant = mant * 10 + (b - _ZERO)
                    if seen_dot:
                        frac_digits += 1
                elif b == _DOT and not seen_dot:
                    seen_dot = True
                else:
                    break
                i += 1
            exp10 = 0
            if i < n and (buf[i] == 101 or buf[i] == 69):  # e, E
                if digits == 0:
                    return out, 0, False
                i += 1
                eneg = False
                if i < n and (buf[i] == _MINUS or buf[i] == _PLUS):
                    eneg = buf[i] == _MINUS
                    i += 1
                edigits = 0
                while i < n and _ZERO <= buf[i] <= _ZERO + 9:
                    exp10 = exp10 * 10 + (buf[i] - _ZERO)
                    edigits += 1
                    if exp10 > 1000:
                        return out, 0, False
                    i += 1
                if edigits == 0:
                    return out, 0, False
                if eneg:
                    exp10 = -exp10
            if i < n and not (buf[i] == _SP or buf[i] == _TAB or buf[i] == _NL):
                return out, 0, False
            if digits == 0:
                if i - start == 1 and neg:  # vnlog's '-': an empty field
                    out[rows, col] = np.nan
                    col += 1
                    continue
                return out, 0, False
            e = exp10 - frac_digits
            x = float(mant)
            if mant == 0:
                x = 0.0
            elif 0 <= e <= 22:
                x = x * _POW10[e]
            elif -22 <= e < 0:
                x = x / _POW10[-e]
            else:
                return out, 0, False
            out[rows, col] = -x if neg else x
            col += 1
        if col == 0:
            continue  # a blank line
        if col != n_cols:
            return out, 0, False
        rows += 1
    return out, rows, True
