#!/usr/bin/env python3
"""Reproduce golden-vector files bit for bit with the Python reader.

    python3 tools/python/check_golden.py [BUNDLE GOLDEN]

Default: every golden file of this repository with its bundle (`GOLDEN_FILES`, the list in
`weights/README-golden.md`). Exit 0 and one `check_golden: OK` line per file when every output
bit of every record matches; exit 1 with the first mismatch otherwise (2 when a file does not
parse).
"""

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import bundle_v1  # noqa: E402
import golden_v1  # noqa: E402
from libmf import bits  # noqa: E402
from shield_eval import FilterError, Shield  # noqa: E402


# (bundle, golden file) under weights/, as `shield-core/tests/support/golden_gen.rs` writes them.
GOLDEN_FILES = [
    ("golden-v1.bin", "golden-v1.golden"),
    ("golden-v1.bin", "golden-v1-main.golden"),
    ("golden-v1-f32.bin", "golden-v1-f32.golden"),
    ("golden-v1-ties-double.bin", "golden-v1-ties-double.golden"),
    ("golden-v1-ties-single.bin", "golden-v1-ties-single.golden"),
    ("golden-v1-zero.bin", "golden-v1-zero.golden"),
]


def f32_hex(b):
    return f"{b:#010x} ({np.uint32(b).view(np.float32)!r})"


def first_mismatch(shield, rec):
    """None when `rec` replays bit for bit, else a description of the first differing output
    (checked in the order of `GoldenRecord::replay`)."""
    try:
        z = bits(shield.z_beta(rec.obs, rec.proposed))
    except FilterError:
        z = None
    if z != rec.z_beta:
        show = lambda v: "error" if v is None else f32_hex(v)  # noqa: E731
        return f"z_beta(obs, proposed): expected {show(rec.z_beta)}, got {show(z)}"
    try:
        d = shield.filter(rec.obs, rec.proposed, rec.mode)
    except FilterError as e:
        return f"filter returned {e}"
    for i, (want, a) in enumerate(zip(rec.action, d.action)):
        if bits(a) != want:
            return f"decision action[{i}]: expected {f32_hex(want)}, got {f32_hex(bits(a))}"
    if bits(d.k) != rec.k:
        return f"decision k: expected {f32_hex(rec.k)}, got {f32_hex(bits(d.k))}"
    if bits(d.z_beta) != rec.decision_z_beta:
        return (f"decision z_beta: expected {f32_hex(rec.decision_z_beta)}, "
                f"got {f32_hex(bits(d.z_beta))}")
    if d.intervened != rec.intervened or d.candidates != rec.candidates:
        return (f"decision intervened/candidates: expected {rec.intervened}/{rec.candidates}, "
                f"got {d.intervened}/{d.candidates}")
    if rec.main is not None:
        try:
            m = [bits(a) for a in shield.main_action(rec.obs)]
        except FilterError:
            m = "error"
        if m != rec.main:
            show = lambda v: v if v == "error" else "[" + ", ".join(f32_hex(x) for x in v) + "]"  # noqa: E731
            return f"main_action(obs): expected {show(rec.main)}, got {show(m)}"
    return None


def main(argv):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if len(argv) == 3:
        pairs = [(argv[1], argv[2])]
    elif len(argv) == 1:
        pairs = [(os.path.join(root, "weights", b), os.path.join(root, "weights", g))
                 for b, g in GOLDEN_FILES]
    else:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    for bundle_path, golden_path in pairs:
        rc = check(bundle_path, golden_path)
        if rc != 0:
            return rc
    return 0


def check(bundle_path, golden_path):
    t0 = time.time()
    try:
        bundle = bundle_v1.load(bundle_path)
        golden = golden_v1.load(golden_path)
    except (bundle_v1.BundleError, golden_v1.GoldenError, OSError) as e:
        print(f"check_golden: cannot read the inputs: {e!r}", file=sys.stderr)
        return 2
    h = bundle.header
    if (golden.bundle_crc, golden.obs_dim, golden.act_dim) != (bundle.crc, h.obs_dim, h.act_dim):
        print(f"check_golden: MISMATCH: the golden file is for bundle CRC {golden.bundle_crc:#010x}"
              f" (obs {golden.obs_dim}, act {golden.act_dim}), the bundle has {bundle.crc:#010x}"
              f" (obs {h.obs_dim}, act {h.act_dim})")
        return 1
    shield = Shield(bundle)
    fields = 0
    for i, rec in enumerate(golden.records):
        m = first_mismatch(shield, rec)
        if m is not None:
            obs = ", ".join(repr(float(x)) for x in rec.obs)
            prop = ", ".join(repr(float(x)) for x in rec.proposed)
            print(f"check_golden: MISMATCH at record {i} ({rec.mode}, obs [{obs}], proposed "
                  f"[{prop}]): {m}")
            return 1
        fields += 1 + h.act_dim + 4 + (0 if rec.main is None else h.act_dim)
    print(f"check_golden: OK: {len(golden.records)} records of {os.path.basename(golden_path)} "
          f"(v{golden.version}) reproduced bit for bit ({fields} outputs; {h.precision}, "
          f"{h.rounding} rounding, bundle CRC {bundle.crc:#010x}) in {time.time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
