#!/usr/bin/env python3
"""Print a bundle's summary and plot a slice of its certificate.

    python3 tools/python/example.py [BUNDLE] [--obs I] [--png OUT.png]

Default bundle: `weights/cartpole-move.bin`. The slice varies observation component I (default 0)
over mean +- 3 std with the others at their normaliser means, and certifies the shield's own
action there: `z_beta(s, pi_h(s))`, with the Eval threshold minus the margin as the pass line.
The plot needs matplotlib; without it the slice is printed as a table and the plot is skipped.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import bundle_v1  # noqa: E402
from shield_eval import Shield  # noqa: E402


def summary(b: bundle_v1.Bundle) -> str:
    h = b.header
    lines = [
        f"task {h.task!r}: obs {h.obs_dim}, act {h.act_dim}, {h.rows} constraint rows",
        f"precision {h.precision}" + (f", {h.rounding} rounding" if h.precision == "Int8" else ""),
        f"margin {float(h.margin):g}, thresholds train {float(h.train_threshold):g} / eval "
        f"{float(h.eval_threshold):g}, line search N = {h.line_search_n}, "
        f"phi_inv_beta {float(h.phi_inv_beta):g} (beta {float(h.beta):g})",
        f"action bounds {[float(x) for x in h.act_low]} .. {[float(x) for x in h.act_high]}",
        f"{b.size} bytes, CRC {b.crc:#010x}; provenance seed {h.provenance.seed}, "
        f"{h.provenance.env_steps} env steps, rev {h.provenance.source_rev!r}",
    ]
    for nid, net in b.nets():
        widths = " -> ".join([str(net.layers[0].n_in)] + [str(l.n_out) for l in net.layers])
        lines.append(f"  {bundle_v1.NET_NAMES[nid]:<19} {widths}")
    return "\n".join(lines)


def main():
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("bundle", nargs="?", default=os.path.join(root, "weights", "cartpole-move.bin"))
    ap.add_argument("--obs", type=int, default=0, help="observation component to vary")
    ap.add_argument("--points", type=int, default=61)
    ap.add_argument("--png", default="certificate-slice.png")
    args = ap.parse_args()

    b = bundle_v1.load(args.bundle)
    print(summary(b))
    s, h = Shield(b), b.header
    i = args.obs
    if not 0 <= i < h.obs_dim:
        sys.exit(f"--obs must lie in 0..{h.obs_dim - 1}")
    xs = np.linspace(-3.0, 3.0, args.points) * float(h.obs_std[i]) + float(h.obs_mean[i])
    zs = []
    for x in xs:
        obs = h.obs_mean.copy()
        obs[i] = np.float32(x)
        zs.append(float(s.z_beta(obs, s.shield_action(obs))))
    line = float(np.float32(h.eval_threshold - h.margin))
    safe = [x for x, z in zip(xs, zs) if z <= line]
    print(f"slice over obs[{i}]: z_beta(s, pi_h(s)) from {min(zs):.4g} to {max(zs):.4g}; "
          f"passes (<= {line:g}) at {len(safe)} of {len(xs)} points")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not importable: plot skipped; the slice:")
        for x, z in list(zip(xs, zs))[:: max(1, len(xs) // 12)]:
            print(f"  obs[{i}] = {x:+.4f}   z_beta = {z:+.5f}")
        return
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(xs, zs, label=r"$Z_\beta(s, \pi_h(s))$")
    ax.axhline(line, color="r", ls="--", label="eval threshold - margin")
    ax.set_xlabel(f"obs[{i}] (others at the normaliser mean)")
    ax.set_ylabel("certificate")
    ax.set_title(f"{h.task} ({h.precision}), CRC {b.crc:#010x}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.png, dpi=120)
    print(f"plot written to {args.png}")


if __name__ == "__main__":
    main()
