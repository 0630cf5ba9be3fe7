"""Bit-exact ports of the single-precision functions shield-core takes from the Rust `libm` crate.

shield-core calls `libm::expf`, `libm::log1pf`, `libm::tanhf` (which calls `expm1f`) and
`libm::roundf`. These are the FreeBSD msun algorithms carried out entirely in f32 arithmetic.
numpy's float32 `exp`, `log1p` and `tanh` are different algorithms (SIMD polynomials or the C
library's), which are accurate but not identical in the last bit, so they are not used here:
every operation below is one IEEE f32 operation on `numpy.float32` scalars, in the order of the
Rust source (`libm` 0.2.16, `src/math/{expf,log1pf,expm1f,tanhf}.rs`, `generic/round.rs`).

All functions take and return `numpy.float32`.
"""

import math

import numpy as np

F = np.float32

_ERR = np.seterr(all="ignore")  # overflow / divide / invalid are expected and wanted here


def bits(x):
    """The IEEE bits of an f32 as an int."""
    return int(np.float32(x).view(np.uint32))


def from_bits(u):
    """The f32 with bits `u`."""
    return np.uint32(u & 0xFFFFFFFF).view(np.float32)


def _to_i32(x):
    """Rust `x as i32` for an f32: truncate toward zero, saturate, NaN -> 0."""
    x = float(x)
    if math.isnan(x):
        return 0
    if x >= 2147483647.0:
        return 2147483647
    if x <= -2147483648.0:
        return -2147483648
    return int(x)  # int() truncates toward zero


def scalbnf(y, n):
    """`y * 2**n` rounded once to f32 (what libm's generic scalbn yields for these arguments:
    its prescaling by 2^127 or 2^-102 is exact, the final multiply rounds once)."""
    return F(float(y) * math.ldexp(1.0, n))  # exact in f64 for |n| <= 150, then one rounding


# ---------------------------------------------------------------- expf (FreeBSD e_expf.c)

_LN2_HI_E = F(6.9314575195e-01)  # 0x3f317200
_LN2_LO_E = F(1.4286067653e-06)  # 0x35bfbe8e
_INV_LN2 = F(1.4426950216e00)  # 0x3fb8aa3b
_P1 = F(1.6666625440e-1)
_P2 = F(-2.7667332906e-3)
_HALF = (F(0.5), F(-0.5))
_X1P127 = from_bits(0x7F000000)


def expf(x):
    x = F(x)
    hx = bits(x)
    sign = hx >> 31
    hx &= 0x7FFFFFFF
    if hx >= 0x42AEAC50:  # |x| >= 87.33655 or NaN
        if hx > 0x7F800000:
            return x
        if hx >= 0x42B17218 and not sign:  # overflow
            return F(x * _X1P127)
        if sign and hx >= 0x42CFF1B5:  # x <= -103.972084
            return F(0.0)
    if hx > 0x3EB17218:  # |x| > 0.5 ln2
        if hx > 0x3F851592:  # |x| > 1.5 ln2
            k = _to_i32(F(F(_INV_LN2 * x) + _HALF[sign]))
        else:
            k = 1 - sign - sign
        kf = F(k)
        hi = F(x - F(kf * _LN2_HI_E))
        lo = F(kf * _LN2_LO_E)
        x = F(hi - lo)
    elif hx > 0x39000000:  # |x| > 2^-14
        k = 0
        hi = x
        lo = F(0.0)
    else:
        return F(F(1.0) + x)
    xx = F(x * x)
    c = F(x - F(xx * F(_P1 + F(xx * _P2))))
    y = F(F(1.0) + F(F(F(F(x * c) / F(F(2.0) - c)) - lo) + hi))
    return y if k == 0 else scalbnf(y, k)


# ---------------------------------------------------------------- log1pf (FreeBSD s_log1pf.c)

_LN2_HI_L = F(6.9313812256e-01)  # 0x3f317180
_LN2_LO_L = F(9.0580006145e-06)  # 0x3717f7d1
_LG1 = F(0.66666662693)
_LG2 = F(0.40000972152)
_LG3 = F(0.28498786688)
_LG4 = F(0.24279078841)


def log1pf(x):
    x = F(x)
    ix = bits(x)
    k = 1
    f = F(0.0)
    c = F(0.0)
    if ix < 0x3ED413D0 or (ix >> 31):  # 1+x < sqrt(2)+
        if ix >= 0xBF800000:  # x <= -1.0
            if x == F(-1.0):
                return F(x / F(0.0))
            return F(F(x - x) / F(0.0))
        if ((ix << 1) & 0xFFFFFFFF) < (0x33800000 << 1):  # |x| < 2^-24
            return x
        if ix <= 0xBE95F619:  # sqrt(2)/2- <= 1+x < sqrt(2)+
            k = 0
            c = F(0.0)
            f = x
    elif ix >= 0x7F800000:
        return x
    if k > 0:
        u = F(F(1.0) + x)
        ui = bits(u)
        iu = (ui + (0x3F800000 - 0x3F3504F3)) & 0xFFFFFFFF
        k = (iu >> 23) - 0x7F
        if k < 25:
            c = F(F(1.0) - F(u - x)) if k >= 2 else F(x - F(u - F(1.0)))
            c = F(c / u)
        else:
            c = F(0.0)
        iu = (iu & 0x007FFFFF) + 0x3F3504F3
        f = F(from_bits(iu) - F(1.0))
    s = F(f / F(F(2.0) + f))
    z = F(s * s)
    w = F(z * z)
    t1 = F(w * F(_LG2 + F(w * _LG4)))
    t2 = F(z * F(_LG1 + F(w * _LG3)))
    r = F(t2 + t1)
    hfsq = F(F(F(0.5) * f) * f)
    dk = F(k)
    # s*(hfsq+r) + (dk*ln2_lo+c) - hfsq + f + dk*ln2_hi, left to right
    acc = F(s * F(hfsq + r))
    acc = F(acc + F(F(dk * _LN2_LO_L) + c))
    acc = F(acc - hfsq)
    acc = F(acc + f)
    return F(acc + F(dk * _LN2_HI_L))


# ---------------------------------------------------------------- expm1f (FreeBSD s_expm1f.c)

_Q1 = F(-3.3333212137e-2)
_Q2 = F(1.5807170421e-3)


def expm1f(x):
    x = F(x)
    hx = bits(x)
    sign = (hx >> 31) != 0
    hx &= 0x7FFFFFFF
    if hx >= 0x4195B844:  # |x| >= 27 ln2
        if hx > 0x7F800000:
            return x
        if sign:
            return F(-1.0)
        if hx > 0x42B17217:
            return F(x * _X1P127)
    c = F(0.0)
    if hx > 0x3EB17218:  # |x| > 0.5 ln2
        if hx < 0x3F851592:  # and |x| < 1.5 ln2
            if not sign:
                hi = F(x - _LN2_HI_L)
                lo = _LN2_LO_L
                k = 1
            else:
                hi = F(x + _LN2_HI_L)
                lo = F(-_LN2_LO_L)
                k = -1
        else:
            k = _to_i32(F(F(_INV_LN2 * x) + (F(-0.5) if sign else F(0.5))))
            t = F(k)
            hi = F(x - F(t * _LN2_HI_L))
            lo = F(t * _LN2_LO_L)
        x = F(hi - lo)
        c = F(F(hi - x) - lo)
    elif hx < 0x33000000:  # |x| < 2^-25
        return x
    else:
        k = 0
    hfx = F(F(0.5) * x)
    hxs = F(x * hfx)
    r1 = F(F(1.0) + F(hxs * F(_Q1 + F(hxs * _Q2))))
    t = F(F(3.0) - F(r1 * hfx))
    e = F(hxs * F(F(r1 - t) / F(F(6.0) - F(x * t))))
    if k == 0:
        return F(x - F(F(x * e) - hxs))
    e = F(F(x * F(e - c)) - c)
    e = F(e - hxs)
    if k == -1:
        return F(F(F(0.5) * F(x - e)) - F(0.5))
    if k == 1:
        if x < F(-0.25):
            return F(F(-2.0) * F(e - F(x + F(0.5))))
        return F(F(1.0) + F(F(2.0) * F(x - e)))
    twopk = from_bits(((0x7F + k) << 23) & 0xFFFFFFFF)
    if not (0 <= k <= 56):
        y = F(F(x - e) + F(1.0))
        if k == 128:
            y = F(F(y * F(2.0)) * _X1P127)
        else:
            y = F(y * twopk)
        return F(y - F(1.0))
    uf = from_bits(((0x7F - k) << 23) & 0xFFFFFFFF)
    if k < 23:
        return F(F(F(x - e) + F(F(1.0) - uf)) * twopk)
    return F(F(F(x - F(e + uf)) + F(1.0)) * twopk)


# ---------------------------------------------------------------- tanhf (musl tanhf.c)


def tanhf(x):
    x = F(x)
    ix = bits(x)
    sign = (ix >> 31) != 0
    ix &= 0x7FFFFFFF
    x = from_bits(ix)
    w = ix
    if w > 0x3F0C9F54:  # |x| > log(3)/2 or NaN
        if w > 0x41200000:  # |x| > 10
            tt = F(F(1.0) + F(F(0.0) / x))
        else:
            t = expm1f(F(F(2.0) * x))
            tt = F(F(1.0) - F(F(2.0) / F(t + F(2.0))))
    elif w > 0x3E82C578:  # |x| > log(5/3)/2
        t = expm1f(F(F(2.0) * x))
        tt = F(t / F(t + F(2.0)))
    elif w >= 0x00800000:  # |x| >= 2^-126
        t = expm1f(F(F(-2.0) * x))
        tt = F(F(-t) / F(t + F(2.0)))
    else:  # subnormal
        tt = x
    return F(-tt) if sign else tt


# ---------------------------------------------------------------- roundf (libm generic round)

_ROUND_ADD = F(F(0.5) - F(F(0.25) * F(np.finfo(np.float32).eps)))  # 0.49999997 = 0x3effffff


def roundf(x):
    """Round half away from zero: `trunc(x + copysign(0.5 - 0.25*EPS, x))` in f32."""
    x = F(x)
    if not np.isfinite(x):
        return x
    y = F(x + F(np.copysign(_ROUND_ADD, x)))
    t = F(math.trunc(float(y)))
    return F(np.copysign(t, y)) if t == 0 else t
