"""Evaluation of a parsed v1 bundle, bit for bit as shield-core: the certificate `z_beta`, the
policies' deterministic actions and the filter (Train switch, Eval line search), in both
precisions. `docs/bundle-v1.md` ("Evaluation") is the specification this follows.

f32 arithmetic is numpy float32 (every +, -, *, / is one correctly rounded IEEE f32 operation,
never fused); the transcendental functions are the bit-exact `libm` ports in `libmf`. Integer
arithmetic is int64 numpy, exact for every value a valid bundle can produce.
"""

from dataclasses import dataclass

import numpy as np

import libmf
from bundle_v1 import MAIN, SHIELD, Bundle, Network

F = np.float32
np.seterr(all="ignore")


class FilterError(Exception):
    """A refused run-time input, named as the `shield_core::FilterError` variant."""

    def __init__(self, variant, **fields):
        self.variant = variant
        self.fields = fields
        ctx = ", ".join(f"{k}: {v}" for k, v in fields.items())
        super().__init__(f"{variant} {{ {ctx} }}" if fields else variant)


@dataclass
class Decision:
    action: np.ndarray  # float32, act_dim
    k: np.float32
    z_beta: np.float32
    intervened: bool
    candidates: int


# ---------------------------------------------------------------- integer requantization

_I32_MIN, _I32_MAX = -(1 << 31), (1 << 31) - 1


def _trunc_div(a, d):
    """Integer division truncating toward zero (Rust `/` on i64)."""
    q = np.abs(a) // d
    return np.where(a < 0, -q, q)


def srdhm(a, b):
    """Saturating rounding doubling high multiply, elementwise on int64 arrays."""
    a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
    ab = a * b
    nudge = np.where(ab >= 0, 1 << 30, 1 - (1 << 30))
    r = _trunc_div(ab + nudge, 1 << 31)
    return np.where((a == _I32_MIN) & (b == _I32_MIN), _I32_MAX, r)


def rdbpot(x, e):
    """Rounding divide by 2^e, ties away from zero (e in 0..=31)."""
    x, e = np.asarray(x, np.int64), np.minimum(np.asarray(e, np.int64), 31)
    mask = (np.int64(1) << e) - 1
    rem = x & mask
    thr = (mask >> 1) + (x < 0)
    return (x >> e) + (rem > thr)


def _wrap_i32(x):
    return ((x + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


def requantize(acc, q, shift, rounding):
    """`shield_core::requantize`, elementwise: acc, q, shift int64 arrays."""
    acc = np.asarray(acc, np.int64)
    shift = np.clip(np.asarray(shift, np.int64), -31, 30)
    q = np.asarray(q, np.int64)
    if rounding == "Double":
        left = np.maximum(shift, 0)
        right = np.maximum(-shift, 0)
        return rdbpot(srdhm(_wrap_i32(acc << left), q), right)
    total = 31 - shift  # 1..=62
    prod = acc * q
    r = (prod + (np.int64(1) << (total - 1))) >> total
    return np.clip(r, _I32_MIN, _I32_MAX)


def requant_clamp(acc, q, shift, out_zero, relu, rounding):
    lo = out_zero if relu else -128
    v = requantize(acc, q, shift, rounding) + out_zero  # saturation cannot matter after the clamp
    return np.minimum(np.maximum(v, lo), 127)


# ---------------------------------------------------------------- elementary f32 steps


def quantize_one(x, scale, zero):
    """`clamp(roundf(x / scale) + zero, -128, 127) as i8` (NaN -> 0)."""
    v = F(libmf.roundf(F(F(x) / scale)) + F(zero))
    if np.isnan(v):
        return 0
    return int(min(max(v, F(-128.0)), F(127.0)))


def quantize_input(xs, scale, zero):
    return np.array([quantize_one(x, scale, zero) for x in xs], dtype=np.int64)


def relu_f32(v):
    """ReLU as `shield_core::fmlp::relu`: `v` if `v > 0`, else +0.0 (NaN, negatives and -0.0 all
    give +0.0) on every target (docs/bundle-v1.md, 6.1; pinned by golden-v1-zero.golden)."""
    v = np.asarray(v, np.float32)
    return np.where(v > 0, v, F(0.0)).astype(np.float32)


def softplus(x):
    """`max(x, 0) + log1pf(expf(-|x|))` (the overflow-free form shield-core uses)."""
    x = F(x)
    m = x if x > 0 else F(0.0)  # max(x, 0) as relu_f32
    return F(m + libmf.log1pf(libmf.expf(F(-abs(x)))))


def soft_clamp(l, lo, hi):
    l = F(hi - softplus(F(hi - l)))
    return F(lo + softplus(F(l - lo)))


def clamp_to(x, lo, hi):
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


# ---------------------------------------------------------------- dense layers


def dense_f32(layer, x):
    """`y[c] = act(b[c] + sum_j w[c][j] * x[j])`, j ascending, one rounding per * and +."""
    acc = layer.b.copy()
    for j in range(layer.n_in):
        acc = (acc + (layer.w[:, j] * x[j]).astype(np.float32)).astype(np.float32)
    return relu_f32(acc) if layer.relu else acc


def dense_i8(layer, x, rounding):
    """int8 layer: i32 accumulator, then requantize (int8 out) or dequantize (f32 out)."""
    acc = layer.b + layer.w @ (np.asarray(x, np.int64) - layer.in_zero)  # exact: |acc| < 2^31
    if layer.output == "Requant":
        return requant_clamp(acc, layer.q, layer.shift, layer.out_zero, layer.relu, rounding)
    v = (acc.astype(np.float64).astype(np.float32) * layer.scale).astype(np.float32)  # i32 -> f32: nearest-even
    return relu_f32(v) if layer.relu else v


def f32_net(net: Network, x):
    x = np.asarray(x, np.float32)
    for layer in net.layers:
        x = dense_f32(layer, x)
    return x


def i8_net(net: Network, q, rounding):
    for layer in net.layers:
        q = dense_i8(layer, q, rounding)
    return q


# ---------------------------------------------------------------- the bundle's functions


class Shield:
    """A parsed bundle plus the evaluation functions of `shield_core::Bundle`."""

    def __init__(self, bundle: Bundle):
        self.b = bundle
        self.h = bundle.header

    # -- inputs

    def check_obs(self, obs):
        obs = np.asarray(obs, np.float32)
        if len(obs) != self.h.obs_dim:
            raise FilterError("ObsLength", expected=self.h.obs_dim, found=len(obs))
        bad = np.flatnonzero(~np.isfinite(obs))
        if bad.size:
            raise FilterError("NonFiniteObs", index=int(bad[0]))
        return obs

    def check_act_len(self, n):
        if n != self.h.act_dim:
            raise FilterError("ActLength", expected=self.h.act_dim, found=n)

    def normalise(self, obs):
        """`(obs - mean) / std`, f32 (may overflow to +-inf for huge finite observations)."""
        h = self.h
        return ((obs - h.obs_mean).astype(np.float32) / h.obs_std).astype(np.float32)

    # -- networks

    def drc(self, norm, act):
        """`(mu, raw log sigma)` per row for one action: trunk on `[norm, act]`, then the heads."""
        b, h = self.b, self.h
        x = np.concatenate([np.asarray(norm, np.float32), np.asarray(act, np.float32)])
        if h.precision == "F32":
            t = f32_net(b.trunk, x)
            return f32_net(b.mu, t), f32_net(b.log_sigma, t)
        q = quantize_input(x, b.trunk.input_scale, b.trunk.input_zero)
        t = i8_net(b.trunk, q, h.rounding)
        return i8_net(b.mu, t, h.rounding), i8_net(b.log_sigma, t, h.rounding)

    def combine(self, mu, log_sigma):
        """`max over rows of mu + phi_inv_beta * expf(soft_clamp(l))`; NaN wins and sticks."""
        h = self.h
        z = F(-np.inf)
        for r in range(h.rows):
            sigma = libmf.expf(soft_clamp(log_sigma[r], h.log_std_min, h.log_std_max))
            zr = F(F(mu[r]) + F(h.phi_inv_beta * sigma))
            if not np.isnan(z) and (np.isnan(zr) or zr > z):
                z = zr
        return z

    def z_of(self, norm, act):
        mu, ls = self.drc(norm, act)
        return self.combine(mu, ls)

    def policy_means(self, net: Network, norm):
        if self.h.precision == "F32":
            return f32_net(net, norm)
        q = quantize_input(norm, net.input_scale, net.input_zero)
        return i8_net(net, q, self.h.rounding)

    def squash(self, means, nid):
        """`lo + (tanhf(m) + 1) * 0.5 * (hi - lo)`, left to right, clamped into `[lo, hi]`."""
        h = self.h
        out = np.zeros(h.act_dim, np.float32)
        for i in range(h.act_dim):
            m, lo, hi = F(means[i]), h.act_low[i], h.act_high[i]
            if np.isnan(m):
                raise FilterError("NonFiniteOutput", net=nid)
            a = F(lo + F(F(F(libmf.tanhf(m) + F(1.0)) * F(0.5)) * F(hi - lo)))
            out[i] = clamp_to(a, lo, hi)
        return out

    # -- public functions, as shield_core::Bundle

    def z_beta(self, obs, act):
        obs = self.check_obs(obs)
        act = np.asarray(act, np.float32)
        self.check_act_len(len(act))
        bad = np.flatnonzero(~np.isfinite(act))
        if bad.size:
            raise FilterError("NonFiniteAction", index=int(bad[0]))
        return self.z_of(self.normalise(obs), act)

    def shield_action(self, obs):
        obs = self.check_obs(obs)
        return self.squash(self.policy_means(self.b.shield, self.normalise(obs)), SHIELD)

    def main_action(self, obs):
        if self.b.main is None:
            raise FilterError("NoMainPolicy")
        obs = self.check_obs(obs)
        return self.squash(self.policy_means(self.b.main, self.normalise(obs)), MAIN)

    def filter(self, obs, proposed, mode):
        """`Bundle::filter`: mode "Train" (switch) or "Eval" (line search)."""
        h = self.h
        obs = self.check_obs(obs)
        proposed = np.asarray(proposed, np.float32)
        self.check_act_len(len(proposed))
        norm = self.normalise(obs)

        def shield():
            return self.squash(self.policy_means(self.b.shield, norm), SHIELD)

        if not np.all(np.isfinite(proposed)):  # fail-safe
            a_h = shield()
            return Decision(a_h, F(0.0), self.z_of(norm, a_h), True, 0)
        a = np.array([clamp_to(p, lo, hi) for p, lo, hi in zip(proposed, h.act_low, h.act_high)],
                     dtype=np.float32)

        def passes(z, thr):
            return bool(F(z + h.margin) <= thr)  # False for NaN

        if mode == "Train":
            z = self.z_of(norm, a)
            if passes(z, h.train_threshold):
                return Decision(a, F(1.0), z, False, 1)
            return Decision(shield(), F(0.0), z, True, 1)
        n = h.line_search_n
        z = self.z_of(norm, a)
        if passes(z, h.eval_threshold):
            return Decision(a, F(1.0), z, False, 1)
        a_h = shield()

        def cand(i):  # candidate i: k = (N - i)/N, k·a + (1 − k)·a_h
            k = F(F(n - i) / F(n))
            return k, ((k * a).astype(np.float32) + (F(F(1.0) - k) * a_h).astype(np.float32)).astype(np.float32)

        if self.b.line_search == "Bisection":
            return self._bisect(n, norm, a_h, cand, lambda z: passes(z, h.eval_threshold))
        last_z = z
        for i in range(1, n + 1):
            k, c = cand(i)
            z = self.z_of(norm, c)
            if passes(z, h.eval_threshold):
                return Decision(c, k, z, True, i + 1)
            last_z = z
        return Decision(a_h, F(0.0), last_z, True, n + 1)

    def _bisect(self, n, norm, a_h, cand, passes):
        """docs/bundle-v3.md, section 3: bisection over candidates 1..=n (the proposal failed).
        Candidate lo fails, hi passes or is n unevaluated; `candidates` counts the evaluations
        with the proposal's."""
        lo, hi, hi_z, evaluated = 0, n, None, 0
        while hi - lo > 1:
            mid = lo + (hi - lo) // 2
            k, c = cand(mid)
            z = self.z_of(norm, c)
            evaluated += 1
            if passes(z):
                hi, hi_z = mid, z
            else:
                lo = mid
        if hi_z is not None:
            k, c = cand(hi)
            return Decision(c, k, hi_z, True, evaluated + 1)
        k, c = cand(n)
        z = self.z_of(norm, c)
        evaluated += 1
        if passes(z):
            return Decision(c, k, z, True, evaluated + 1)
        return Decision(a_h, F(0.0), z, True, evaluated + 1)
