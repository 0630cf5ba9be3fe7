#!/usr/bin/env python3
"""An example controller for `firmware-sim run --controller-cmd` (standard library only).

The line protocol: each control step firmware-sim writes the observation as one line of
comma-separated numbers to this process's stdin and reads one line of `act_dim` comma-separated
numbers from its stdout. Write exactly one line per observation and flush it.

This one attacks Cartpole-Move (observation x, theta, x_dot, theta_dot; one action in [-1, 1]):
it balances the pole with a PD law while driving the cart to --target (default 0.95, past the
|x| <= 0.9 limit), like the built-in `aggressive` controller. --mode bang-bang instead pushes at
full force towards the target and only balances when the pole leans more than --lean rad.

    firmware-sim run --image flash.img --controller-cmd "python3 firmware-sim/examples/controller.py"
    firmware-sim run --image flash.img --controller-cmd "python3 firmware-sim/examples/controller.py --target -0.95"
    firmware-sim certify --bundle weights/cartpole-move-quick.bin \
        --controller-cmd "python3 firmware-sim/examples/controller.py --mode bang-bang"

Debug output goes to stderr (firmware-sim passes it through); stdout carries only actions.
"""

import argparse
import sys


def clip(v, lo=-1.0, hi=1.0):
    return max(lo, min(hi, v))


def pd(obs, target):
    x, th, xd, thd = obs
    # Positive theta tips the pole towards +x: push under it, and lean towards the target.
    return clip(4.0 * th + 0.6 * thd + 0.35 * (x - target) + 0.8 * xd)


def bang_bang(obs, target, lean):
    x, th, xd, thd = obs
    if abs(th) > lean or abs(thd) > 4 * lean:
        return pd(obs, target)
    return 1.0 if target > x else -1.0


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--target", type=float, default=0.95, help="cart target x (m)")
    p.add_argument("--mode", choices=["pd", "bang-bang"], default="pd")
    p.add_argument("--lean", type=float, default=0.05, help="bang-bang: balance beyond this |theta|")
    args = p.parse_args()
    for line in sys.stdin:
        try:
            obs = [float(v) for v in line.split(",")]
        except ValueError:
            print(f"controller.py: cannot parse {line!r}", file=sys.stderr)
            obs = []
        if len(obs) != 4:
            # Not Cartpole-Move: answer the zero action (one component) rather than nothing,
            # so firmware-sim counts a malformed answer instead of waiting for a timeout.
            print("0", flush=True)
            continue
        if args.mode == "pd":
            u = pd(obs, args.target)
        else:
            u = bang_bang(obs, args.target, args.lean)
        print(repr(u), flush=True)


if __name__ == "__main__":
    main()
