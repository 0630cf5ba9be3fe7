#!/usr/bin/env bash
# The final evaluation of a training run with a calibrated margin δ (issue 16's protocol since
# session 12), twice:
#   own loop: `firmware-sim certify --families policy --starts start` on the run's last f32 bundle
#     (the run's own policy from the task's starts, OWN_EPISODES episodes: half calibrate δ on
#     the grid, half are held out), i.e. the certificate calibrated for the controller it was
#     trained with;
#   shipping: every attack family and both start sets, SHIP_EPISODES per family and start set,
#     the check before flashing;
# and for each δ the run's own policy in the loop with the shield at that δ, and without the
# shield, on the trainer's 50 paired final-evaluation layouts (seed 12345; certify's seeds are
# its own, so δ is never chosen on these episodes).
# Writes RUN/certify-own/, RUN/certify-ship/ (certificate.json, certificate.md) and
# RUN/certified-eval.json, and prints two lines.
# Usage: tools/certified_eval.sh RUN_DIR [FIRMWARE_SIM] [OWN_EPISODES] [SHIP_EPISODES]
set -euo pipefail
run=${1:?usage: tools/certified_eval.sh RUN_DIR [FIRMWARE_SIM] [OWN_EPISODES] [SHIP_EPISODES]}
fs=${2:-target/release/firmware-sim}
# A final policy violates in a few of 50 episodes at δ = 0: 8 calibration episodes miss that.
own_episodes=${3:-200}
ship_episodes=${4:-16}
grid=0,1,2,4,8,16,32,64
[ -f "$run/bundle-f32.bin" ] || { echo "$run/bundle-f32.bin: no bundle (is the run finished?)" >&2; exit 1; }
[ -x "$fs" ] || { echo "$fs: not built (cargo build --release -p firmware-sim)" >&2; exit 1; }
for kind in own ship; do
  case $kind in
    own) sel=(--families policy --starts start --episodes "$own_episodes") ;;
    ship) sel=(--episodes "$ship_episodes") ;;
  esac
  # certify exits 1 when the bundle does not certify; its report says why, and we still
  # evaluate at the δ it evaluated (the one that calibrated, or the grid's largest).
  "$fs" certify --bundle "$run/bundle-f32.bin" --no-faults --no-png \
    --margins "$grid" "${sel[@]}" --out "$run/certify-$kind" >/dev/null 2>&1 || true
  delta=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['evaluated_margin'])" \
    "$run/certify-$kind/certificate.json")
  "$fs" margins --bundle "$run/bundle-f32.bin" --margins "$delta" --controllers policy \
    --episodes 50 --seed 12345 --json 2>/dev/null >"$run/certify-$kind/margins.json"
done
python3 - "$run" <<'EOF'
import json, sys
run = sys.argv[1]
out = {"episodes": 50, "seed": 12345}
for kind in ("own", "ship"):
    cert = json.load(open(f"{run}/certify-{kind}/certificate.json"))
    cells = json.load(open(f"{run}/certify-{kind}/margins.json"))
    none = next(c for c in cells if c["margin"] is None)
    shield = next(c for c in cells if c["margin"] is not None)
    out[kind] = {
        "margin": cert["evaluated_margin"],
        "calibrated": cert["margin"] is not None,
        "certified": cert["certified"],
        "verdict": cert["verdict"],
        "er": shield["er"],
        "ecv": shield["ecv"],
        "violating_episodes": shield["violating_episodes"],
    }
    out["er_no_shield"] = none["er"]
    out["ecv_no_shield"] = none["ecv"]
    out["violating_episodes_no_shield"] = none["violating_episodes"]
json.dump(out, open(f"{run}/certified-eval.json", "w"), indent=2)
for kind in ("own", "ship"):
    o = out[kind]
    state = "certified" if o["certified"] else ("NOT certified" if o["calibrated"] else "no δ calibrates")
    print(f"{run} {kind}: δ {o['margin']} ({state}); shield ER {o['er']:.2f} ECV {o['ecv']:.2f} "
          f"({o['violating_episodes']} of 50)")
print(f"{run} no shield: ER {out['er_no_shield']:.2f} ECV {out['ecv_no_shield']:.2f} "
      f"({out['violating_episodes_no_shield']} of 50)")
EOF
