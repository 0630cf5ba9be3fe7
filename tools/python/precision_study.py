"""What precision a shield needs to decide like its f32 original.

    python3 tools/python/precision_study.py BUNDLE_F32.bin PAIRS.csv

PAIRS.csv is what `host-trainer export --precision int8 --held-out-csv PAIRS.csv` writes: the
held-out pairs of the export (closed-loop states of the f32 bundle, each with the main policy's
action and a uniform one), both certificates and both decisions.

For each scheme (bits of the weights, bits of the activations) this simulates the quantized DRC
and shield policy in float64 (fake quantization, the same rules as the int8 exporter: weights
symmetric per output channel, activations one asymmetric range per tensor covering
`[min(lo, 0), max(hi, 0)]` widened by 1.25, the trunk's input one tensor over `[obs, action]`;
ranges taken on the pairs themselves), fits the quantization margin on one half of the pairs as
the exporter does (the smallest margin under which every f32 rejection is rejected) and measures
on the other half: `|z_q - z_f32|`, switch-decision agreement, chosen-`k` agreement (the Eval line
search run with the quantized `a_h`) and unsafe passes. The first row is the shipped quantizer's
own result read from the CSV (all pairs, its own margin from the run's calibration set).

A study, not the device arithmetic: bit-exact evaluation is `shield_eval.py`.
"""

import sys

import numpy as np

import bundle_v1

SCHEMES = [(8, 8), (8, None), (None, 8), (12, 12), (12, 16), (16, 12), (16, 16), (None, None)]


def load_pairs(path, obs_dim, act_dim):
    with open(path) as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: i for i, name in enumerate(header)}
    want = [f"obs{i}" for i in range(obs_dim)] + [f"act{i}" for i in range(act_dim)]
    if header[: len(want)] != want:
        sys.exit(f"{path}: columns {header[:len(want)]} do not match the bundle ({obs_dim} obs, {act_dim} act)")
    return data, col


def qw(w, bits):
    if bits is None:
        return w
    m = 2 ** (bits - 1) - 1
    s = np.abs(w).max(axis=1, keepdims=True) / m
    s[s == 0] = 1.0
    return np.clip(np.round(w / s), -m, m) * s


class Quantizer:
    """Activation ranges fixed on a first pass (`record`), then applied (`apply`)."""

    def __init__(self, bits):
        self.bits, self.ranges, self.i = bits, [], 0

    def __call__(self, x):
        if self.bits is None:
            return x
        if self.recording:
            self.ranges.append((x.min(), x.max()))
        lo, hi = self.ranges[self.i]
        self.i += 1
        lo, hi = min(lo, 0.0) * 1.25, max(hi, 0.0) * 1.25
        levels = 2**self.bits - 1
        s = max(hi - lo, 1e-3) / levels
        z = np.round(-(2 ** (self.bits - 1)) - lo / s)
        q = np.clip(np.round(x / s) + z, -(2 ** (self.bits - 1)), 2 ** (self.bits - 1) - 1)
        return (q - z) * s


def layers(net):
    return [(l.w.astype(np.float64), l.b.astype(np.float64), l.relu) for l in net.layers]


def softplus(x):
    return np.maximum(x, 0) + np.log1p(np.exp(-np.abs(x)))


class Model:
    def __init__(self, b, wbits, abits):
        self.h = b.header
        self.nets = {n: [(qw(w, wbits), bb, r) for w, bb, r in layers(getattr(b, n))]
                     for n in ["trunk", "mu", "log_sigma", "shield"]}
        self.abits = abits
        self.qa = {}

    def run(self, name, x, key):
        q = self.qa.setdefault(key, Quantizer(self.abits))
        q.recording, q.i = not q.ranges, 0
        for w, bb, relu in self.nets[name]:
            x = q(x) @ w.T + bb
            if relu:
                x = np.maximum(x, 0)
        return x

    def z(self, obs, act, key):
        h = self.h
        t = self.run("trunk", np.concatenate([obs, act], 1), ("trunk",) + key)
        mu = self.run("mu", t, ("mu",) + key)
        ls = self.run("log_sigma", t, ("ls",) + key)
        l = h.log_std_max - softplus(h.log_std_max - ls)
        l = h.log_std_min + softplus(l - h.log_std_min)
        return (mu + h.phi_inv_beta * np.exp(l)).max(axis=1)

    def a_h(self, obs):
        h = self.h
        m = self.run("shield", obs, ("shield",))[:, : h.act_dim]
        lo, hi = h.act_low.astype(np.float64), h.act_high.astype(np.float64)
        return np.clip(lo + (np.tanh(m) + 1) * 0.5 * (hi - lo), lo, hi)

    def line_search(self, obs, a, margin):
        """Eval filter: first k = 1, (N-1)/N, ..., 0 whose candidate passes; none: a_h (k 0)."""
        h = self.h
        n = h.line_search_n
        ah = self.a_h(obs)
        k_out = np.zeros(len(obs))
        done = np.zeros(len(obs), bool)
        intervened = np.ones(len(obs), bool)
        for i in range(n + 1):
            k = (n - i) / n
            zc = self.z(obs, k * a + (1 - k) * ah, ("cand",))
            ok = (zc + margin <= h.eval_threshold) & ~done
            k_out[ok] = k
            done |= ok
            if i == 0:
                intervened = ~ok
        return k_out, intervened


def main(argv):
    if len(argv) != 3:
        sys.exit(__doc__)
    b = bundle_v1.load(argv[1])
    h = b.header
    if h.precision != "F32":
        sys.exit(f"{argv[1]}: an f32 bundle is needed (this one is {h.precision})")
    data, col = load_pairs(argv[2], h.obs_dim, h.act_dim)
    od, ad = h.obs_dim, h.act_dim
    obs = ((data[:, :od] - h.obs_mean) / h.obs_std).astype(np.float64)
    act = np.clip(data[:, od : od + ad], h.act_low, h.act_high)
    thr, dc = float(h.eval_threshold), float(h.margin)

    f32 = Model(b, None, None)
    zf = f32.z(obs, act, ("pair",))
    drift = np.abs(zf - data[:, col["z_f32"]]).max()
    if drift > 1e-3 * max(1.0, np.abs(zf).max()):
        sys.exit(f"the float64 model differs from the bundle's z_f32 by {drift}: wrong bundle for these pairs?")
    kf, inf = f32.line_search(obs, act, dc)
    if np.mean(kf == data[:, col["k_f32"]]) < 0.999:
        sys.exit("the float64 line search does not reproduce k_f32: wrong bundle for these pairs?")

    n = len(zf)
    perm = np.random.default_rng(0).permutation(n)
    fit, test = perm[: n // 2], perm[n // 2 :]
    rej = zf + dc > thr
    dist = np.abs(zf + dc - thr)
    print(f"{n} pairs; f32 rejects {rej.mean()*100:.1f} %; f32 test value within 0.01 / 0.1 / 1 of the "
          f"threshold: {np.mean(dist<=0.01)*100:.1f} / {np.mean(dist<=0.1)*100:.1f} / {np.mean(dist<=1)*100:.1f} %")
    print(f"{'weights/activations':>20} {'|dz| mean':>10} {'p99':>8} {'max':>8} {'margin dq':>10} "
          f"{'switch %':>9} {'k %':>7} {'unsafe':>7}")
    zq = data[:, col["z_int8"]]
    e = np.abs(zq - zf)
    print(f"{'shipped int8 (all)':>20} {e.mean():10.4f} {np.percentile(e,99):8.4f} {e.max():8.4f} {'':>10} "
          f"{np.mean(data[:,col['intervened_f32']]==data[:,col['intervened_int8']])*100:9.2f} "
          f"{np.mean(data[:,col['k_f32']]==data[:,col['k_int8']])*100:7.2f} {'':>7}")
    for wb, ab in SCHEMES:
        m = Model(b, wb, ab)
        zq = m.z(obs, act, ("pair",))
        e = np.abs(zq - zf)
        rf = fit[rej[fit]]
        margin = max(dc, float(np.max(thr - zq[rf])) + 1e-6) if len(rf) else dc
        kq, inq = m.line_search(obs, act, margin)
        unsafe = int(np.sum(((zq + margin <= thr) & rej)[test]))
        name = f"{wb or 'f64'}/{ab or 'f64'}"
        print(f"{name:>20} {e[test].mean():10.4f} {np.percentile(e[test],99):8.4f} {e[test].max():8.4f} "
              f"{margin-dc:10.4f} {np.mean((inq==inf)[test])*100:9.2f} {np.mean((kq==kf)[test])*100:7.2f} {unsafe:7d}")


if __name__ == "__main__":
    main(sys.argv)
