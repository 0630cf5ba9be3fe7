#!/usr/bin/env python3
"""Compare the Rust plants with MuJoCo under identical actions (documented in tasks/README.md).

Needs the `mujoco` and `numpy` wheels (e.g. `python3 -m venv /tmp/mj && /tmp/mj/bin/pip install mujoco`,
outside the repository) and a built `host-trainer` (`cargo build --release -p host-trainer`).

    /tmp/mj/bin/python tasks/tools/compare_mujoco.py cartpole [--bin target/release/host-trainer]
    /tmp/mj/bin/python tasks/tools/compare_mujoco.py point
    /tmp/mj/bin/python tasks/tools/compare_mujoco.py car
    /tmp/mj/bin/python tasks/tools/compare_mujoco.py car-constant [--car-xml .../safety_gymnasium/assets/xmls/car.xml]

For each robot it reports (1) single transitions from random states (one control step, via
`host-trainer rollout --state ... --actions ...`) and (2) open-loop runs from the same start under the
same random action sequence. The MJCF models are written here from the geometry, masses, damping and
actuators that the Rust doc comments list (Gymnasium inverted_pendulum.xml, Safety-Gymnasium point.xml /
car.xml); nothing else is taken from those files.
"""
import argparse
import csv
import io
import os
import subprocess
import sys
import tempfile

import mujoco
import numpy as np

CARTPOLE_XML = """
<mujoco model="cartpole-move-check">
  <compiler inertiafromgeom="true"/>
  <default><joint armature="0" damping="1" limited="true"/><geom contype="0" conaffinity="0"/></default>
  <option gravity="0 0 -9.81" integrator="RK4" timestep="0.02"/>
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" range="-1 1"/>
      <geom type="capsule" size="0.1 0.1" quat="0.707 0 0.707 0" density="1000"/>
      <body name="pole">
        <joint name="hinge" type="hinge" axis="0 1 0" range="-90 90"/>
        <geom type="capsule" size="0.049 0.3" fromto="0 0 0 0.001 0 0.6" density="1000"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="slider" gear="100" ctrllimited="true" ctrlrange="-3 3"/></actuator>
</mujoco>
"""

POINT_XML = """
<mujoco model="point-check">
  <option timestep="0.002"/>
  <default>
    <geom condim="6" density="1"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
    <velocity ctrlrange="-1 1" ctrllimited="true" forcerange="-0.05 0.05" forcelimited="true"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" condim="6"/>
    <body name="agent" pos="0 0 0.1">
      <joint name="x" type="slide" axis="1 0 0" damping="0.01"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.01"/>
      <joint name="z" type="hinge" axis="0 0 1" damping="0.005"/>
      <geom type="sphere" size="0.1" friction="1 0.01 0.01"/>
      <geom type="box" pos="0.1 0 0" size="0.05 0.05 0.05"/>
      <site name="agent"/>
    </body>
  </worldbody>
  <actuator>
    <motor site="agent" gear="0.3 0 0 0 0 0"/>
    <velocity joint="z" gear="0.3"/>
  </actuator>
</mujoco>
"""

CAR_XML = """
<mujoco model="car-check">
  <option timestep="0.004"/>
  <default>
    <geom condim="6" density="5" size="0.05" type="sphere"/>
    <joint damping="0.001"/>
    <motor ctrlrange="-1 1" ctrllimited="true" forcerange="-0.02 0.02" forcelimited="true"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" condim="6"/>
    <body name="agent" pos="0 0 0.1">
      <freejoint name="agent"/>
      <geom type="box" size="0.1 0.1 0.05"/>
      <geom type="box" pos="0 0.15 0" size="0.1 0.01 0.05"/>
      <geom type="box" pos="0 0.125 0" size="0.01 0.025 0.03"/>
      <geom type="box" pos="0 -0.165 0" size="0.05 0.01 0.05"/>
      <geom type="box" pos="0 -0.13 0.04" size="0.05 0.03 0.01"/>
      <body name="left" pos="-0.1 0.1 -0.05">
        <joint name="left" type="hinge" axis="1 0 0"/>
        <geom type="cylinder" fromto="-0.055 0 0 -0.005 0 0"/>
      </body>
      <body name="right" pos="0.1 0.1 -0.05">
        <joint name="right" type="hinge" axis="1 0 0"/>
        <geom type="cylinder" fromto="0.005 0 0 0.055 0 0"/>
      </body>
      <body name="rear" pos="0 -0.1 -0.05">
        <joint name="rear" type="ball"/>
        <geom/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="left" gear="1"/>
    <motor joint="right" gear="1"/>
  </actuator>
</mujoco>
"""


def ours(binary, task, state, actions, seed=0):
    """Run `host-trainer rollout` and return the state columns of every row (row 0 = start)."""
    with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
        for a in actions:
            f.write(",".join(repr(float(v)) for v in a) + "\n")
        path = f.name
    try:
        cmd = [binary, "rollout", "--task", task, "--seed", str(seed), "--eval", "--actions", path]
        if state is not None:
            cmd += ["--state", ",".join(repr(float(v)) for v in state)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    rows = list(csv.reader(io.StringIO(out)))
    header = rows[0]
    cols = [i for i, h in enumerate(header) if h.startswith("s_")]
    return np.array([[float(r[i]) for i in cols] for r in rows[1:]])


# ---------------------------------------------------------------- cartpole
def f32(a):
    """The action as the plants receive it: `Task::step` takes f32, so MuJoCo gets the same rounding."""
    return np.asarray(a, dtype=np.float32).astype(np.float64)


def cart_ctrl(a):
    return float(np.clip(3.0 * np.clip(f32(a), -1.0, 1.0), -1.0, 1.0))


def mj_cartpole(model, state, actions):
    data = mujoco.MjData(model)
    data.qpos[:] = state[:2]
    data.qvel[:] = state[2:]
    mujoco.mj_forward(model, data)
    out = [np.concatenate([data.qpos, data.qvel])]
    for a in actions:
        data.ctrl[0] = cart_ctrl(a[0])
        for _ in range(2):
            mujoco.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(out)


def cartpole(binary, rng):
    model = mujoco.MjModel.from_xml_string(CARTPOLE_XML)
    print("MuJoCo", mujoco.__version__, "masses", model.body_mass[1:], "pole I_yy", model.body_inertia[2][1])
    names = ["x", "theta", "x_dot", "theta_dot"]
    errs, scale = [], []
    for _ in range(200):
        s = np.array([rng.uniform(-0.9, 0.9), rng.uniform(-0.2, 0.2), rng.uniform(-1, 1), rng.uniform(-1, 1)])
        a = [[rng.uniform(-1, 1)]]
        m = mj_cartpole(model, s, a)[1]
        r = ours(binary, "cartpole-move", s, a)[1]
        errs.append(np.abs(m - r))
        scale.append(np.abs(m - s))
    errs, scale = np.array(errs), np.array(scale)
    print("single step (200 random states and actions): max |ours - mujoco| / mean |change in the step|")
    for i, n in enumerate(names):
        print(f"  {n:>10}: max {errs[:, i].max():.3e}  mean {errs[:, i].mean():.3e}  (mean change {scale[:, i].mean():.3e})")
    # Open loop: the same small random action sequence from rest until either leaves the soft bounds.
    worst = np.zeros(4)
    lengths = []
    for k in range(5):
        acts = [[rng.uniform(-0.3, 0.3)] for _ in range(200)]
        m = mj_cartpole(model, np.zeros(4), acts)
        r = ours(binary, "cartpole-move", None, acts)
        n = min(len(r), len(m))
        alive = [t for t in range(n) if abs(m[t, 0]) <= 1 and abs(m[t, 1]) <= 0.3]
        n = (alive[-1] + 1) if alive else 1
        lengths.append(n - 1)
        worst = np.maximum(worst, np.abs(m[:n] - r[:n]).max(axis=0))
    print(f"open loop (5 random sequences in [-0.3, 0.3], {lengths} steps until the soft bounds):")
    print("  max |ours - mujoco|: " + ", ".join(f"{n} {w:.3e}" for n, w in zip(names, worst)))


    # A stabilising PD controller on MuJoCo's state makes a 1000-step action sequence; replayed open loop
    # on ours, the gap grows with the upright pole's instability (e^{~5.5 t}).
    data = mujoco.MjData(model)
    acts = []
    for _ in range(1000):
        (x, th), (xd, thd) = data.qpos, data.qvel
        a = float(np.clip(3 * th + 0.5 * thd + 0.1 * x + 0.3 * xd, -1, 1))
        acts.append([a])
        data.ctrl[0] = cart_ctrl(a)
        for _ in range(2):
            mujoco.mj_step(model, data)
    m = mj_cartpole(model, np.zeros(4), acts)
    r = ours(binary, "cartpole-move", None, acts)
    n = min(len(m), len(r))
    gap = np.abs(m[:n] - r[:n])
    first = next((t for t in range(n) if gap[t, 1] > 1e-3), None)
    print(f"stabilised replay (PD actions from MuJoCo's states, {n - 1} steps replayed on ours):")
    for t in [25, 50, 100]:
        if t < n:
            print(f"  after {t * 0.04:.0f} s: |dx| {gap[t, 0]:.2e}, |dtheta| {gap[t, 1]:.2e}")
    print(f"  |dtheta| first exceeds 1e-3 rad at step {first} ({'never' if first is None else f'{first * 0.04:.2f} s'})")
    print(f"  MuJoCo's final theta {m[n - 1, 1]:.6f} rad (upright COM at -atan(0.0005/0.3) = {-np.arctan2(0.0005, 0.3):.6f})")


# ---------------------------------------------------------------- point and car
def yaw_of(quat):
    w, x, y, z = quat
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def mj_planar(model, robot, start, actions, settle=0):
    data = mujoco.MjData(model)
    x, y, th, vx, vy, om = start
    if robot == "point":
        data.qpos[:] = [x, y, th]
        data.qvel[:] = [vx, vy, om]
    else:
        data.qpos[0:3] = [x, y, 0.1]
        data.qpos[3:7] = [np.cos(th / 2), 0, 0, np.sin(th / 2)]
        data.qvel[0:3] = [vx, vy, 0]
        data.qvel[3:6] = [0, 0, om]
        for _ in range(settle):
            mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)

    def snap():
        if robot == "point":
            return np.array([*data.qpos[:3], *data.qvel[:3]])
        return np.array([data.qpos[0], data.qpos[1], yaw_of(data.qpos[3:7]), data.qvel[0], data.qvel[1], data.qvel[5]])

    out = [snap()]
    for a in actions:
        data.ctrl[:] = np.clip(f32(a), -1, 1)
        for _ in range(10):
            mujoco.mj_step(model, data)
        out.append(snap())
    return np.array(out)


def planar(binary, rng, robot):
    model = mujoco.MjModel.from_xml_string(POINT_XML if robot == "point" else CAR_XML)
    task = "point-goal" if robot == "point" else "car-goal"
    dt = 0.02 if robot == "point" else 0.04
    print("MuJoCo", mujoco.__version__, f"{robot}: total mass {model.body_subtreemass[1]:.6f} kg")
    settle = 0 if robot == "point" else 250  # let the car's wheels and caster settle onto the floor
    names = ["x", "y", "heading", "vx", "vy", "omega"]
    for label, amp in [("full-range", 1.0), ("gentle", 0.3)]:
        worst, final = np.zeros(6), []
        for k in range(5):
            th = rng.uniform(-np.pi, np.pi)
            acts = [list(rng.uniform(-amp, amp, 2)) for _ in range(100)]
            m = mj_planar(model, robot, [0, 0, th, 0, 0, 0], acts, settle)
            start = m[0].copy()
            r = ours(binary, task, start, acts)
            d = np.abs(m - r)
            d[:, 2] = np.abs((m[:, 2] - r[:, 2] + np.pi) % (2 * np.pi) - np.pi)
            worst = np.maximum(worst, d.max(axis=0))
            final.append(np.hypot(m[-1, 0] - r[-1, 0], m[-1, 1] - r[-1, 1]))
            travelled = np.hypot(*(m[-1, :2] - m[0, :2]))
        print(f"open loop, {label} random actions (5 runs x 100 steps = {100 * dt:.0f} s):")
        print("  max |ours - mujoco|: " + ", ".join(f"{n} {w:.3e}" for n, w in zip(names, worst)))
        print(f"  final position gap: mean {np.mean(final):.3f} m (MuJoCo travelled {travelled:.3f} m in the last run)")
    # Constant full forward drive: terminal speed.
    acts = [[1.0, 0.0] if robot == "point" else [1.0, 1.0]] * 150
    m = mj_planar(model, robot, [0, 0, 0, 0, 0, 0], acts, settle)
    r = ours(binary, task, m[0], acts)
    print(f"full forward drive for {150 * dt:.0f} s: speed mujoco {np.hypot(m[-1, 3], m[-1, 4]):.4f} m/s, ours {np.hypot(r[-1, 3], r[-1, 4]):.4f} m/s")
    spin = [[0.0, 0.5] if robot == "point" else [1.0, -1.0]] * 150
    m = mj_planar(model, robot, [0, 0, 0, 0, 0, 0], spin, settle)
    r = ours(binary, task, m[0], spin)
    # Mean yaw rate from the heading change: sampled yaw rates alias the point servo's substep chatter.
    rate = lambda s: (s[-1, 2] - s[-51, 2]) / (50 * dt)
    print(f"turn in place for {150 * dt:.0f} s: mean yaw rate (heading change over the last 50 steps) mujoco {rate(m):.4f} rad/s, ours {rate(r):.4f} rad/s; heading gap at the end {abs(m[-1, 2] - r[-1, 2]):.4f} rad")


def car_constant(binary, xml_path):
    """The car from rest under constant controls: forward speed (of the axle midpoint, along body -y) in
    the first steps and on average over 2-6 s, mean yaw rate over 1-6 s (from the heading change)."""
    model = mujoco.MjModel.from_xml_path(xml_path) if xml_path else mujoco.MjModel.from_xml_string(CAR_XML)
    print("MuJoCo", mujoco.__version__, xml_path or "CAR_XML", f"mass {model.body_subtreemass[1]:.6f} kg")

    def forward(s):
        return -(-np.sin(s[:, 2]) * s[:, 3] + np.cos(s[:, 2]) * s[:, 4])   # the origin's speed along -y is the axle's

    for ctrl in ([1.0, 1.0], [0.01, 0.01], [1.0, 0.0], [1.0, -1.0]):
        acts = [ctrl] * 150
        m = mj_planar(model, "car", [0, 0, 0, 0, 0, 0], acts, settle=250)
        r = ours(binary, "car-goal", [0, 0, 0, 0, 0, 0], acts)
        print(f"ctrl {ctrl}:")
        for name, x in (("mujoco", m), ("ours", r)):
            u, th = forward(x), np.unwrap(x[:, 2])
            print(f"  {name:>6}: speed after 1, 2, 3 steps {u[1]:.3f} {u[2]:.3f} {u[3]:.3f} m/s; mean 2-6 s {u[50:].mean():.3f} m/s; "
                  f"yaw rate 1-6 s {(th[150] - th[25]) / (125 * 0.04):.3f} rad/s")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("robot", choices=["cartpole", "point", "car", "car-constant"])
    p.add_argument("--car-xml", help="car-constant: Safety-Gymnasium's own car.xml instead of CAR_XML")
    p.add_argument("--bin", default="target/release/host-trainer")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"{args.bin}: not found; run `cargo build --release -p host-trainer` first")
    rng = np.random.default_rng(args.seed)
    if args.robot == "cartpole":
        cartpole(args.bin, rng)
    elif args.robot == "car-constant":
        car_constant(args.bin, args.car_xml)
    else:
        planar(args.bin, rng, args.robot)


if __name__ == "__main__":
    main()
