"""`check.py onestep RUN_DIR...`: our engine stepped once from each state a trained policy visits
in PyBullet.

A long open-loop run of the Ant parts within ~20 steps whatever the engines do (contacts make it
chaotic), so it cannot say *where* the engines differ. Here the policy drives PyBullet for a few
episodes; every visited full state (torso pose and velocity, joint angles and velocities) with
the action taken is handed to `learner trajectory --from-states`, which steps a fresh ant of ours
once from it. The difference to PyBullet's next state is the engines' one-step error on the
states that matter for that policy, per state variable, and split by what the feet were doing.
"""

import json
import os
import subprocess
import tempfile

import numpy as np
import pybullet as p

import pybullet_shim
from policy_np import Policy

VARS = (["x", "y", "z", "qx", "qy", "qz", "qw", "vx", "vy", "vz", "wx", "wy", "wz"]
        + [f"q{i}" for i in range(8)] + [f"qd{i}" for i in range(8)])


def full_state(env):
    """The Ant's full state in `learner trajectory --from-states` fields."""
    robot = env.robot
    body = robot.robot_body
    pos, quat = p.getBasePositionAndOrientation(body.bodies[body.bodyIndex])
    vel, angvel = p.getBaseVelocity(body.bodies[body.bodyIndex])
    q, qd = zip(*(j.current_position() for j in robot.ordered_joints))
    return {"torso_pos": list(pos), "torso_quat_xyzw": list(quat), "torso_vel": list(vel),
            "torso_angvel": list(angvel), "q": list(q), "qd": list(qd)}


def flat(s):
    return (s["torso_pos"] + s["torso_quat_xyzw"] + s["torso_vel"] + s["torso_angvel"]
            + s["q"] + s["qd"])


def record(run_dir, episodes, seed, steps):
    """[(state, action, next state, feet contacts before)] of the policy in PyBullet."""
    policy = Policy(run_dir)
    env = pybullet_shim.make_connected(policy.env)
    rows = []
    for i in range(episodes):
        env.seed(seed + i)
        obs = env.reset()
        for _ in range(steps):
            s = full_state(env)
            contacts = list(env.robot.feet_contact)
            a = np.clip(policy.action(obs), -1.0, 1.0)
            obs, _, done, _ = env.step(a)
            rows.append((s, [float(v) for v in a], full_state(env), contacts))
            if done:
                break
    env.close()
    return rows


def ours(learner, rows):
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        for s, a, _, _ in rows:
            f.write(json.dumps(dict(s, action=a)) + "\n")
        path = f.name
    try:
        out = subprocess.run([learner, "trajectory", "--env", "ant", "--from-states", path],
                             check=True, capture_output=True, text=True).stdout
    finally:
        os.unlink(path)
    return [json.loads(line)["state"] for line in out.splitlines()]


def quat_sign(a, b):
    """Flips b's quaternion (indices 3..7) onto a's hemisphere."""
    flip = np.sign((a[:, 3:7] * b[:, 3:7]).sum(axis=1, keepdims=True))
    b = b.copy()
    b[:, 3:7] *= np.where(flip == 0, 1, flip)
    return b


def onestep(args):
    for run_dir in args.run_dirs:
        rows = record(run_dir, args.episodes, args.seed, args.steps)
        mine = ours(args.learner, rows)
        start = np.array([flat(r[0]) for r in rows])
        theirs = np.array([flat(r[2]) for r in rows])
        got = quat_sign(theirs, np.array([flat(s) for s in mine]))
        err = got - theirs
        motion = theirs - start
        contacts = np.array([sum(r[3]) for r in rows])
        name = os.path.basename(os.path.normpath(run_dir))
        print(f"\n{name}: {len(rows)} states from {args.episodes} PyBullet episodes")
        print("| variable | mean |step motion| | RMS one-step error | error / motion | mean error (bias) |")
        print("|---|---|---|---|---|")
        for k, v in enumerate(VARS):
            m = np.abs(motion[:, k]).mean()
            e = np.sqrt((err[:, k] ** 2).mean())
            print(f"| {v} | {m:.3g} | {e:.3g} | {e / max(m, 1e-12):.2f} | {err[:, k].mean():+.3g} |")
        print(f"overall: RMS error torso v {np.sqrt((err[:, 7:10] ** 2).mean()):.4g} m/s, "
              f"torso w {np.sqrt((err[:, 10:13] ** 2).mean()):.4g} rad/s, "
              f"qd {np.sqrt((err[:, 21:] ** 2).mean()):.4g} rad/s")
        for n in sorted(set(contacts)):
            sel = contacts == n
            e = np.sqrt((err[sel][:, 21:] ** 2).mean())
            ev = np.sqrt((err[sel][:, 7:10] ** 2).mean())
            print(f"feet in contact {n}: {sel.sum()} states, RMS qd error {e:.3g}, RMS torso v error {ev:.3g}")
