"""Print a bundle's format version, line-search rule (format v3, docs/bundle-v3.md) and fault
policy (format v2, docs/bundle-v2.md) as JSON.

    python3 tools/python/fault_policy.py weights/cartpole-move.bin

Floats are printed as their f32 bit patterns (hex), so a comparison with shield-core is exact.
Exit 1 with the Rust error text when the bundle does not parse.
"""

import json
import sys

import numpy as np

import bundle_v1


def bits(xs):
    return [f"{int(np.float32(x).view(np.uint32)):08x}" for x in xs]


def main(argv):
    if len(argv) != 2:
        print("usage: fault_policy.py BUNDLE", file=sys.stderr)
        return 2
    try:
        b = bundle_v1.load(argv[1])
    except bundle_v1.BundleError as e:
        print(f"{argv[1]}: {e.variant}: {e.message()}")
        return 1
    f = b.faults
    out = {"version": b.version, "crc": f"{b.crc:#010x}", "line_search": b.line_search, "policy": None}
    if f is not None:
        out["policy"] = {
            "low": bits(f.low),
            "high": bits(f.high),
            "max_step": bits(f.max_step),
            "stuck_frames": f.stuck_frames,
            "repair": f.repair,
            "repair_frames": f.repair_frames,
            "answer": f.answer,
            "frames": f.frames,
            "safe_action": bits(f.safe_action),
            "predictor": None,
        }
        if f.answer == "Predict":
            coefficients = np.concatenate([f.a.ravel(), f.b.ravel(), f.c, f.tolerance])
            out["policy"]["predictor"] = {"knots": f.knots, "coefficients": bits(coefficients)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
