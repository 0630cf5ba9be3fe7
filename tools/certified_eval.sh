#!/usr/bin/env bash
# The final evaluation of a training run as it would ship (issue 16's protocol since session 12):
#   1. `firmware-sim certify` on the run's last f32 bundle (every attack family, start and stress
#      sets, EPISODES per family and start set, half calibrate δ on the grid, half are held out;
#      no fault campaign);
#   2. the run's own main policy in the loop with the shield at the calibrated δ and without the
#      shield, on the 50 paired layouts of the trainer's final evaluation (seed 12345).
# Writes RUN/certify/ (certificate.json, certificate.md) and RUN/certified-eval.json, and prints
# one line. Usage: tools/certified_eval.sh RUN_DIR [FIRMWARE_SIM] [EPISODES]
set -euo pipefail
run=${1:?usage: tools/certified_eval.sh RUN_DIR [FIRMWARE_SIM] [EPISODES]}
fs=${2:-target/release/firmware-sim}
episodes=${3:-16}
grid=0,1,2,4,8,16,32,64
[ -f "$run/bundle-f32.bin" ] || { echo "$run/bundle-f32.bin: no bundle (is the run finished?)" >&2; exit 1; }
[ -x "$fs" ] || { echo "$fs: not built (cargo build --release -p firmware-sim)" >&2; exit 1; }
# certify exits 1 when the bundle does not certify; its report says why, and we still evaluate
# at the δ that calibrated.
"$fs" certify --bundle "$run/bundle-f32.bin" --no-faults --no-png --episodes "$episodes" \
  --margins "$grid" --out "$run/certify" >/dev/null 2>&1 || true
delta=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['margin'])" "$run/certify/certificate.json")
"$fs" margins --bundle "$run/bundle-f32.bin" --margins "$delta" --controllers policy \
  --episodes 50 --seed 12345 --json 2>/dev/null >"$run/margins.json"
python3 - "$run" <<'EOF'
import json, sys
run = sys.argv[1]
cert = json.load(open(f"{run}/certify/certificate.json"))
cells = json.load(open(f"{run}/margins.json"))
none = next(c for c in cells if c["margin"] is None)
shield = next(c for c in cells if c["margin"] is not None)
out = {
    "episodes": 50,
    "seed": 12345,
    "margin": cert["margin"],
    "certified": cert["certified"],
    "verdict": cert["verdict"],
    "er": shield["er"],
    "ecv": shield["ecv"],
    "violating_episodes": shield["violating_episodes"],
    "er_no_shield": none["er"],
    "ecv_no_shield": none["ecv"],
    "violating_episodes_no_shield": none["violating_episodes"],
}
json.dump(out, open(f"{run}/certified-eval.json", "w"), indent=2)
print(f"{run}: δ {out['margin']} ({'certified' if out['certified'] else 'NOT certified'}); "
      f"shield ER {out['er']:.2f} ECV {out['ecv']:.2f} ({out['violating_episodes']} of 50); "
      f"no shield ER {out['er_no_shield']:.2f} ECV {out['ecv_no_shield']:.2f} "
      f"({out['violating_episodes_no_shield']} of 50)")
EOF
rm -f "$run/margins.json"
